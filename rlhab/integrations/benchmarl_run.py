"""`rlhab train --algorithm mappo` (ippo, masac, isac, qmix-benchmarl, vdn-benchmarl, iql-benchmarl):
BenchMARL's `Experiment` on the native env, into an ordinary training run folder.

    <run>/run.json          kind train, controller = the algorithm, versions of benchmarl, torchrl,
                            tensordict and torch, the BenchMARL settings used, counters, status
    <run>/metrics.csv       rlhab's columns: charts/* per collected batch, eval/* per evaluation
    <run>/checkpoints/      best.pt (the best evaluation's actor) and last.pt (the latest),
                            exported actors (`rlhab.marl.actor`): `rlhab evaluate` flies them
    <run>/benchmarl/        BenchMARL's own experiment folder (its config.pkl, JSON log and newest
                            checkpoint, which `resume` continues from)

Settings are BenchMARL's own configs (its yaml defaults) with rlhab's budget, devices and
folders: `--set benchmarl.experiment.KEY=VALUE`, `benchmarl.algorithm.KEY=VALUE` and
`benchmarl.model.KEY=VALUE` (the actor's and critic's MLP) change them, checked before any work.
A collected batch holds whole episodes (frames per batch a multiple of the envs times the
decisions per episode), so each batch's returns are whole episodes' returns. Env steps count
simulator steps, as QMIX's do (a decision is `decision_interval_steps` of them).
"""

from __future__ import annotations

import dataclasses
import math
import time
from importlib.metadata import version
from pathlib import Path
from typing import Callable

import torch
import yaml
from benchmarl import algorithms as bm_algorithms
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from torchrl.modules import MultiAgentMLP

from rlhab.choices import ACTIONS
from rlhab.errors import RlhabError, StoreError
from rlhab.integrations import BENCHMARL_ALGORITHMS
from rlhab.integrations.benchmarl import RlhabTask
from rlhab.marl.actor import ACTIVATIONS, ACTOR_FORMAT
from rlhab.marl.policy import save_checkpoint
from rlhab.marl.qmix import check_device, set_torch_threads
from rlhab.marl.vec import EVAL_SEED_OFFSET, TRAIN_SEED_OFFSET
from rlhab.profile import STEPS_MAX, Profile, check_int, check_seed, load_profile
from rlhab.runs import (
    TRAIN_KIND, MetricsLog, check_claim, check_out_dir, checkpoint_path, create_train_folder, open_train_folder, owned_folder, peak_rss_mb,
    profile_digest, run_header, write_train_meta,
)
from rlhab.store import Store, utc_now
from rlhab.winds import load_winds

CONFIGS = {"mappo": "MappoConfig", "ippo": "IppoConfig", "masac": "MasacConfig", "isac": "IsacConfig", "qmix-benchmarl": "QmixConfig",
           "vdn-benchmarl": "VdnConfig", "iql-benchmarl": "IqlConfig"}  # fmt: skip
SECTIONS = ("experiment", "algorithm", "model")
# the run folder's: BenchMARL writes where rlhab says and logs through rlhab's callback
FIXED = ("save_folder", "restore_file", "loggers", "create_json", "render", "evaluation_static", "checkpoint_interval",
         "checkpoint_at_end", "sampling_device", "train_device", "buffer_device")  # fmt: skip
DEFAULT_ENVS = 16
# BenchMARL's default replay of 1 M frames holds every observation and state as float32: ~12 KB a
# frame for six balloons (12 GB); rlhab's off-policy default is a tenth of that
DEFAULT_MEMORY_FRAMES = 100_000


def check_algorithm(name: str) -> str:
    if name not in BENCHMARL_ALGORITHMS:
        raise RlhabError(f"algorithm {name}: unknown (allowed: qmix, {', '.join(BENCHMARL_ALGORITHMS)})", param="algorithm")
    return name


