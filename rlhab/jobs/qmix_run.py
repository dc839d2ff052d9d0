"""rlhab's own QMIX as the train job's algorithm `qmix` (`rlhab.jobs.train`): a training run folder.

The folder's files (run.json, metrics.csv, checkpoint paths, profile.yaml) are `rlhab.runs.train`'s;
this module drives the training and writes the checkpoints' contents and the TensorBoard events.
A run killed at any moment (kill -9 included) continues from last.pt with `resume`: metric rows and
TensorBoard events past that checkpoint are dropped, and training repeats from there exactly as
it would have gone (same episodes, draws and updates).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from rlhab.errors import RlhabError, StoreError
from rlhab.marl.policy import QMIXPolicy, load_checkpoint, save_checkpoint
from rlhab.marl.decode_process import default_mode
from rlhab.marl.qmix import Callbacks, QMIXConfig, Trainer, check_device, set_torch_threads, train
from rlhab.marl.set_vec import coverage_vec_env
from rlhab.marl.vec import EVAL_SEED_OFFSET, TRAIN_SEED_OFFSET
from rlhab.profile import STEPS_MAX, Profile, check_int, check_seed, load_profile
from rlhab.runs import (
    TRAIN_KIND, MetricsLog, check_out_dir, checkpoint_path, check_claim, create_train_folder, open_train_folder, owned_folder, peak_rss_mb,
    profile_digest, resumed_machines, run_header, tb_dir, write_train_meta,
)
from rlhab.sim import Simulator
from rlhab.store import Store, utc_now
from rlhab.winds import load_winds


def evaluate_greedy(sim, act: Callable[[np.ndarray], np.ndarray], seed: int, episodes: int, decision_steps: int = 1,
                    agent_net: str = "mlp") -> dict:  # fmt: skip
    """Mean episode reward, group TWR and separation ratio of a policy over episodes 0..n-1 of seed
    (the profile's team, in the observation layout `agent_net` reads)."""
    venv = coverage_vec_env(sim, episodes, seed, decision_steps, agent_net)
    finished: list[dict] = []
    for _ in range(sim.steps // decision_steps):
        finished += venv.step(act(venv.obs)).finished
    return {k: float(np.mean([f[k] for f in finished])) for k in finished[0]}


class _Curves:
    """metrics.csv (`rlhab.runs.MetricsLog`) and the same curves as TensorBoard events."""

    def __init__(self, run_dir: Path, resume_step: int | None):
        self.log = MetricsLog(run_dir, resume_step)
        from torch.utils.tensorboard import SummaryWriter

        # purge_step hides events a killed session logged after the checkpoint we resume from
        self.tb = SummaryWriter(str(tb_dir(run_dir)), purge_step=None if resume_step is None else resume_step + 1)

    def add(self, env_steps: int, values: dict) -> None:
        self.log.add(env_steps, values)
        for k, v in values.items():
            if v is not None and "/" in k:
                self.tb.add_scalar(k, float(v), env_steps)

    def close(self) -> None:
        self.tb.flush()
        self.tb.close()


def run_qmix(
    *,
    profile: Profile | str | None = None,
    steps: int | None = None,
    seed: int | None = None,
    out_dir: Path | None = None,
    resume: Path | None = None,
    device: str = "cpu",
    threads: int | None = None,
    store: Store | None = None,
    progress: Callable[[dict], None] | None = None,
    winds=None,
    started: Callable[[Path], None] | None = None,
) -> dict:
    """Train QMIX on the profile's task into a run folder (new, `out_dir`, or `resume`d); returns run.json's fields and run_dir.

    The Ctrl-C of a user writes last.pt and re-raises KeyboardInterrupt after the folder is whole.
    `winds` (a loaded `WindPair` for the profile) saves loading them again; `started(run_dir)` is
    called once the folder is set up and training begins. `threads` sets torch's CPU threads for
    the process (None: 1); `profile` None is the default profile.
    """
    if steps is not None:
        check_int("steps", steps, 1, STEPS_MAX)
    if threads is not None:
        check_int("threads", threads, 1, os.cpu_count() or 1)
    if seed is not None:
        check_seed(seed)
    check_device(device)
    set_torch_threads(threads)  # 1 unless asked: never oversubscribes shared cores
    store = store or Store.default()
    if resume is not None:
        run_dir, command = check_out_dir(resume, "resume"), None
    else:
        out_dir = check_out_dir(out_dir, "out_dir")
        profile = load_profile(profile)
        cfg = QMIXConfig.from_profile(profile, seed=seed, device=device, total_steps=steps)
        command = {"profile_sha256": profile_digest(profile), "seed": cfg.seed, "device": device}
        check_claim(out_dir, TRAIN_KIND, command, "out_dir")  # refused before the winds are read
        winds = winds if winds is not None else load_winds(profile, store)  # a wind error leaves no folder behind
        run_dir = out_dir if out_dir is not None else store.new_run_dir("train", Path(profile.name).stem)
    with owned_folder(run_dir, TRAIN_KIND, command, "resume" if resume is not None else "out_dir"):
        if resume is not None:
            profile, cfg, ckpt, meta_prev = _reopen(run_dir, seed, steps, device)
            winds = winds if winds is not None else load_winds(profile, store)
        else:
            ckpt, meta_prev = None, {}
            try:
                create_train_folder(run_dir, profile)
            except StoreError as err:
                raise StoreError(f"out_dir {err} (resume {run_dir} to continue it)", param="out_dir") from None
        return _train(run_dir, profile, cfg, ckpt, meta_prev, winds, progress, started, resumed=resume is not None)


def _reopen(run_dir: Path, seed: int | None, steps: int | None, device: str) -> tuple[Profile, QMIXConfig, dict | None, dict]:
    """A run folder to resume: its profile, settings, last checkpoint (None: no step was trained
    yet) and run.json; refused when steps were trained but no usable last.pt holds them, since
    starting again from step 0 would overwrite the run's metrics and best.pt."""
    try:
        prev, profile = open_train_folder(run_dir)
    except StoreError as err:
        raise StoreError(f"resume {err}", param="resume") from None
    last = checkpoint_path(run_dir, "last")
    done = prev.meta.get("env_steps")
    done = done if isinstance(done, int) and not isinstance(done, bool) else 0
    ckpt = None
    if last.exists() or last.is_symlink():
        if not last.is_file():
            raise StoreError(f"resume {run_dir}: {last} is not a checkpoint file; the run is left as it is", param="resume")
        try:
            ckpt = load_checkpoint(last)
        except RlhabError as err:
            raise StoreError(f"resume {run_dir}: {err}; the run is left as it is", param="resume") from None
    elif done > 0:  # run.json counts steps only once last.pt holds them; a lone best.pt is redone identically
        raise StoreError(
            f"resume {run_dir}: run.json says {done:,} steps were trained but {last} is missing; resuming would start "
            "again from step 0 and overwrite the run's files (train anew into another folder)",
            param="resume",
        )
    prev_cfg = QMIXConfig.from_dict(ckpt["config"] if ckpt else prev.meta["config"])
    if seed is not None and seed != prev_cfg.seed:
        raise RlhabError(f"seed {seed}: this run was started with seed {prev_cfg.seed}, which resuming keeps", param="seed")
    cfg = QMIXConfig.from_dict({**prev_cfg.to_dict(), "device": device, "total_steps": steps or prev_cfg.total_steps})
    return profile, cfg, ckpt, prev.meta


def _save(path: Path, sd: dict) -> None:
    """save_checkpoint, its failure (a full disk mid-training) one line naming the file; the
    previous checkpoint stays whole."""
    try:
        save_checkpoint(path, sd)
    except RuntimeError:  # torch reports a failed write as RuntimeError ("unexpected pos ...")
        raise StoreError(f"{path}: cannot be written (the write failed: is the disk full or read-only?)") from None


def _train(run_dir: Path, profile: Profile, cfg: QMIXConfig, ckpt: dict | None, meta_prev: dict, winds, progress, started,
           resumed: bool) -> dict:  # fmt: skip
    """The training itself, into a run folder that is set up and locked."""
    sim = Simulator(profile, winds)
    venv = coverage_vec_env(sim, cfg.num_envs, TRAIN_SEED_OFFSET + cfg.seed, cfg.decision_interval_steps, cfg.agent_net, cfg.train_agents)
    trainer = Trainer(cfg, venv, overlap=default_mode())  # replay decoding in a helper process where safe
    if ckpt is not None:
        trainer.load_state_dict(ckpt)
    winds_sources = {"forecast": winds.forecast.source, "truth": winds.truth.source}
    meta = {
        **run_header(TRAIN_KIND, "qmix", meta_prev.get("profile", profile.name), profile.agents, cfg.seed, trainer.episodes,
                     winds_sources, meta_prev.get("created")),
        "config": cfg.to_dict(),
        "updates_per_env_step": cfg.updates_per_env_step,
        "bytes_per_transition": trainer.replay.bytes_per_transition(),
        "train_seed": TRAIN_SEED_OFFSET + cfg.seed,
        "eval_seed": EVAL_SEED_OFFSET + cfg.seed,
        "torch_threads": torch.get_num_threads(),
        "status": "running",
    }
    if earlier := resumed_machines(meta_prev, meta["machine"]):  # resumed on another machine: its numbers come from both
        meta["earlier_machines"] = earlier

    def write_meta(tr: Trainer, status: str) -> None:
        meta.update(status=status, env_steps=tr.env_steps, episodes=tr.episodes, updates=tr.learner.updates,
                    wall_s=round(tr.wall_s, 1), peak_rss_mb=peak_rss_mb(), best_eval_episode_reward=None if math.isinf(tr.best_score) else tr.best_score,
                    updated=utc_now())  # fmt: skip
        if tr.demonstrated is not None:  # what the demonstrating controller flew, and the pre-training
            meta["demonstrations"] = tr.demonstrated
        write_train_meta(run_dir, meta)

    write_meta(trainer, "running")
    curves = _Curves(run_dir, trainer.env_steps if resumed else None)
    if started is not None:
        started(run_dir)

    def on_log(tr: Trainer, row: dict) -> None:
        curves.add(tr.env_steps, {"episodes": tr.episodes, "wall_s": round(tr.wall_s, 2), **row})

    def on_eval(tr: Trainer) -> float:
        pol = QMIXPolicy.from_trainer(tr)
        res = evaluate_greedy(sim, pol.act_batch, EVAL_SEED_OFFSET + cfg.seed, cfg.eval_episodes, cfg.decision_interval_steps, cfg.agent_net)
        curves.add(tr.env_steps, {"episodes": tr.episodes, "wall_s": round(tr.wall_s, 2), **{f"eval/{k}": v for k, v in res.items()}})
        if progress:
            progress({"event": "eval", "env_steps": tr.env_steps, **res})
        return res["episode_reward"]

    def on_checkpoint(tr: Trainer, is_best: bool) -> None:
        if is_best:
            _save(checkpoint_path(run_dir, "best"), tr.state_dict(with_replay=False))
        _save(checkpoint_path(run_dir, "last"), tr.state_dict(with_replay=True))
        write_meta(tr, "interrupted" if tr.interrupted else "running")

    def on_progress(tr: Trainer, recent: dict) -> None:
        if progress:
            progress({"event": "step", "env_steps": tr.env_steps, "total_steps": cfg.total_steps, "wall_s": tr.wall_s,
                      "epsilon": tr.epsilon, "updates": tr.learner.updates, **recent})  # fmt: skip

    try:
        trainer = train(cfg, venv, Callbacks(on_log, on_eval, on_checkpoint, on_progress), trainer)
    finally:
        trainer.close()
        curves.close()
    if trainer.interrupted:
        raise KeyboardInterrupt
    write_meta(trainer, "finished")
    return {"run_dir": run_dir, **meta}
