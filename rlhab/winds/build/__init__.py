"""Wind data builders, between the layout and the sources (they never import `rlhab.winds.sources`).

embedded (the synthetic default pair), perturb (truth = a field + correlated noise), igra2 (the
radiosonde file parser), gridding + sondes (truth winds from real radiosondes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class TruthResult:
    """What a truth builder wrote."""

    name: str
    path: Path
    in_store: bool
    times: int
    layers: int
    counts: dict  # what was read and skipped (sondes), or {} (perturb)
    stats: dict
