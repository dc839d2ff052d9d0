"""The jobs: each writes one run folder, and every caller (the CLI, a sweep's trial) runs it the same way.

    baseline   `run_baseline(*, profile, episodes, ...) -> BaselineResult`
    train      `run_train(*, profile, algorithm, steps, ...) -> TrainResult` (its algorithms: `ALGORITHMS`)
    evaluate   `run_evaluate(*, train_dir, episodes, ...) -> EvaluateResult`

Every job takes keyword arguments only, among them `out_dir`, `seed`, `store` and `winds` (a loaded
wind pair, which saves loading it again), and returns a frozen result with its `run_dir` and
`wall_s`. `JOBS` is the registry a sweep runs its trials through.
"""

from typing import Callable

from rlhab.jobs.baseline import BaselineResult, run_baseline
from rlhab.jobs.evaluate import EvaluateResult, run_evaluate
from rlhab.jobs.train import ALGORITHMS, DEFAULT_ALGORITHM, Algorithm, TrainResult, check_algorithm, run_algorithm, run_train

JOBS: dict[str, Callable[..., object]] = {"baseline": run_baseline, "train": run_train, "evaluate": run_evaluate}

__all__ = ["ALGORITHMS", "DEFAULT_ALGORITHM", "JOBS", "Algorithm", "BaselineResult", "EvaluateResult", "TrainResult", "check_algorithm",
           "run_algorithm", "run_baseline", "run_evaluate", "run_train"]  # fmt: skip