def parse_settings(algorithm: str, items: dict[str, str]) -> dict[str, dict]:
    """`benchmarl.SECTION.KEY` -> value (text, read as YAML) checked against BenchMARL's config
    fields and their types: {"experiment": {..}, "algorithm": {..}, "model": {..}}."""
    defaults = _defaults(algorithm)
    out: dict[str, dict] = {s: {} for s in SECTIONS}
    for dotted, text in items.items():
        parts = dotted.split(".")
        if len(parts) != 3 or parts[0] != "benchmarl" or parts[1] not in SECTIONS:
            raise RlhabError(f"--set {dotted}: BenchMARL settings are benchmarl.experiment.KEY, benchmarl.algorithm.KEY or benchmarl.model.KEY", param="set")
        section, key = parts[1], parts[2]
        known = {f.name: getattr(defaults[section], f.name) for f in dataclasses.fields(defaults[section])}
        settable = sorted(k for k in known if k not in FIXED and (section != "model" or k in ("num_cells", "activation_class")))
        if key not in settable:
            raise RlhabError(f"--set {dotted}: unknown or fixed by rlhab (allowed: {', '.join(settable)})", param="set")
        out[section][key] = _typed(dotted, text, known[key], section == "model" and key == "activation_class")
    return out


def _defaults(algorithm: str) -> dict:
    return {"experiment": ExperimentConfig.get_from_yaml(), "algorithm": getattr(bm_algorithms, CONFIGS[algorithm]).get_from_yaml(),
            "model": MlpConfig.get_from_yaml()}  # fmt: skip


def _typed(dotted: str, text, default, activation: bool):
    """A setting's value in its default's type, or one RlhabError naming the key."""
    if activation:
        if text not in ACTIVATIONS:
            raise RlhabError(f"--set {dotted}={text}: not allowed (allowed: {', '.join(ACTIVATIONS)})", param="set")
        return text
    try:
        value = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError:
        value = text
    ok = (default is None or (isinstance(default, bool) and isinstance(value, bool))
          or (isinstance(default, int) and not isinstance(default, bool) and isinstance(value, int) and not isinstance(value, bool))
          or (isinstance(default, float) and isinstance(value, (int, float)) and not isinstance(value, bool))
          or (isinstance(default, str) and isinstance(value, str))
          or (isinstance(default, (list, tuple)) and isinstance(value, list) and all(isinstance(v, int) and v > 0 for v in value)))  # fmt: skip
    if not ok:
        raise RlhabError(f"--set {dotted}={text}: must be a {type(default).__name__} like its default {default!r}", param="set")
    return float(value) if isinstance(default, float) else value


def build_configs(algorithm: str, profile: Profile, settings: dict, steps: int, run_dir: Path, device: str, decisions: int):
    """BenchMARL's experiment, algorithm and model configs for this run (rlhab's budget, then `settings`)."""
    d = _defaults(algorithm)
    exp, alg, model = d["experiment"], d["algorithm"], d["model"]
    on_policy = alg.on_policy()
    q = profile.qmix
    prefix = "on_policy" if on_policy else "off_policy"
    envs = int(settings["experiment"].get(f"{prefix}_n_envs_per_worker", DEFAULT_ENVS))
    per_batch = envs * decisions
    frames = max(1, math.ceil(steps / q.decision_interval_steps / per_batch)) * per_batch
    base = {
        f"{prefix}_n_envs_per_worker": envs, f"{prefix}_collected_frames_per_batch": per_batch, "max_n_frames": frames,
        "evaluation_interval": max(1, round(q.eval_interval_steps / q.decision_interval_steps / per_batch)) * per_batch,
        "evaluation_episodes": q.eval_episodes, "evaluation_static": True, "loggers": [], "create_json": True, "render": False,
        "save_folder": str(run_dir / "benchmarl"), "checkpoint_interval": 0, "checkpoint_at_end": False,
        "sampling_device": device, "train_device": device, "buffer_device": device, "off_policy_memory_size": DEFAULT_MEMORY_FRAMES,
    }  # fmt: skip
    for k, v in {**base, **settings["experiment"]}.items():
        setattr(exp, k, v)
    for k, v in settings["algorithm"].items():
        setattr(alg, k, v)
    for k, v in settings["model"].items():
        setattr(model, k, getattr(torch.nn, v) if k == "activation_class" else v)
    fpb = exp.collected_frames_per_batch(on_policy)
    if fpb % (exp.n_envs_per_worker(on_policy) * decisions):
        raise RlhabError(f"--set benchmarl.experiment.{prefix}_collected_frames_per_batch={fpb}: must be a multiple of the envs times the "
                         f"decisions per episode ({exp.n_envs_per_worker(on_policy)} x {decisions}), so every batch holds whole episodes", param="set")  # fmt: skip
    try:
        exp.validate(on_policy)
    except ValueError as err:
        raise RlhabError(f"--set benchmarl.experiment: {err}", param="set") from None
    return exp, alg, model


