"""The baseline job (`rlhab baseline`): fly the Voronoi/Lloyd baseline, score it, write the run."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rlhab.controllers import make_controller
from rlhab.controllers.value import ValueRun
from rlhab.metrics import DEFAULT_GRID_KM, check_grid_km, episode_metrics, summarize_rows
from rlhab.profile import DEFAULT_BATCH, MAX_BATCH, MAX_EPISODES, check_int, check_seed
from rlhab.rollout import rollout
from rlhab.runs import check_out_dir, check_claim, owned_folder, partial_dir, profile_digest, write_run
from rlhab.store import Store
from rlhab.winds import load_winds


@dataclass(frozen=True)
class BaselineResult:
    """A finished baseline run: its folder, per-episode metric rows and their summary."""

    run_dir: Path
    rows: list[dict]
    summary: dict[str, dict[str, float]]  # metric -> mean, std, median, min, max
    wall_s: float


def run_baseline(
    *,
    profile,
    episodes: int,
    seed: int | None = None,
    out_dir: Path | None = None,
    batch_size: int = DEFAULT_BATCH,
    grid_km: float = DEFAULT_GRID_KM,
    progress: Callable[[int], None] | None = None,
    started: Callable[[Path, int], None] | None = None,
    store: Store | None = None,
    winds=None,
) -> BaselineResult:
    """Episodes 0..episodes-1 of `seed` (default: the profile's) flown by the baseline, into a run folder.

    The folder is `out_dir` or a new ``runs/baseline/<profile>-<time>`` in the store. An
    interrupted run into the same `out_dir` resumes from its finished batches. `progress` gets
    episode-steps done (total ``episodes * profile.episode.steps``); `started(run_dir, total)`
    is called once the folder is known.
    """
    check_int("episodes", episodes, 1, MAX_EPISODES)
    check_int("batch_size", batch_size, 1, MAX_BATCH)
    check_grid_km(grid_km, profile.region.coverage_radius_km)
    seed = check_seed(profile.seed if seed is None else seed)
    out_dir = check_out_dir(out_dir)
    value = _value_run(profile)  # baseline.lookahead.value, checked before any episode is flown
    command = {"profile_sha256": profile_digest(profile), "seed": seed, "episodes": episodes, "grid_km": float(grid_km)}
    check_claim(out_dir, "baseline", command, "out_dir")  # refused before the winds are read
    store = store or Store.default()
    if winds is None:
        winds = load_winds(profile, store)
    run_dir = out_dir if out_dir is not None else store.new_run_dir("baseline", Path(profile.name).stem)
    with owned_folder(run_dir, "baseline", command, "out_dir"):
        if started is not None:
            started(run_dir, episodes * profile.episode.steps)
        t0 = time.perf_counter()
        controller = make_controller(profile.baseline.controller, profile, **value.controller_kwargs())
        traj = rollout(profile, winds, controller, seed, range(episodes), batch_size, progress, checkpoint_dir=partial_dir(run_dir))
        rows = episode_metrics(traj, profile, grid_km)
        wall_s = time.perf_counter() - t0
        write_run(run_dir, "baseline", controller.name, profile, traj, rows, {"grid_km": float(grid_km), "wall_s": round(wall_s, 3), **value.meta})
    return BaselineResult(run_dir=run_dir, rows=rows, summary=summarize_rows(rows), wall_s=wall_s)


def _value_run(profile) -> ValueRun:
    """`load_value_run`'s checked value; torch is imported only where the profile names a learned value."""
    if not profile.baseline.lookahead.valued():
        return ValueRun()
    from rlhab.jobs.value import load_value_run

    return load_value_run(profile)
