"""Benchmarks behind `rlhab bench` (never timed tests): throughput of the hot paths.

Each benchmark returns a flat dict of figures; `run_benchmarks` merges them into one JSON-able
object. Timings are wall-clock medians over repeats, on whatever machine runs them.
"""

from __future__ import annotations

import copy
import platform
import time
from typing import Callable

import numpy as np
import torch

from rlhab.baseline import VoronoiController
from rlhab.controllers import QMIXController, make_controller
from rlhab.errors import RlhabError
from rlhab.layouts import rollout_observation
from rlhab.marl.decode_process import default_mode
from rlhab.marl.networks import AgentNet, build_mixer
from rlhab.marl.policy import QMIXPolicy
from rlhab.marl.qmix import QMIXConfig, Trainer, set_torch_threads
from rlhab.marl.replay import ReplayBuffer
from rlhab.marl.set_networks import build_agent
from rlhab.marl.vec import CoverageVecEnv, coverage_replay_fields
from rlhab.metrics import episode_metrics
from rlhab.observe import Observer
from rlhab.observe_set import set_obs_size
from rlhab.profile import DEFAULT_BATCH, DEFAULT_PROFILE, load_profile
from rlhab.report.animate import animate_episode
from rlhab.report.compare import compare_report
from rlhab.rewards import reward_function
from rlhab.rollout import rollout
from rlhab.runs import trajectories_dataset, write_run
from rlhab.sim import Simulator
from rlhab.store import Store
from rlhab.version import __version__
from rlhab.views import ForecastView
from rlhab.winds import load_winds


def _setup(profile_name: str = DEFAULT_PROFILE, overrides: dict | None = None):
    profile = load_profile(profile_name, overrides)
    winds = load_winds(profile)
    sim = Simulator(profile, winds)
    view = ForecastView.of(sim)
    observer, reward = Observer(view, profile), reward_function(profile.reward)
    return profile, winds, sim, lambda state: reward(observer(view.at(state)).team)  # observe + reward


def bench_sim(batch_sizes=(16, 64, 256, 1024), min_seconds: float = 1.0, repeats: int = 3) -> dict:
    """Simulator agent-steps/s with full observations (step + observe + reward), 6 agents."""
    profile, winds, sim, observer = _setup()
    out: dict = {"sim_agents": profile.agents, "sim_batches": {}}
    for E in batch_sizes:
        rng = np.random.default_rng(0)
        rates = []
        for _ in range(repeats):
            state = sim.reset(0, range(E))
            n, t0 = 0, time.perf_counter()
            while True:
                actions = rng.integers(0, 3, (E, profile.agents))
                state = sim.step(state, actions)
                observer(state)
                n += 1
                el = time.perf_counter() - t0
                if el >= min_seconds and n >= 5:
                    break
            rates.append(n * E * profile.agents / el)
        out["sim_batches"][str(E)] = float(np.median(rates))
    if "256" in out["sim_batches"]:
        out["sim_agent_steps_per_s_batch_256"] = out["sim_batches"]["256"]
    best = max(out["sim_batches"], key=lambda k: out["sim_batches"][k])
    out["sim_agent_steps_per_s"] = out["sim_batches"][best]
    out["sim_best_batch"] = int(best)
    return out


