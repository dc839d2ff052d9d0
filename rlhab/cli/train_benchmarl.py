"""`rlhab train --algorithm mappo` (or another BenchMARL algorithm): its settings checked, then the train job."""

from __future__ import annotations

from pathlib import Path

from rlhab.cli.common import console, err_console, load_profile_cli
from rlhab.profile import parse_override


def train_benchmarl_cli(algorithm: str, profile: str | None, sets: list[str], bm_sets: list[str], steps, seed, out: Path | None,
                        resume: Path | None, device: str, threads) -> None:  # fmt: skip
    """Refuse bad settings in one line (exit 2) before any work, then train and say where the run is.
    The algorithm and the --resume combination are the caller's to check (`rlhab.cli.train`)."""
    from rlhab.integrations.benchmarl_run import parse_settings  # the extra: the caller checked it is installed
    from rlhab.jobs.train import run_train

    settings = dict(parse_override(s) for s in bm_sets)
    prof = None
    if resume is None:
        parse_settings(algorithm, settings)  # refused before the profile's winds are read
        prof = load_profile_cli(profile, [s for s in sets if s not in bm_sets])

    def progress(d: dict) -> None:
        if d["event"] == "eval":
            err_console.print(f"eval @ {d['env_steps']:,} steps: reward {d['episode_reward']:,.0f}, group TWR {d['group_twr']:.3f}", highlight=False)

    result = run_train(profile=prof, algorithm=algorithm, settings=settings, steps=steps, seed=seed, out_dir=out, resume=resume, device=device,
                   threads=threads, progress=progress)  # fmt: skip
    console.print(f"{algorithm}: trained {result.env_steps:,} environment steps ({result.episodes} episodes) in {result.wall_s:,.0f} s",
                  highlight=False)  # fmt: skip
    console.print(f"run written to {result.run_dir}", highlight=False)