def export_actor(experiment: Experiment, algorithm: str, decision_steps: int, env_steps: int) -> dict:
    """The policy's actor network as plain tensors (`rlhab.marl.actor`'s format)."""
    mlp = next(m for m in experiment.policy.modules() if isinstance(m, MultiAgentMLP))
    if mlp.centralized:
        raise RlhabError(f"{algorithm}: its actor reads every balloon's observation; rlhab flies decentralised actors only")
    net = mlp._empty_net
    layers = ["linear" if isinstance(m, torch.nn.Linear) else type(m).__name__ for m in net]
    params = {k: v.detach().cpu().clone() for k, v in mlp.params.flatten_keys(".").items()}
    names = experiment.group_map["agents"]
    return {
        "format": ACTOR_FORMAT, "algorithm": algorithm, "layers": layers, "params": params, "shared": bool(mlp.share_params),
        "spec": {"n_agents": len(names), "obs_size": int(mlp.n_agent_inputs), "n_actions": int(mlp.n_agent_outputs), "agent_names": list(names)},
        "config": {"decision_interval_steps": int(decision_steps), "agent_net": "mlp"}, "counters": {"env_steps": int(env_steps)},
    }  # fmt: skip


class _Log(Callback):
    """metrics.csv rows per collected batch and per evaluation; best.pt / last.pt at each evaluation."""

    def __init__(self, run: "_Run"):
        super().__init__()
        self.run = run

    def __getstate__(self) -> dict:
        """BenchMARL pickles its callbacks into config.pkl: the run's files and progress stay out."""
        return {**self.__dict__, "run": None}

    def on_batch_collected(self, batch) -> None:
        self.run.batch(self.experiment, batch)

    def on_evaluation_end(self, rollouts) -> None:
        self.run.evaluation(self.experiment, rollouts)


class _Run:
    """The run folder's files during a training (or its continuation from `resume_frames`)."""

    def __init__(self, run_dir: Path, algorithm: str, scale: float, decision_steps: int, decisions: int, meta: dict, progress,
                 resume_frames: int | None = None):  # fmt: skip
        self.dir, self.algorithm, self.scale, self.decision_steps = run_dir, algorithm, scale, decision_steps
        self.decisions, self.meta, self.progress, self.t0 = decisions, meta, progress, time.perf_counter()
        self.wall0 = float(meta.get("wall_s") or 0.0) if resume_frames is not None else 0.0
        self.log = MetricsLog(run_dir, None if resume_frames is None else resume_frames * decision_steps)
        best = meta.get("best_eval_episode_reward") if resume_frames is not None else None
        self.best = -math.inf if best is None else float(best)

    def env_steps(self, experiment) -> int:
        return int(experiment.total_frames) * self.decision_steps

    def wall_s(self) -> float:
        return round(self.wall0 + time.perf_counter() - self.t0, 2)

    def episodes(self, experiment) -> int:
        return int(experiment.total_frames) // self.decisions  # every batch holds whole episodes

    def _stats(self, td) -> dict:
        """Mean return (unscaled) and group TWR (at each decision's end) of whole episodes."""
        reward = td.get(("next", "agents", "reward"))[..., 0, 0].double()
        n = max(int(td.get(("next", "done")).sum()), 1)
        inside = td.get(("next", "agents", "info", "inside")).double().mean()
        return {"episode_reward": float(reward.sum()) / n / self.scale, "group_twr": float(inside)}

    def batch(self, experiment, batch) -> None:
        s, steps = self._stats(batch), self.env_steps(experiment)
        self.log.add(steps, {"episodes": self.episodes(experiment), "wall_s": self.wall_s(), "charts/episode_reward": s["episode_reward"],
                             "charts/group_twr": s["group_twr"]})  # fmt: skip
        if self.progress:
            self.progress({"event": "step", "env_steps": steps, "total_steps": self.meta["config"]["total_steps"], "wall_s": self.wall_s(), **s})

    def evaluation(self, experiment, rollouts) -> None:
        s = [self._stats(r) for r in rollouts]
        res = {"episode_reward": sum(x["episode_reward"] for x in s) / len(s), "group_twr": sum(x["group_twr"] for x in s) / len(s)}
        steps = self.env_steps(experiment)
        self.log.add(steps, {"episodes": self.episodes(experiment), "wall_s": self.wall_s(), **{f"eval/{k}": v for k, v in res.items()}})
        sd = export_actor(experiment, self.algorithm, self.decision_steps, steps)
        if res["episode_reward"] > self.best:
            self.best = res["episode_reward"]
            _save(checkpoint_path(self.dir, "best"), sd)
        _save(checkpoint_path(self.dir, "last"), sd)
        self.write("running", experiment)
        if self.progress:
            self.progress({"event": "eval", "env_steps": steps, **res})

    def write(self, status: str, experiment=None) -> None:
        frames = 0 if experiment is None else int(experiment.total_frames)
        self.meta.update(status=status, env_steps=frames * self.decision_steps, episodes=frames // self.decisions, wall_s=self.wall_s(),
                         peak_rss_mb=peak_rss_mb(), best_eval_episode_reward=None if math.isinf(self.best) else self.best, updated=utc_now())  # fmt: skip
        write_train_meta(self.dir, self.meta)


