"""A policy trained elsewhere (BenchMARL's MAPPO, IPPO, QMIX ...) as plain tensors: an MLP from a
balloon's local observation to one score per action, flown greedy and decentralised.

`rlhab train --algorithm mappo` exports the actor into checkpoints/best.pt and last.pt in this
format, so `rlhab evaluate` flies it with torch alone (no torchrl, no benchmarl) and reads the
file with ``torch.load(..., weights_only=True)``:

    format "rlhab-actor"; algorithm; spec {n_agents, obs_size, n_actions, agent_names};
    config {decision_interval_steps, agent_net: "mlp", ...}; counters {env_steps};
    layers: ["linear", "Tanh", "linear", ...]; params {"0.weight": [out, in] ...}
    (shared: false -> every tensor has a leading [n_agents] dim, one network per balloon)

The scores are logits (MAPPO, IPPO, MASAC: the greedy action is the distribution's mode) or
action values (QMIX, VDN, IQL); either way the action is their argmax.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rlhab.errors import RlhabError

ACTOR_FORMAT = "rlhab-actor"
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus", "Mish")


class ActorPolicy:
    """Greedy actions of an exported MLP actor on each balloon's own observation."""

    def __init__(self, sd: dict):
        self.spec, self.config = dict(sd["spec"]), dict(sd["config"])
        self.layers, self.shared = list(sd["layers"]), bool(sd["shared"])
        self.params = {k: v.float() for k, v in sd["params"].items()}
        self.agent_names = list(self.spec["agent_names"])
        self.acts = {i: getattr(torch.nn, name)() for i, name in enumerate(self.layers) if name != "linear"}

    def scores(self, obs: torch.Tensor) -> torch.Tensor:
        """[E, N, D] -> [E, N, n_actions]."""
        x = obs
        for i, kind in enumerate(self.layers):
            if kind != "linear":
                x = self.acts[i](x)
                continue
            w, b = self.params[f"{i}.weight"], self.params[f"{i}.bias"]
            x = x @ w.T + b if self.shared else torch.einsum("enk,nok->eno", x, w) + b
        return x

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """obs [E, N, D] -> greedy actions [E, N] int64."""
        with torch.no_grad():
            return self.scores(torch.as_tensor(np.asarray(obs, dtype=np.float32))).argmax(dim=-1).numpy()


def load_actor(path: Path) -> dict:
    """An exported actor read back (weights_only) and checked, or one RlhabError naming the file."""
    path = Path(path)
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated or foreign file: say which, not a traceback
        raise RlhabError(f"{path}: corrupt or not written by rlhab (cannot be read: {type(err).__name__})") from None
    try:
        check_actor(sd)
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        why = f"lacks {err.args[0]!r}" if isinstance(err, KeyError) else " ".join(str(err).split())[:160]
        raise RlhabError(f"{path}: corrupt or not written by rlhab ({why})") from None
    return sd


def is_actor_file(path: Path) -> bool:
    """Whether a checkpoint file is an exported actor (else it is rlhab's own QMIX checkpoint)."""
    try:
        sd = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception:
        return False
    return isinstance(sd, dict) and sd.get("format") == ACTOR_FORMAT


def check_actor(sd) -> None:
    """Raise KeyError/TypeError/ValueError unless `sd` is a whole actor whose sizes fit its spec."""
    if not isinstance(sd, dict) or sd.get("format") != ACTOR_FORMAT:
        raise ValueError("not an rlhab actor checkpoint")
    spec, layers = sd["spec"], sd["layers"]
    N, D, A = (spec[k] for k in ("n_agents", "obs_size", "n_actions"))
    if len(spec["agent_names"]) != N or not all(isinstance(n, int) and n >= 1 for n in (N, D, A)):
        raise ValueError(f"spec {spec!r} is not a network's sizes")
    bad = [k for k in layers if k != "linear" and k not in ACTIVATIONS]
    if bad:
        raise ValueError(f"layer {bad[0]!r} (allowed: linear, {', '.join(ACTIVATIONS)})")
    width = D
    for i, kind in enumerate(layers):
        if kind == "linear":
            w = sd["params"][f"{i}.weight"]
            lead = () if sd["shared"] else (N,)
            if tuple(w.shape[:-2]) != lead or w.shape[-1] != width or tuple(sd["params"][f"{i}.bias"].shape) != (*lead, w.shape[-2]):
                raise ValueError(f"layer {i}: weights of shape {tuple(w.shape)} do not follow width {width}")
            width = w.shape[-2]
    if width != A:
        raise ValueError(f"the last layer gives {width} scores, not one per action ({A})")
    int(sd["config"]["decision_interval_steps"])
    int(sd["counters"]["env_steps"])
