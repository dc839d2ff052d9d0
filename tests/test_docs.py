"""The manual stands alone: its links resolve, and the code cites sections of docs/ that exist."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
SOURCES = [*sorted((ROOT / "rlhab").rglob("*.py")), *sorted((ROOT / "tests").glob("*.py"))]


def _headings(page: Path) -> list[str]:
    return [line.lstrip("#").strip() for line in page.read_text(encoding="utf-8").splitlines() if line.startswith("#")]


def test_every_relative_link_of_the_manual_names_a_file_that_exists():
    missing = [f"{page.name}: {target}" for page in PAGES
               for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8"))
               if not (page.parent / target).exists()]  # fmt: skip
    assert not missing, missing


def test_every_citation_of_docs_in_the_code_names_a_section_that_exists():
    cited = 0
    for path in SOURCES:
        text = " ".join(path.read_text(encoding="utf-8").split())  # a citation may wrap across lines
        for page, single, double in re.findall(r"""docs/(\w+\.md), (?:'([^']+)'|"([^"]+)")""", text):
            section, cited = single or double, cited + 1
            assert (ROOT / "docs" / page).is_file(), f"{path.name} cites docs/{page}, which does not exist"
            assert any(h.startswith(section) for h in _headings(ROOT / "docs" / page)), f"{path.name}: docs/{page} has no '{section}'"
    assert cited >= 9  # the IGRA2 format, the sonde method, the climatology, the ERA5 levels, ...


def test_nothing_cites_documents_that_users_do_not_have():
    cites = re.compile(r"NOTES §|NOTES section|\bARCHITECTURE\b|\.\./shared/")
    found = [f"{p.relative_to(ROOT)}:{i}" for p in [*SOURCES, *PAGES]
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if cites.search(line) and p != Path(__file__).resolve()]  # fmt: skip
    assert not found, found
