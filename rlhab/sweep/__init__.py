"""`rlhab sweep`: many seeds, profiles and grid points of the baseline, train and evaluate jobs,
in this process or as Ray tasks, each trial an ordinary run folder under one sweep folder."""

from rlhab.sweep.driver import SweepEvent, SweepResult, run_sweep
from rlhab.sweep.spec import JOBS, parse_grid_item, parse_jobs, parse_seeds
from rlhab.sweep.state import SweepState, TrialState, load_sweep

__all__ = ["JOBS", "SweepEvent", "SweepResult", "SweepState", "TrialState", "load_sweep", "parse_grid_item",
           "parse_jobs", "parse_seeds", "run_sweep"]  # fmt: skip
