"""One self-contained HTML page: tables, notes and every figure embedded (base64 PNG).

No script, no external style sheet, font or image: the file opens the same from a laptop, an
e-mail attachment or an archive. Every text taken from runs (paths, profile names) is escaped.
"""

from __future__ import annotations

import base64
from html import escape

from rlhab.report.figures import RenderedFigure
from rlhab.report.labels import controller_name
from rlhab.report.select import Selection
from rlhab.report.tables import DisplayTable

_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; line-height: 1.45; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { margin-top: 1.8em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.55em; text-align: right; vertical-align: top; }
th { background: #f3f3f3; } td:nth-child(-n+2), th:nth-child(-n+2) { text-align: left; }
table.runs td, table.runs th { text-align: left; }
.issue { background: #fff4f2; border-left: 4px solid #c0392b; padding: 0.5em 0.8em; margin: 0.4em 0; }
.missing { background: #fffaf0; border-left: 4px solid #e69500; padding: 0.5em 0.8em; margin: 0.4em 0; }
.note { color: #555; font-size: 0.9em; }
figure { margin: 1.4em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; } code { background: #f5f5f5; padding: 0 0.2em; }
"""


def _table(columns: list[str], rows: list[list[str]], cls: str = "") -> str:
    head = "".join(f"<th>{escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{escape(str(v))}</td>" for v in row) + "</tr>" for row in rows)
    attr = f' class="{cls}"' if cls else ""
    return f"<table{attr}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _code_spans(text: str) -> str:
    """Escape text, showing `backquoted` commands as code."""
    parts = text.split("`")
    return "".join(f"<code>{escape(p)}</code>" if k % 2 else escape(p) for k, p in enumerate(parts))


def _figure(fig: RenderedFigure) -> str:
    """The PNG shown at 100 px per figure inch (it is drawn denser), sharp on dense screens."""
    data = base64.b64encode(fig.png).decode("ascii")
    width_px = int.from_bytes(fig.png[16:20], "big")  # PNG IHDR: width, then height
    shown = round(width_px * 100 / fig.dpi)
    return (
        f'<figure id="{escape(fig.name)}"><img src="data:image/png;base64,{data}" alt="{escape(fig.title)}" width="{shown}">'
        f"<figcaption><b>{escape(fig.title)}.</b> {escape(fig.caption)} "
        f'Files: <a href="{escape(fig.name)}.png">{escape(fig.name)}.png</a>, '
        f'<a href="{escape(fig.name)}.svg">{escape(fig.name)}.svg</a>.</figcaption></figure>'
    )


def report_html(
    title: str,
    selection: Selection,
    tables: list[DisplayTable],
    figures: list[RenderedFigure],
    method: list[str],
    generated: str,
    version: str,
    csv_files: list[str],
    skipped: list[str],
    seed_tables: list[DisplayTable] | None = None,
) -> str:
    """The page: runs used, what was left out, summary tables (over several seeds: pooled, then per
    seed), then the figures."""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        '<link rel="icon" href="data:,">',
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{escape(title)}</h1>",
        f'<p class="note">Generated {escape(generated)} by rlhab {escape(version)}.</p>',
        "<h2>Method</h2><ul>" + "".join(f"<li>{escape(m)}</li>" for m in method) + "</ul>",
    ]
    run_rows = []
    for team in selection.teams:
        for c, run in team.runs.items():
            run_rows.append([team.label, controller_name(c), run.kind, str(run.meta.get("seed", "")), str(len(run.rows)), str(run.meta.get("created", "")), str(run.dir)])
        for c, run in team.train_runs.items():
            run_rows.append([team.label, f"{controller_name(c)} training", run.kind, str(run.meta.get("seed", "")), "", str(run.meta.get("created", "")), str(run.dir)])
    out.append("<h2>Runs</h2>" + _table(["team", "controller", "kind", "seed", "episodes", "created", "folder"], run_rows, "runs"))
    if selection.issues or selection.missing:
        out.append("<h2>Not compared</h2>")
        out += [f'<div class="issue">{_code_spans(i)}</div>' for i in selection.issues]
        out += [f'<div class="missing">{_code_spans(m)}</div>' for m in selection.missing]
    out.append("<h2>Summary</h2>")
    for t in tables:
        out.append(f"<h3>{escape(t.title)}</h3>" + _table(t.columns, t.rows))
        out += [f'<p class="note">{escape(n)}</p>' for n in t.notes]
    if seed_tables:
        out.append("<h2>Per seed</h2>")
        out += [f"<h3>{escape(t.title)}</h3>" + _table(t.columns, t.rows) for t in seed_tables]
    if csv_files:
        out.append('<p class="note">Tables as CSV: ' + ", ".join(f'<a href="{escape(f)}">{escape(f)}</a>' for f in csv_files) + ".</p>")
    out.append("<h2>Figures</h2>")
    out += [f'<div class="missing">Not drawn: {_code_spans(s)}</div>' for s in skipped]
    out += [_figure(f) for f in figures]
    out.append("</body></html>")
    return "\n".join(out) + "\n"
