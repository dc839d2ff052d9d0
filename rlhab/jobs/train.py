"""The train job (`rlhab train`): an algorithm of `ALGORITHMS` on the profile's task, into a training run folder.

    qmix            rlhab's own QMIX (`rlhab.jobs.qmix_run`)
    mappo, ippo ... BenchMARL's algorithms (`rlhab.integrations.benchmarl_run`, the benchmarl extra)

Every algorithm writes the same kind of folder (run.json of kind train, metrics.csv, checkpoints
best.pt and last.pt) and `rlhab evaluate` flies any of them. The BenchMARL module is loaded by
name only when one of its algorithms is asked for, so rlhab runs without the extra.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rlhab.choices import ALGORITHMS as ALGORITHM_KINDS
from rlhab.errors import RlhabError
from rlhab.integrations import BENCHMARL_ALGORITHMS
from rlhab.jobs.qmix_run import run_qmix
from rlhab.profile import Profile
from rlhab.runs import checkpoint_path, read_meta
from rlhab.store import Store

DEFAULT_ALGORITHM = "qmix"
BENCHMARL_MODULE = "rlhab.integrations.benchmarl_run"
EXTRA_HINT = "needs the benchmarl extra (pip install 'rlhab[benchmarl]')"


@dataclass(frozen=True)
class TrainResult:
    """A training run that finished: its folder, counters and run.json's fields (`meta`)."""

    run_dir: Path
    algorithm: str
    env_steps: int
    episodes: int
    wall_s: float
    best_checkpoint: Path
    meta: dict


@dataclass(frozen=True)
class Algorithm:
    """One entry of the algorithm registry: how to run it and whether it takes BenchMARL settings."""

    name: str
    run: Callable[..., dict]  # the train job's keyword arguments -> run.json's fields and run_dir
    extra: str | None = None  # the extra it needs (its module is imported only when it runs)

    @property
    def takes_settings(self) -> bool:
        return self.extra is not None


def _run_qmix(*, algorithm: str, settings: dict | None, **kwargs) -> dict:
    return run_qmix(**kwargs)  # QMIX's settings are the profile's qmix section


def _benchmarl_module():
    """`rlhab.integrations.benchmarl_run`, or None without the benchmarl extra."""
    try:
        return importlib.import_module(BENCHMARL_MODULE)
    except ImportError:
        return None


def _run_benchmarl(**kwargs) -> dict:
    return _benchmarl_module().train_benchmarl(**kwargs)


# how each algorithm of the names' registry (`rlhab.choices.ALGORITHMS`) runs: rlhab's own, or through BenchMARL
ALGORITHMS: dict[str, Algorithm] = {
    name: Algorithm(name, _run_qmix) if kind.native else Algorithm(name, _run_benchmarl, "benchmarl")
    for name, kind in ALGORITHM_KINDS.items()
}


def check_algorithm(name: object) -> Algorithm:
    """The registry's entry for `name`, or one RlhabError: unknown (listing the allowed names), or its
    extra is not installed. Callers check it before any work."""
    algo = ALGORITHMS.get(name) if isinstance(name, str) else None
    if algo is None:
        raise RlhabError(f"algorithm {name}: unknown (allowed: {', '.join(ALGORITHMS)})", param="algorithm")
    if algo.extra is not None and _benchmarl_module() is None:
        raise RlhabError(f"algorithm {name}: {EXTRA_HINT}", param="algorithm")
    return algo


def run_algorithm(run_dir: Path) -> str:
    """The algorithm a training run folder was trained with (its run.json's `algorithm`; QMIX's runs,
    and folders without a readable run.json, are the default's)."""
    try:
        named = read_meta(Path(run_dir)).get("algorithm")
    except RlhabError:
        return DEFAULT_ALGORITHM
    return named if isinstance(named, str) and named in ALGORITHMS else DEFAULT_ALGORITHM


def run_train(
    *,
    profile: Profile | str | None = None,
    algorithm: str | None = None,
    settings: dict[str, str] | None = None,
    steps: int | None = None,
    seed: int | None = None,
    out_dir: Path | None = None,
    resume: Path | None = None,
    device: str = "cpu",
    threads: int | None = None,
    store: Store | None = None,
    progress: Callable[[dict], None] | None = None,
    started: Callable[[Path], None] | None = None,
    winds=None,
) -> TrainResult:
    """Train `algorithm` (None: the resumed run's own, else qmix) into a run folder (new, `out_dir`,
    or `resume`d to the new total `steps`).

    `settings` are BenchMARL's (`benchmarl.SECTION.KEY` -> text); `winds` (loaded for the profile)
    saves loading them again; `started(run_dir)` is called once the folder is set up. The Ctrl-C of
    a user leaves a resumable folder and re-raises KeyboardInterrupt."""
    if resume is not None:
        ran = run_algorithm(resume)
        if algorithm is not None and algorithm != ran:
            raise RlhabError(f"algorithm {algorithm}: resuming keeps the run's own algorithm ({ran})", param="algorithm")
        algorithm = ran
    algo = check_algorithm(DEFAULT_ALGORITHM if algorithm is None else algorithm)
    if settings and not algo.takes_settings:
        raise RlhabError(f"settings {next(iter(settings))}: BenchMARL settings are for a BenchMARL algorithm "
                         f"(algorithm {BENCHMARL_ALGORITHMS[0]}, ...)", param="settings")  # fmt: skip
    meta = dict(algo.run(profile=profile, algorithm=algo.name, settings=settings, steps=steps, seed=seed, out_dir=out_dir, resume=resume,
                         device=device, threads=threads, store=store, progress=progress, started=started, winds=winds))  # fmt: skip
    run_dir = Path(meta.pop("run_dir"))
    return TrainResult(run_dir=run_dir, algorithm=algo.name, env_steps=int(meta["env_steps"]), episodes=int(meta["episodes"]),
                       wall_s=float(meta["wall_s"]), best_checkpoint=checkpoint_path(run_dir, "best"), meta=meta)  # fmt: skip
