"""How much of the planner's flight can a policy read off its observation? (docs/results.md, "What limits the clone")

Takes a `rlhab train` run folder made with `qmix.demonstrations: lookahead` (its last.pt holds the
demonstrations), flies the same demonstration episodes again with the planner to record the
target altitude of the plan it flies at each decision (the labels are checked to be the ones in
the replay), then fits small networks by cross-entropy on episodes 0 .. 3/4 of them and scores
the rest, for each set of inputs:

    obs                    the balloon's observation and its one-hot index
    obs + previous action  the action it took at the last decision
    obs + plan target      the planner's current target altitude minus the balloon's (an oracle)

and the same observation predicting the target itself (the nearest of the forecast's levels).
Deterministic for a run folder: every draw comes from seeded generators.

    RLHAB_HOME=... python tools/planner_predictability.py RUN_DIR [--updates 4000] [--hidden 256,256,256]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from rlhab.controllers import make_controller
from rlhab.marl.demos import _demo_env, _teams
from rlhab.marl.policy import load_checkpoint
from rlhab.marl.qmix import QMIXConfig
from rlhab.runs import existing_checkpoint, read_profile
from rlhab.sim import Simulator
from rlhab.winds import load_winds


def replay_demonstrations(run: Path):
    """(obs [D, E, A, O], planner actions [D, E, A], plan target km, altitude km, levels km) of the run's demonstrations."""
    profile, sd = read_profile(run), load_checkpoint(existing_checkpoint(run, "last"))
    cfg = QMIXConfig.from_dict({**sd["config"], "device": "cpu"})
    if cfg.demonstrations != "lookahead" or cfg.agent_net != "mlp":
        raise SystemExit(f"{run}: needs a run with qmix.demonstrations lookahead and qmix.agent_net mlp")
    sim = Simulator(profile, load_winds(profile))
    replay = sd["replay"]["fields"]["action"][: int(sd["replay"].get("kept", 0))].numpy()
    env, planner = _demo_env(SimpleNamespace(cfg=cfg), sim), make_controller("lookahead", profile)  # the demonstration seed's episodes
    for _, _, view, _ in _teams(env):
        planner.reset(view, None)
    obs, act, target, alt = [], [], [], []
    for _ in range(sim.steps // cfg.decision_interval_steps):
        view = env.view.at(env.state)
        a = planner.act(view, None)
        obs.append(env.obs.copy())
        act.append(a)
        alt.append(view.alt_km.copy())
        target.append(planner.extras()["target_altitude_km"].astype(np.float64))
        env.step(a)
    act = np.stack(act)
    if not np.array_equal(act.reshape(replay.shape), replay):
        raise SystemExit(f"{run}: the planner's flight here differs from the demonstrations in its replay")
    return np.stack(obs), act, np.stack(target), np.stack(alt), env.view.levels_km


def held_out_accuracy(x: np.ndarray, y: np.ndarray, train: np.ndarray, classes: int, hidden: list[int], updates: int) -> tuple[float, np.ndarray]:
    """Fit an MLP (ReLU, Adam 1e-3, batches of 512) on rows `train`; (accuracy on the others, their predictions)."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    layers, width = [], x.shape[1]
    for h in hidden:
        layers, width = layers + [torch.nn.Linear(width, h), torch.nn.ReLU()], h
    net = torch.nn.Sequential(*layers, torch.nn.Linear(width, classes))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    xt, yt = torch.tensor(x[train]), torch.tensor(y[train])
    for _ in range(updates):
        idx = torch.randint(0, len(xt), (512,), generator=g)
        loss = torch.nn.functional.cross_entropy(net(xt[idx]), yt[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = net(torch.tensor(x[~train])).argmax(-1).numpy()
    return float((pred == y[~train]).mean()), pred


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--updates", type=int, default=4000)
    ap.add_argument("--hidden", default="256,256,256")
    args = ap.parse_args()
    torch.set_num_threads(1)
    hidden = [int(h) for h in args.hidden.split(",")]
    obs, act, target, alt, levels = replay_demonstrations(args.run)
    D, E, A, _ = obs.shape
    onehot = np.broadcast_to(np.eye(A, dtype=np.float32), (D, E, A, A))
    prev = np.zeros((D, E, A, 3), np.float32)
    prev[1:] = np.eye(3, dtype=np.float32)[act[:-1]]
    dz = ((target - alt) / 10.0).astype(np.float32)[..., None]
    train = np.broadcast_to((np.arange(E) < E * 3 // 4)[None, :, None], (D, E, A)).reshape(-1)
    y = act.reshape(-1).astype(np.int64)
    print(f"{args.run}: {D * E:,} decisions of {A} balloons; planner actions held out: episodes {E * 3 // 4}-{E - 1}")
    for name, parts in (("obs", [obs, onehot]), ("obs + previous action", [obs, onehot, prev]), ("obs + plan target", [obs, onehot, dz])):
        x = np.concatenate(parts, axis=-1).reshape(D * E * A, -1).astype(np.float32)
        print(f"  action from {name:<22} {held_out_accuracy(x, y, train, 3, hidden, args.updates)[0]:.3f}")
    cls = np.abs(target[..., None] - levels).argmin(-1).reshape(-1)
    x = np.concatenate([obs, onehot], axis=-1).reshape(D * E * A, -1).astype(np.float32)
    acc, pred = held_out_accuracy(x, cls, train, len(levels), hidden, args.updates)
    within = float((np.abs(levels[pred] - levels[cls[~train]]) <= 1.0).mean())
    print(f"  plan target level from obs   {acc:.3f} (within 1 km: {within:.3f})")


if __name__ == "__main__":
    main()
