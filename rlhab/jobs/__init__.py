"""The jobs: each writes one run folder, and every caller (the CLI, a sweep's trial) runs it the same way.

    baseline   `run_baseline(*, profile, episodes, ...) -> BaselineResult`
    train      `run_train(*, profile, algorithm, steps, ...) -> TrainResult` (its algorithms: `ALGORITHMS`)
    evaluate   `run_evaluate(*, train_dir, episodes, ...) -> EvaluateResult`

Every job takes keyword arguments only, among them `out_dir`, `seed`, `store` and `winds` (a loaded
wind pair, which saves loading it again), and returns a frozen result with its `run_dir` and
`wall_s`. `JOBS` is the registry a sweep runs its trials through.
"""

from collections.abc import Callable, Iterator, Mapping
from importlib import import_module
from typing import Any

# name -> module: the jobs load on first use, so `rlhab baseline` never imports torch (train and evaluate do)
_HOMES = {
    "BaselineResult": "baseline", "run_baseline": "baseline",
    "EvaluateResult": "evaluate", "run_evaluate": "evaluate",
    "ALGORITHMS": "train", "DEFAULT_ALGORITHM": "train", "Algorithm": "train", "TrainResult": "train",
    "check_algorithm": "train", "run_algorithm": "train", "run_train": "train",
}  # fmt: skip
JOB_FUNCTIONS = {"baseline": "run_baseline", "train": "run_train", "evaluate": "run_evaluate"}  # in the order a grid point runs them


class _Jobs(Mapping):
    """`JOBS`: job name -> its function, the job's module imported when it is first looked up."""

    def __getitem__(self, job: str) -> Callable[..., object]:
        return getattr(import_module(f"rlhab.jobs.{job}"), JOB_FUNCTIONS[job])

    def __iter__(self) -> Iterator[str]:
        return iter(JOB_FUNCTIONS)

    def __len__(self) -> int:
        return len(JOB_FUNCTIONS)


JOBS: Mapping[str, Callable[..., object]] = _Jobs()


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(import_module(f"rlhab.jobs.{_HOMES[name]}"), name)
    raise AttributeError(f"module 'rlhab.jobs' has no attribute {name!r}")


__all__ = ["JOBS", *_HOMES]
