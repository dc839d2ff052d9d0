"""The developer tools under tools/ run on a real run folder and print what their docstrings say."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

PINNED_RUN = Path(__file__).parent / "data" / "pins" / "train_run"  # a committed tiny training (3 balloons)
TOOLS = Path(__file__).parents[1] / "tools"


def test_policy_cost_prints_each_controller_against_the_planner(embedded_home, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["policy_cost.py", str(PINNED_RUN), "--episodes", "2", "--steps", "20"])
    runpy.run_path(str(TOOLS / "policy_cost.py"), run_name="__main__")
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["policy", "lookahead", "greedy", "hold"]
    rates = {line.split()[0]: float(line.split()[1]) for line in lines}
    assert all(rate > 0 for rate in rates.values()) and "1.00 x the planner" in lines[1]
    assert rates["hold"] > rates["lookahead"]  # deciding nothing costs less than planning
