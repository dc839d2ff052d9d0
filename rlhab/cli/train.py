"""`rlhab train`: QMIX on a profile's task into a resumable run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rlhab.cli.common import ProfileOpt, SetOpt, console, err_console, fail, guarded, load_profile_cli


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded(params={"out_dir": "out", "override": "set_"})  # the job's names that are not the flags'
    def train(
        profile: str = ProfileOpt,
        set_: Optional[list[str]] = SetOpt,
        steps: Optional[int] = typer.Option(None, "--steps", help="total environment steps (default: the profile's qmix.total_steps); with --resume, the new total"),
        seed: Optional[int] = typer.Option(None, "--seed", help="seed of networks, exploration and training episodes (default: the profile's)"),
        out: Optional[Path] = typer.Option(None, "--out", help="run folder (default: a new one under the store's runs/train/)"),
        resume: Optional[Path] = typer.Option(None, "--resume", help="continue the run in this folder from its last checkpoint"),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda"),
        threads: Optional[int] = typer.Option(None, "--threads", help="torch CPU threads (default: 1, which never oversubscribes shared cores)"),
        algorithm: Optional[str] = typer.Option(None, "--algorithm", help="qmix (rlhab's own, the default) or a BenchMARL algorithm: mappo, ippo, "
                                                "masac, isac, qmix-benchmarl, vdn-benchmarl, iql-benchmarl (needs the benchmarl extra; "
                                                "--set benchmarl.SECTION.KEY=VALUE); with --resume, the run's own"),
    ) -> None:
        """Train QMIX (centralised training, decentralised execution); Ctrl-C saves and stops, --resume continues."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        from rlhab.cli.train_benchmarl import train_benchmarl_cli
        from rlhab.integrations import BENCHMARL_ALGORITHMS
        from rlhab.jobs.train import ALGORITHMS, DEFAULT_ALGORITHM, check_algorithm, run_algorithm
        from rlhab.jobs.train import run_train  # imports torch: not for `rlhab --help`

        bm_sets = [s for s in set_ or [] if s.partition("=")[0].strip().startswith("benchmarl.")]
        if resume is not None:
            ran = ALGORITHMS[run_algorithm(resume)]
            if (algorithm is not None and algorithm != ran.name) or (ran.takes_settings and (profile is not None or set_ or out is not None)):
                fail(f"--resume: the run's own algorithm ({ran.name}), profile, settings and folder are used; "
                     "leave out --algorithm, --profile, --set and --out")  # fmt: skip
            algo = ran
        else:
            algo = check_algorithm(DEFAULT_ALGORITHM if algorithm is None else algorithm)
            if bm_sets and not algo.takes_settings:
                fail(f"--set {bm_sets[0].partition('=')[0]}: BenchMARL settings are for a BenchMARL algorithm (--algorithm {BENCHMARL_ALGORITHMS[0]}, ...)")
        if algo.takes_settings:
            return train_benchmarl_cli(algo.name, profile, set_ or [], bm_sets, steps, seed, out, resume, device, threads)
        if resume is not None and (profile is not None or set_ or out is not None):
            fail("--resume: the run's own profile and folder are used; leave out --profile, --set and --out")
        prof = None if resume is not None else load_profile_cli(profile, set_)
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                   TextColumn("{task.fields[info]}"))  # fmt: skip
        with Progress(*columns, console=err_console, transient=True) as bar:
            task = bar.add_task("qmix: loading winds", total=None, info="")
            state = {"steps0": None, "wall0": 0.0}

            def progress(d: dict) -> None:
                if d["event"] == "eval":
                    bar.console.print(
                        f"eval @ {d['env_steps']:,} steps: reward {d['episode_reward']:,.0f}, group TWR {d['group_twr']:.3f}, "
                        f"separation {d['separation_ratio']:.3f}",
                        highlight=False,
                    )
                    return
                if state["steps0"] is None:
                    state.update(steps0=d["env_steps"], wall0=d["wall_s"])
                rate = (d["env_steps"] - state["steps0"]) / max(d["wall_s"] - state["wall0"], 1e-9)
                info = f"{rate:,.0f} env-steps/s  eps {d['epsilon']:.3f}  updates {d['updates']:,}"
                if "episode_reward" in d:
                    info += f"  reward {d['episode_reward']:,.0f}  TWR {d['group_twr']:.3f}"
                bar.update(task, completed=d["env_steps"], total=d["total_steps"], description="qmix (env-steps)", info=info)

            run_dir: list[Path] = []
            try:
                result = run_train(profile=prof, steps=steps, seed=seed, out_dir=out, resume=resume, device=device, threads=threads,
                                   progress=progress, started=run_dir.append)  # fmt: skip
            except KeyboardInterrupt:
                if run_dir:
                    err_console.print(f"checkpoint saved; continue with rlhab train --resume {run_dir[0]}", highlight=False)
                raise
        meta = result.meta
        console.print(
            f"trained {result.env_steps:,} environment steps ({result.episodes} episodes, {meta['updates']:,} updates, "
            f"{meta['updates_per_env_step']:g} updates per env step) in {result.wall_s:,.0f} s; "
            f"replay {meta['bytes_per_transition']} bytes per transition"
            + (f"; peak memory {meta['peak_rss_mb']:,.0f} MiB" if meta.get("peak_rss_mb") is not None else ""),
            highlight=False,
        )
        console.print(f"run written to {result.run_dir}", highlight=False)