def bench_train(min_seconds: float = 10.0, repeats: int = 1, warmup_updates: int = 1000) -> dict:
    """QMIX training on six_agents.yaml's own settings (its decision interval, batch, networks and
    updates per env step): env-steps/s and updates/s including everything, the full update alone
    (sampling, decoding, TD step: `train_full_updates_per_s`) against a naive bare update of the
    same networks timed in the same run, replay bytes per transition; also the paper's 4 x 256
    agent network at the same ratio. Timed after `warmup_updates` updates, where a training spends
    its time: the first thousand run on a small replay and with Adam's moments not yet settled."""

    profile, winds, sim, _ = _setup()
    out: dict = {}
    for label, hidden in (("", None), ("_paper_net", (256, 256, 256, 256))):
        cfg = QMIXConfig.from_profile(profile, learning_starts=0, buffer_size=200_000, hidden_sizes=hidden)
        rates, urates, frates, brates = [], [], [], []
        for _ in range(repeats):
            tr = Trainer(cfg, CoverageVecEnv(sim, cfg.num_envs, 0, cfg.decision_interval_steps), overlap=default_mode())
            for _ in range(2):  # replay past a batch, first updates done
                tr.iterate()
            while tr.learner.updates < warmup_updates:
                tr.iterate()
            in_updates = _time_updates(tr)
            n0, u0, t0 = tr.env_steps, tr.learner.updates, time.perf_counter()
            while (el := time.perf_counter() - t0) < min_seconds or tr.env_steps - n0 < 5 * cfg.num_envs:
                tr.iterate()
            rates.append((tr.env_steps - n0) / el)
            urates.append((tr.learner.updates - u0) / el)
            frates.append((tr.learner.updates - u0) / in_updates())
            tr.close()
            if not label:
                brates.append(_bare_updates_per_s(cfg, tr.venv, max(min_seconds / 2, 0.2)))
        out[f"train_env_steps_per_s{label}"] = float(np.median(rates))
        out[f"train_updates_per_s{label}"] = float(np.median(urates))
        out[f"train_full_updates_per_s{label}"] = float(np.median(frates))
        if not label:
            out["train_bare_updates_per_s"] = float(np.median(brates))
            out["train_full_over_bare"] = out["train_full_updates_per_s"] / out["train_bare_updates_per_s"]
            out["train_env_steps_per_update"] = round(1 / cfg.updates_per_env_step, 2)
            out["train_num_envs"] = cfg.num_envs
            out["train_decision_interval_steps"] = cfg.decision_interval_steps
            out["train_hidden_sizes"] = "x".join(map(str, cfg.hidden_sizes))
            out["train_bytes_per_transition"] = tr.replay.bytes_per_transition()
            out["train_torch_threads"] = torch.get_num_threads()
            out["train_decode_overlap"] = tr.decoding.mode  # as `rlhab train` runs: "process" where a fork is safe
            out["train_target_ahead"] = tr.ahead is not None and tr.decoding.mode == "process"  # the helper's target half
            out["train_warmup_updates"] = warmup_updates
    eleven = ReplayBuffer(1, coverage_replay_fields(11), 11).bytes_per_transition()
    out["train_bytes_per_transition_11_agents"] = eleven
    out["train_replay_1e6_11_agents_mb"] = eleven * 1e6 / 2**20
    return out


def _time_updates(tr: Trainer) -> Callable[[], float]:
    """Wrap the trainer's updates (sampling, decoding, TD steps) in a clock; returns its reading."""
    updates, spent = tr._updates, [0.0]

    def timed(n: int) -> None:
        t = time.perf_counter()
        updates(n)
        spent[0] += time.perf_counter() - t

    tr._updates = timed
    return lambda: spent[0]


