"""`rlhab train --algorithm mappo` (or another BenchMARL algorithm): checks, then `rlhab.integrations.benchmarl_run`."""

from __future__ import annotations

from pathlib import Path

from rlhab.cli.common import console, err_console, fail, load_profile_cli
from rlhab.integrations import BENCHMARL_ALGORITHMS
from rlhab.errors import RlhabError
from rlhab.profile import parse_override
from rlhab.runs import read_meta


def train_benchmarl_cli(algorithm: str, profile: str | None, sets: list[str], bm_sets: list[str], steps, seed, out: Path | None,
                        resume: Path | None, device: str, threads) -> None:  # fmt: skip
    """Refuse bad input in one line (exit 2) before any work, then train and say where the run is."""
    if algorithm not in ("qmix", *BENCHMARL_ALGORITHMS):
        fail(f"--algorithm {algorithm}: unknown (allowed: qmix, {', '.join(BENCHMARL_ALGORITHMS)})")
    if resume is not None:
        ran = is_benchmarl_run(resume)
        if algorithm not in ("qmix", ran) or profile is not None or sets or out is not None:
            fail(f"--resume: the run's own algorithm ({ran}), profile, settings and folder are used; leave out --algorithm, --profile, --set and --out")
        algorithm = ran
    elif algorithm == "qmix":
        fail(f"--set {bm_sets[0].partition('=')[0]}: BenchMARL settings are for a BenchMARL algorithm (--algorithm {BENCHMARL_ALGORITHMS[0]}, ...)")
    try:
        from rlhab.integrations.benchmarl_run import parse_settings, train_benchmarl
    except ImportError:
        fail(f"--algorithm {algorithm}: needs the benchmarl extra (pip install 'rlhab[benchmarl]')")
    settings = dict(parse_override(s) for s in bm_sets)
    prof = None
    if resume is None:
        parse_settings(algorithm, settings)  # refused before the profile's winds are read
        prof = load_profile_cli(profile, [s for s in sets if s not in bm_sets])

    def progress(d: dict) -> None:
        if d["event"] == "eval":
            err_console.print(f"eval @ {d['env_steps']:,} steps: reward {d['episode_reward']:,.0f}, group TWR {d['group_twr']:.3f}", highlight=False)

    result = train_benchmarl(prof, algorithm, settings=settings, steps=steps, seed=seed, out=out, resume=resume, device=device, threads=threads,
                             progress=progress)  # fmt: skip
    console.print(f"{algorithm}: trained {result['env_steps']:,} environment steps ({result['episodes']} episodes) in {result['wall_s']:,.0f} s",
                  highlight=False)  # fmt: skip
    console.print(f"run written to {result['run_dir']}", highlight=False)


def is_benchmarl_run(run_dir: Path) -> str | None:
    """The BenchMARL algorithm a training run folder names (None: QMIX's, or no readable run.json)."""
    try:
        meta = read_meta(Path(run_dir))
    except RlhabError:
        return None
    return meta.get("algorithm") if meta.get("algorithm") in BENCHMARL_ALGORITHMS else None
