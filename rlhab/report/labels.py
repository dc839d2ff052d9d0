"""How metrics and controllers are named and scaled on figures and in tables.

Run folders keep the metrics module's units (fractions for TWR and coverage over time, percent
for areas); figures and the printed table show every share in percent so axes compare.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

from rlhab.choices import CONTROLLER_KINDS, recorded_name


@dataclass(frozen=True)
class MetricInfo:
    label: str  # axis label, with the displayed unit
    short: str  # table row name, with the displayed unit
    scale: float  # displayed value = stored value * scale
    digits: int  # decimals shown

    def show(self, value: float) -> str:
        """The stored value as displayed ('n/a' when not a number)."""
        v = float(value) * self.scale
        return f"{v:,.{self.digits}f}" if v == v else "n/a"

    def show_diff(self, value: float) -> str:
        v = float(value) * self.scale
        return f"{v:+,.{self.digits}f}" if v == v else "n/a"


METRICS: dict[str, MetricInfo] = {
    "group_twr": MetricInfo("mean group TWR (%)", "group TWR (%)", 100.0, 1),
    "separation_ratio": MetricInfo("separation ratio, d / (R/√N) capped at 1", "separation (reward form)", 1.0, 3),
    "separation_ratio_d": MetricInfo("normalised separation ratio, d / D", "separation d/D", 1.0, 3),
    "area_covered_pct": MetricInfo("group area covered (%)", "area covered (%)", 1.0, 1),
    "agent_area_covered_pct": MetricInfo("area covered per agent (%)", "area per agent (%)", 1.0, 1),
    "coverage_over_time": MetricInfo("mean group coverage over time (%)", "coverage over time (%)", 100.0, 1),
    "episode_reward": MetricInfo("episode reward", "episode reward", 1.0, 0),
}

CONTROLLER_NAMES = {"baseline": "Baseline", "lookahead": "Lookahead", "qmix": "QMIX", "vdn": "VDN", "none": "IQL"}
CONTROLLER_COLORS = {"baseline": "#1f77b4", "lookahead": "#ff7f0e", "qmix": "#d62728", "vdn": "#2ca02c", "none": "#9467bd"}
# the controllers `--compare` may take as the reference (as run folders record them) -> the `baseline.controller` that flies them
REFERENCES = {recorded_name(name): name for name in CONTROLLER_KINDS.names(lambda c: c.from_profile)}
_FALLBACK_COLORS = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
TEAM_MARKERS = ("o", "^", "s", "D", "v", "P", "X", "*", "h", "<", ">")


def controller_name(controller: str) -> str:
    """The display name; a controller the report named apart by its settings keeps them:
    `qmix (qmix.lr=0.001)` -> `QMIX (qmix.lr=0.001)`."""
    base, sep, settings = controller.partition(" (")
    return CONTROLLER_NAMES.get(base, base) + sep + settings


def controller_label(controller: str, width: int = 24) -> str:
    """The display name wrapped at spaces into lines of about `width` characters (a settings key
    stays whole), for a figure's axis label."""
    return "\n".join(textwrap.wrap(controller_name(controller), width, break_long_words=False, break_on_hyphens=False))


def controller_color(controller: str, order: list[str] | None = None) -> str:
    """A fixed colour for the known controllers; others take the next unused one in `order`."""
    if controller in CONTROLLER_COLORS:
        return CONTROLLER_COLORS[controller]
    others = [c for c in (order or [controller]) if c not in CONTROLLER_COLORS]
    k = others.index(controller) if controller in others else 0
    return _FALLBACK_COLORS[k % len(_FALLBACK_COLORS)]