def _bare_updates_per_s(cfg: QMIXConfig, venv, min_seconds: float) -> float:
    """Updates/s of a naive bare TD step of the same networks and batch: the agent MLP on s and
    s' (online and target), the target and online QMIX mixers, the loss, backward, clipping and a
    default Adam, on fixed random tensors: no sampling, no observations, no tricks."""
    B, N, D, S = cfg.batch_size, venv.n_agents, venv.obs_size, venv.state_size
    gen = torch.Generator().manual_seed(0)
    obs, next_obs = torch.rand(B, N, D, generator=gen), torch.rand(B, N, D, generator=gen)
    state, next_state = torch.rand(B, S, generator=gen), torch.rand(B, S, generator=gen)
    action, reward = torch.randint(0, venv.n_actions, (B, N, 1), generator=gen), torch.rand(B, 1, generator=gen)
    agent = AgentNet(D, N, venv.n_actions, cfg.hidden_sizes)
    mixer = build_mixer(cfg.mixer, N, S, cfg.mixer_embed_dim, cfg.hyper_activation, cfg.state_norm)
    target_agent, target_mixer = copy.deepcopy(agent), copy.deepcopy(mixer)
    params = [*agent.parameters(), *mixer.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr)

    def update() -> None:
        with torch.no_grad():
            a_star = agent(next_obs).argmax(-1, keepdim=True)
            q_next = target_mixer(target_agent(next_obs).gather(-1, a_star).squeeze(-1), next_state)
            y = reward + cfg.gamma * q_next
        q = mixer(agent(obs).gather(-1, action).squeeze(-1), state)
        loss = torch.nn.functional.mse_loss(q, y)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()

    for _ in range(3):
        update()
    n, t0 = 0, time.perf_counter()
    while (el := time.perf_counter() - t0) < min_seconds or n < 5:
        update()
        n += 1
    return n / el


