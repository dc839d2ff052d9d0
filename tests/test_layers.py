"""The package's shape holds: no import cycles (imports inside functions counted), layers point one way,
no module past the size limit, and rlhab's own modules are imported at the top of the file.

The layer order (lower layers never import higher ones) is the data flow of docs/architecture.md:
profile -> winds + geometry -> sim <- controllers (through the forecast-only view) -> rollout ->
metrics -> runs -> jobs (baseline, training, evaluation) -> report / bench / sweep -> cli.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "rlhab"
MAX_LINES = 450

# lowest first; a module belongs to the entry with the longest prefix of its dotted name
LAYERS: list[tuple[str, ...]] = [
    ("rlhab.version", "rlhab.errors", "rlhab.choices", "rlhab.geometry", "rlhab.regions"),
    ("rlhab.store", "rlhab.rewards", "rlhab.profile"),
    ("rlhab.winds",),
    ("rlhab.sim", "rlhab.views"),
    ("rlhab.observe", "rlhab.observe_set", "rlhab.layouts", "rlhab.metrics", "rlhab.render"),
    ("rlhab.controllers", "rlhab.actions", "rlhab.rollout", "rlhab.env", "rlhab.baseline"),
    ("rlhab.marl.networks", "rlhab.marl.replay", "rlhab.marl.vec", "rlhab.marl.qmix", "rlhab.marl.policy", "rlhab.marl.generic", "rlhab.marl"),
    ("rlhab.integrations.torchrl", "rlhab.integrations"),
    ("rlhab.runs",),
    ("rlhab.jobs", "rlhab.integrations.benchmarl", "rlhab.integrations.benchmarl_run"),
    ("rlhab.report", "rlhab.bench", "rlhab.sweep", "rlhab.integrations.bench"),
    ("rlhab.cli",),
    ("rlhab",),
]

# rlhab modules that a CLI module may import inside its command, because they pull in torch or
# matplotlib and `rlhab --help` must stay fast, and the baseline job its learned-value loader (torch,
# only for baseline.lookahead.value); nothing else is imported inside a function
LAZY_OK_IN = ("rlhab.cli", "rlhab.jobs.baseline")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def imports_of(path: Path) -> list[tuple[str, bool]]:
    """(rlhab module imported, imported inside a function?) for every import in the file."""
    tree = ast.parse(path.read_text())
    inner = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) for n in ast.walk(f)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.split(".")[0] == "rlhab":
            names = [f"{node.module}.{a.name}" for a in node.names]
            targets = [n for n in names if n in MODULES] or [node.module]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names if a.name.split(".")[0] == "rlhab"]
        else:
            continue
        found += [(t, id(node) in inner) for t in targets]
    return found


GRAPH = {m: sorted({t for t, _ in imports_of(p) if t in MODULES and t != m}) for m, p in MODULES.items()}


def layer(mod: str) -> int:
    """The layer of the longest LAYERS prefix that names `mod` (or a package above it)."""
    hits = [(len(p), i) for i, prefixes in enumerate(LAYERS) for p in prefixes if mod == p or mod.startswith(p + ".")]
    assert hits, f"{mod} is in no layer: add it to LAYERS in {__file__}"
    return max(hits)[1]


def test_every_module_has_a_layer():
    for mod in MODULES:
        layer(mod)


def test_no_import_cycles_counting_imports_inside_functions():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in GRAPH[m]:
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in MODULES:
        if m not in state:
            visit(m)


def test_layers_point_one_way():
    wrong = [f"{m} (layer {layer(m)}) imports {t} (layer {layer(t)})" for m, ts in GRAPH.items() for t in ts if layer(t) > layer(m)]
    assert not wrong, "\n".join(wrong)


def test_no_module_is_longer_than_the_limit():
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def test_rlhab_modules_are_imported_at_the_top():
    inside = [f"{m} imports {t} inside a function" for m, p in MODULES.items() for t, lazy in imports_of(p)
              if lazy and not m.startswith(LAZY_OK_IN)]  # fmt: skip
    assert not inside, "\n".join(inside)


def test_the_library_never_imports_typer_or_rich():
    for m, p in MODULES.items():
        if m.startswith("rlhab.cli"):
            continue
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] in ("typer", "rich") for n in names), f"{m} imports {names}"