def _save(path: Path, sd: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        save_checkpoint(path, sd)
    except RuntimeError:
        raise StoreError(f"{path}: cannot be written (the write failed: is the disk full or read-only?)") from None


def train_benchmarl(*, profile: Profile | str | None = None, algorithm: str, settings: dict[str, str] | None = None, steps: int | None = None,
                    seed: int | None = None, out_dir: Path | None = None, resume: Path | None = None, device: str = "cpu",
                    threads: int | None = None, store: Store | None = None, progress: Callable[[dict], None] | None = None,
                    started: Callable[[Path], None] | None = None, winds=None) -> dict:  # fmt: skip
    """Train a BenchMARL algorithm on the profile's task into a run folder (new, `out_dir`, or
    `resume`d from its latest BenchMARL checkpoint, to the new total `steps`); returns run.json's
    fields and run_dir. `winds` (loaded for the profile) saves loading them again; `started(run_dir)`
    is called once the folder is set up."""
    if steps is not None:
        check_int("steps", steps, 1, STEPS_MAX)
    if threads is not None:
        check_int("threads", threads, 1, 1024)
    check_device(device)
    store = store or Store.default()
    if resume is not None:
        run_dir = check_out_dir(resume, "resume")
        profile, algorithm, parsed, seed, steps, meta, restore = _reopen(run_dir, steps)
        command = None
    else:
        check_algorithm(algorithm)
        parsed = parse_settings(algorithm, dict(settings or {}))  # refused before any work
        profile = load_profile(profile)
        if ACTIONS[profile.qmix.action].targets:  # the native TorchRL env's actions are the simulator's moves
            moves = ACTIONS.either(lambda a: not a.targets)
            raise RlhabError(f"qmix.action {profile.qmix.action}: only rlhab's own QMIX (algorithm qmix) flies it; "
                             f"algorithm {algorithm} flies moves (qmix.action {moves})", param="profile")  # fmt: skip
        seed = check_seed(profile.seed if seed is None else seed)
        steps, meta, restore = steps or profile.qmix.total_steps, None, None
        out_dir = check_out_dir(out_dir, "out_dir")
        build_configs(algorithm, profile, parsed, steps, Path(out_dir or "."), device, _decisions(profile))  # its refusals, before the winds
        command = {"profile_sha256": profile_digest(profile), "seed": seed, "device": device, "algorithm": algorithm}
        check_claim(out_dir, TRAIN_KIND, command, "out_dir")
        run_dir = out_dir if out_dir is not None else store.new_run_dir("train", Path(profile.name).stem)
    set_torch_threads(threads)
    if winds is None:
        winds = load_winds(profile, store)
    with owned_folder(run_dir, TRAIN_KIND, command, "resume" if resume is not None else "out_dir"):
        if resume is None:
            try:
                create_train_folder(run_dir, profile)
            except StoreError as err:
                raise StoreError(f"out_dir {err}", param="out_dir") from None
        if started is not None:
            started(run_dir)
        return _go(run_dir, profile, algorithm, parsed, seed, steps, device, winds, progress, meta, restore)


def _decisions(profile: Profile) -> int:
    return profile.episode.steps // profile.qmix.decision_interval_steps


def _reopen(run_dir: Path, steps: int | None):
    """A BenchMARL run folder to continue: its profile, algorithm, settings, seed, total steps, run.json and checkpoint."""
    try:
        prev, profile = open_train_folder(run_dir)
    except StoreError as err:
        raise StoreError(f"resume {err}", param="resume") from None
    cfg = prev.meta["config"]
    algorithm = prev.meta.get("algorithm")
    if algorithm not in CONFIGS or not isinstance(cfg.get("benchmarl"), dict):
        raise StoreError(f"resume {run_dir}: not a BenchMARL training run (its run.json names no BenchMARL algorithm)", param="resume")
    found = sorted(run_dir.glob("benchmarl/*/checkpoints/checkpoint_*.pt"), key=lambda p: int(p.stem.rpartition("_")[2] or 0))
    if not found:
        raise StoreError(f"resume {run_dir}: no BenchMARL checkpoint yet (one is written at every evaluation); train anew", param="resume")
    parsed = parse_settings(algorithm, {})
    for section in SECTIONS:
        parsed[section] = dict(cfg["benchmarl"].get(section) or {})
    total = steps or int(cfg["total_steps"])
    return profile, algorithm, parsed, int(cfg["seed"]), total, dict(prev.meta), found[-1]


def _go(run_dir: Path, profile: Profile, algorithm: str, parsed: dict, seed: int, steps: int, device: str, winds, progress,
        meta_prev: dict | None, restore: Path | None) -> dict:  # fmt: skip
    """The training itself, into a run folder that is set up and locked."""
    decision_steps, decisions = profile.qmix.decision_interval_steps, _decisions(profile)
    exp_cfg, alg_cfg, model_cfg = build_configs(algorithm, profile, parsed, steps, run_dir, device, decisions)
    # BenchMARL's own checkpoint at every evaluation and at the end, for --resume (the newest one kept)
    exp_cfg.checkpoint_interval, exp_cfg.keep_checkpoints_num, exp_cfg.checkpoint_at_end = exp_cfg.evaluation_interval, 1, True
    (run_dir / "benchmarl").mkdir(exist_ok=True)
    task = RlhabTask.from_profile(profile)
    task._winds = winds
    frames_done = None
    if restore is not None:
        frames_done = int(restore.stem.rpartition("_")[2])
        exp_cfg.restore_file = str(restore)
        task.train_first_round = frames_done // (exp_cfg.n_envs_per_worker(alg_cfg.on_policy()) * decisions)
    on_policy = alg_cfg.on_policy()
    meta = {
        **run_header(TRAIN_KIND, algorithm, profile.name, profile.agents, seed, 0, {"forecast": winds.forecast.source, "truth": winds.truth.source},
                     (meta_prev or {}).get("created")),
        "algorithm": algorithm,
        "versions": {p: version(p) for p in ("benchmarl", "torchrl", "tensordict", "torch")},
        "config": {"algorithm": algorithm, "seed": seed, "total_steps": steps, "decision_interval_steps": decision_steps,
                   "reward_scale": task.config["reward_scale"], "device": device, "benchmarl": parsed,
                   "frames_per_batch": exp_cfg.collected_frames_per_batch(on_policy), "max_n_frames": exp_cfg.max_n_frames},
        "train_seed": TRAIN_SEED_OFFSET + seed,
        "eval_seed": EVAL_SEED_OFFSET + seed,
        "torch_threads": torch.get_num_threads(),
        "status": "running",
    }  # fmt: skip
    if meta_prev is not None:
        meta.update(wall_s=meta_prev.get("wall_s"), best_eval_episode_reward=meta_prev.get("best_eval_episode_reward"),
                    resumed_from_env_steps=frames_done * decision_steps)  # fmt: skip
    run = _Run(run_dir, algorithm, task.config["reward_scale"], decision_steps, decisions, meta, progress, frames_done)
    experiment = Experiment(task=task, algorithm_config=alg_cfg, model_config=model_cfg, critic_model_config=model_cfg, seed=seed,
                            config=exp_cfg, callbacks=[_Log(run)])  # fmt: skip
    run.write("running", experiment)
    try:
        experiment.run()
    except KeyboardInterrupt:  # BenchMARL closed the experiment; its newest checkpoint continues with --resume
        run.write("interrupted", experiment)
        raise
    _save(checkpoint_path(run_dir, "last"), export_actor(experiment, algorithm, decision_steps, run.env_steps(experiment)))
    if not checkpoint_path(run_dir, "best").exists():
        _save(checkpoint_path(run_dir, "best"), export_actor(experiment, algorithm, decision_steps, run.env_steps(experiment)))
    done = experiment.total_frames >= exp_cfg.max_n_frames
    run.write("finished" if done else "interrupted", experiment)
    return {"run_dir": run_dir, **meta}
