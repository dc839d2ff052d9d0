"""CSV with exact floats, for run folders and the report's tables."""

from __future__ import annotations

import csv
import io


def csv_text(rows: list[dict], columns: list[str] | None = None) -> str:
    """CSV with floats written exactly (repr), columns in the given order then any others."""
    cols = list(columns or [])
    for row in rows:
        cols.extend(k for k in row if k not in cols)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
    return buf.getvalue()