def bench_baseline(min_seconds: float = 1.0, repeats: int = 1, batch: int = DEFAULT_BATCH) -> dict:
    """Voronoi/Lloyd baseline on six_agents.yaml: full 2,880-step episodes per minute, flown
    (rollout: Lloyd every re-assignment + greedy control + sim + observations) and scored (metrics);
    flown by the lookahead planner (`baseline.controller: lookahead`, its default settings); and
    flown by a QMIX policy of the profile's network, decentralised (`_random_policy`), on the
    paper's observation and on `observation.kind: waypoint`.

    Quick runs (min_seconds < 1) time a tenth of an episode and scale to full episodes; the
    lookahead, whose cost per step is the same all episode long, is timed on a tenth (quick: a fortieth).
    """

    profile, winds, _, _ = _setup()
    full = profile.episode.steps
    steps = full if min_seconds >= 1.0 else max(1, full // 10)
    timed = load_profile(profile, {"episode.steps": steps})
    fly, score, plan = [], [], []
    policy: dict[str, list] = {"paper": [], "waypoint": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = rollout(timed, winds, make_controller("greedy", timed), 0, range(batch), batch_size=batch)
        t1 = time.perf_counter()
        episode_metrics(traj, timed)
        t2 = time.perf_counter()
        episodes = batch * steps / full  # in full-length episodes
        fly.append(60.0 * episodes / (t1 - t0))
        score.append(60.0 * episodes / (t2 - t1))
        short = max(1, full // (10 if min_seconds >= 1.0 else 40))
        planned = load_profile(profile, {"episode.steps": short, "baseline.controller": "lookahead"})
        t3 = time.perf_counter()
        rollout(planned, winds, make_controller("lookahead", planned), 0, range(batch), batch_size=batch)
        plan.append(60.0 * batch * short / full / (time.perf_counter() - t3))
        for kind, rates in policy.items():
            flown = load_profile(timed, {"observation.kind": kind})
            t4 = time.perf_counter()
            rollout(flown, winds, _random_policy(flown), 0, range(batch), batch_size=batch)
            rates.append(60.0 * episodes / (time.perf_counter() - t4))
    fly_rate, score_rate = float(np.median(fly)), float(np.median(score))
    return {
        "baseline_agents": profile.agents,
        "baseline_batch": batch,
        "baseline_steps_timed": steps,
        "baseline_episodes_per_min": fly_rate,
        "baseline_metrics_episodes_per_min": score_rate,
        "baseline_end_to_end_episodes_per_min": 1.0 / (1.0 / fly_rate + 1.0 / score_rate),
        "lookahead_episodes_per_min": float(np.median(plan)),
        "policy_episodes_per_min": float(np.median(policy["paper"])),
        "policy_waypoint_episodes_per_min": float(np.median(policy["waypoint"])),
    }


def _random_policy(profile) -> QMIXController:
    """The profile's QMIX agent network (qmix.agent_net, hidden_sizes), seeded and untrained, flown
    decentralised as `rlhab evaluate` flies a trained one: each balloon greedy on its own
    observation, each decision held qmix.decision_interval_steps steps. Trained weights take the
    same time."""
    cfg = QMIXConfig.from_profile(profile)
    observe = rollout_observation(cfg.agent_net, profile)
    obs_size = set_obs_size(profile.observation.levels, profile.agents, profile.observation.kind) if observe else profile.obs_size()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        agent = build_agent(cfg.agent_net, obs_size, profile.agents, 3, cfg.hidden_sizes)
    spec = {"agent_names": [f"balloon_{i}" for i in range(profile.agents)], "n_agents": profile.agents, "obs_size": obs_size, "n_actions": 3}
    return QMIXController(QMIXPolicy(agent, spec, cfg.to_dict()), "bench-untrained", cfg.decision_interval_steps, observe)


def bench_report(min_seconds: float = 1.0, repeats: int = 1) -> dict:
    """Report hot paths on six_agents.yaml baseline episodes: GIF frames/s of a full 2,880-step
    episode (`--animate`, 120 frames) and seconds to build `rlhab report` (figures, CSV, HTML)
    from an 8-episode run. Quick runs use a tenth of an episode and 30 frames."""
    import tempfile
    from pathlib import Path


    profile, winds, _, _ = _setup()
    quick = min_seconds < 1.0
    timed = load_profile(profile, {"episode.steps": profile.episode.steps // 10}) if quick else profile
    frames = 30 if quick else 120
    traj = rollout(timed, winds, VoronoiController(timed), 0, range(8))
    rows = episode_metrics(traj, timed)
    anim, build = [], []
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(Path(tmp) / "home")
        write_run(store.new_run_dir("baseline", "bench"), "baseline", "baseline", timed, traj, rows)
        ds = trajectories_dataset(traj, timed)
        for k in range(repeats):
            t0 = time.perf_counter()
            animate_episode(ds, timed, Path(tmp) / "episode.gif", max_frames=frames)
            t1 = time.perf_counter()
            compare_report(store, out_dir=Path(tmp) / f"report-{k}", resamples=1000)
            t2 = time.perf_counter()
            anim.append(t1 - t0)
            build.append(t2 - t1)
    return {
        "report_animation_steps": timed.episode.steps,
        "report_animation_frames": frames,
        "report_animation_frames_per_s": frames / float(np.median(anim)),
        "report_build_s": float(np.median(build)),
    }


# name -> benchmark; other subsystems add theirs here (baseline, train)
BENCHMARKS: dict[str, Callable[..., dict]] = {"sim": bench_sim, "train": bench_train, "baseline": bench_baseline, "report": bench_report}


def run_benchmarks(names: list[str] | None = None, quick: bool = False, threads: int | None = None,
                   extra: dict[str, Callable[..., dict]] | None = None) -> dict:  # fmt: skip
    """The benchmarks `names` (default: all) merged into one dict; torch on `threads` CPU threads
    (default 1, as `rlhab train` runs). `extra`: more benchmarks by name, from modules that need an
    extra (the CLI adds `rlhab.integrations.bench`'s torchrl where it is installed)."""
    import os

    benchmarks = {**BENCHMARKS, **(extra or {})}

    set_torch_threads(threads)

    result = {
        "rlhab_version": __version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }
    for name in names or list(benchmarks):
        if name not in benchmarks:
            raise RlhabError(f"names {name}: unknown benchmark (allowed: {', '.join(benchmarks)})", param="names")
        kwargs = {"min_seconds": 0.2, "repeats": 1} if quick else {}
        if quick and name == "train":
            kwargs["warmup_updates"] = 0
        result.update(benchmarks[name](**kwargs))
    return result
