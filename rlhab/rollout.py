"""Fly any controller over seeded episodes on the batched core and record every step.

Episode i of seed S is the same episode for every controller: the simulator draws its start
positions, altitudes, start time and every vertical-rate draw from (S, i) alone at reset, and
each batch's arithmetic is per episode, so the recorded numbers do not depend on `batch_size`
or on which episodes share a batch. `evaluate` and `baseline` therefore compare point by point.

A controller (`rlhab.controllers.Controller`) sees a `rlhab.views.ForecastView` placed at the
current step (the forecast, the frame, the balloons' positions and time: never the truth wind
or the pre-drawn noise) and the observations, and returns actions [E, A] in {0, 1, 2}. The
team reward is `rlhab.rewards`' `reward.kind`.

With `checkpoint_dir`, each finished batch is saved there (atomically, with its own copy of
the key: profile hash, controller fingerprint, seed, episodes) and a later call with the same
profile, seed and controller picks up the episodes already done: interrupted work resumes
instead of starting over; a damaged or foreign batch is run again.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from rlhab.controllers import Controller
from rlhab.errors import StoreError
from rlhab.observe import Observer
from rlhab.profile.limits import DEFAULT_BATCH
from rlhab.rewards import reward_function
from rlhab.sim import Simulator
from rlhab.store import atomic_path, atomic_write_json
from rlhab.views import ForecastView


@dataclass(frozen=True)
class Trajectories:
    """Every step of a set of episodes. Step axis has T + 1 entries: 0 is the start state.

    Arrays are [E, T + 1, A] unless noted; `action[:, t]` is the action taken AT state t (-1 at
    t = T) and `reward[:, t]` the team reward received on arriving at state t (0 at t = 0).
    """

    seed: int
    episode: np.ndarray  # [E] int64
    start_time_s: np.ndarray  # [E] float64 seconds since 1970-01-01 UTC
    x_km: np.ndarray  # float32
    y_km: np.ndarray  # float32
    lat: np.ndarray  # float64
    lon: np.ndarray  # float64
    altitude_km: np.ndarray  # float32
    inside: np.ndarray  # bool
    outside_data: np.ndarray  # bool: the truth or forecast lookup left the data
    action: np.ndarray  # int8
    reward: np.ndarray  # [E, T + 1] float32
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # name -> float32, NaN at t = T

    @property
    def n_episodes(self) -> int:
        return self.x_km.shape[0]

    @property
    def n_steps(self) -> int:
        """T, the number of steps taken (the step axis holds T + 1 states)."""
        return self.x_km.shape[1] - 1

    @property
    def n_agents(self) -> int:
        return self.x_km.shape[2]

    def arrays(self) -> dict[str, np.ndarray]:
        """Every per-episode array by name, extras prefixed ``extra:``."""
        names = ("episode", "start_time_s", "x_km", "y_km", "lat", "lon", "altitude_km", "inside", "outside_data", "action", "reward")
        out = {n: getattr(self, n) for n in names}
        out.update({f"extra:{k}": v for k, v in self.extras.items()})
        return out

    @classmethod
    def from_arrays(cls, seed: int, arrays: dict[str, np.ndarray]) -> "Trajectories":
        extras = {k.removeprefix("extra:"): v for k, v in arrays.items() if k.startswith("extra:")}
        plain = {k: v for k, v in arrays.items() if not k.startswith("extra:")}
        return cls(seed=int(seed), extras=extras, **plain)

    def take(self, index: np.ndarray) -> "Trajectories":
        """The episodes at positions `index`, in that order."""
        return Trajectories.from_arrays(self.seed, {k: v[index] for k, v in self.arrays().items()})

    @classmethod
    def concat(cls, parts: Sequence["Trajectories"]) -> "Trajectories":
        if not parts:
            raise ValueError("nothing to concatenate")
        keys = parts[0].arrays().keys()
        if any(p.arrays().keys() != keys or p.seed != parts[0].seed for p in parts):
            raise ValueError("trajectories of different seeds or variables cannot be joined")
        return cls.from_arrays(parts[0].seed, {k: np.concatenate([p.arrays()[k] for p in parts]) for k in keys})


@dataclass(frozen=True)
class _Flight:
    """What every batch of a rollout shares: the core, the controller's view, observer and reward."""

    sim: Simulator
    view: ForecastView
    observer: Observer
    reward: Callable


def _rollout_batch(flight: _Flight, controller: Controller, seed: int, episodes: np.ndarray, progress) -> Trajectories:
    sim, observer = flight.sim, flight.observer
    state = sim.reset(seed, episodes)
    now = flight.view.at(state)
    observed = observer(now)
    controller.reset(now, observed)
    E, A, T = len(episodes), sim.n_agents, sim.steps
    shape = (E, T + 1, A)
    x = np.empty(shape, np.float32)
    y = np.empty(shape, np.float32)
    lat = np.empty(shape, np.float64)
    lon = np.empty(shape, np.float64)
    alt = np.empty(shape, np.float32)
    inside = np.empty(shape, bool)
    outside = np.empty(shape, bool)
    action = np.full(shape, -1, np.int8)
    reward = np.zeros((E, T + 1), np.float32)
    extras: dict[str, np.ndarray] = {}

    def record(t: int) -> None:
        x[:, t], y[:, t], alt[:, t] = state.x_km, state.y_km, state.alt_km
        lat[:, t], lon[:, t] = sim.latlon(state)
        inside[:, t] = observed.team.inside
        outside[:, t] = state.outside_data | observed.outside_data

    record(0)
    for t in range(T):
        a = np.asarray(controller.act(now, observed))
        if a.shape != (E, A):
            raise ValueError(f"controller {controller.name}: actions must have shape {(E, A)}, got {a.shape}")
        action[:, t] = a
        for name, value in controller.extras().items():
            value = np.asarray(value)
            if value.shape != (E, A):
                raise ValueError(f"controller {controller.name}: extra {name!r} must have shape {(E, A)}, got {value.shape}")
            if name not in extras:
                extras[name] = np.full(shape, np.nan, np.float32)
            extras[name][:, t] = value
        state = sim.step(state, a)
        now = flight.view.at(state)
        observed = observer(now)
        reward[:, t + 1] = flight.reward(observed.team)
        record(t + 1)
        if progress is not None:
            progress(E)
    return Trajectories(
        seed=int(seed),
        episode=episodes.astype(np.int64),
        start_time_s=state.start_time_s.astype(np.float64),
        x_km=x,
        y_km=y,
        lat=lat,
        lon=lon,
        altitude_km=alt,
        inside=inside,
        outside_data=outside,
        action=action,
        reward=reward,
        extras=extras,
    )


# ---- checkpoints: finished batches, so an interrupted rollout resumes ---------------------------
def _checkpoint_key(profile, controller: Controller, seed: int) -> dict:
    fingerprint = getattr(controller, "fingerprint", "")
    return {
        "profile_sha256": hashlib.sha256(profile.to_yaml().encode("utf-8")).hexdigest(),
        "controller": controller.name,
        "controller_fingerprint": str(fingerprint),
        "seed": int(seed),
    }


def _open_checkpoints(checkpoint_dir: Path, key: dict, shape: tuple[int, int]) -> dict[int, tuple[Trajectories, int]]:
    """episode -> (batch, row) for every finished batch saved under the same key.

    A batch counts only if it reads whole, carries the same key itself (so losing key.json can
    never let another seed's batch in) and has this run's (steps + 1, agents); anything else
    is a leftover to run again.
    """
    key_path = checkpoint_dir / "key.json"
    if key_path.is_file():
        try:
            saved = json.loads(key_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            saved = None
        if saved != key:
            raise StoreError(
                f"{checkpoint_dir}: holds an unfinished run with other settings (profile, seed or "
                "controller); use another output folder or delete that one"
            )
    else:
        checkpoint_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(key_path, key)
    done: dict[int, tuple[Trajectories, int]] = {}
    for path in sorted(checkpoint_dir.glob("batch-*.npz")):
        part = _read_batch(path, key, shape)
        if part is None:
            continue  # unreadable, foreign or stale: simply run again
        for row, ep in enumerate(part.episode.tolist()):
            done[int(ep)] = (part, row)
    return done


_KEY_ARRAY = "__key__"  # the batch's own copy of the checkpoint key, with its episodes


def _batch_key(key: dict, episodes: np.ndarray) -> str:
    return json.dumps({**key, "episodes": [int(e) for e in episodes]}, sort_keys=True)


def _read_batch(path: Path, key: dict, shape: tuple[int, int]) -> Trajectories | None:
    """A saved batch if it is whole and was saved under `key`, else None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        own_key = str(arrays.pop(_KEY_ARRAY))
        part = Trajectories.from_arrays(key["seed"], arrays)
        n = part.n_episodes
        whole = part.x_km.shape == (n, *shape) and all(len(v) == n for v in arrays.values()) and part.reward.shape == (n, shape[0])
    except (OSError, EOFError, ValueError, TypeError, KeyError, IndexError, zipfile.BadZipFile, zlib.error):
        return None
    return part if whole and n > 0 and own_key == _batch_key(key, part.episode) else None


def _save_checkpoint(checkpoint_dir: Path, key: dict, part: Trajectories) -> None:
    final = checkpoint_dir / f"batch-{int(part.episode[0]):08d}-{part.n_episodes:05d}.npz"
    with atomic_path(final, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **part.arrays(), **{_KEY_ARRAY: np.array(_batch_key(key, part.episode))})


def rollout(
    profile,
    winds,
    controller: Controller,
    seed: int,
    episodes: Sequence[int],
    batch_size: int = DEFAULT_BATCH,
    progress: Callable[[int], None] | None = None,
    checkpoint_dir: Path | None = None,
) -> Trajectories:
    """Fly `controller` over episodes `episodes` of `seed`; returns them in the order given.

    `progress(k)` is called after every simulated step with k = episodes in the batch (so a bar
    whose total is ``len(episodes) * profile.episode.steps`` advances smoothly; episodes resumed
    from `checkpoint_dir` are reported once, up front).
    """
    idx = np.asarray(list(episodes), dtype=np.int64)
    if idx.ndim != 1 or len(idx) == 0:
        raise ValueError("episodes must be a non-empty sequence of episode indices")
    if np.any(idx < 0) or len(np.unique(idx)) != len(idx):
        raise ValueError("episodes must be distinct non-negative indices")
    if batch_size < 1:
        raise ValueError("batch_size must be >= 1")
    sim = Simulator(profile, winds)
    view = ForecastView.of(sim)
    flight = _Flight(sim, view, Observer(view, profile), reward_function(profile.reward))
    done: dict[int, tuple[Trajectories, int]] = {}
    key = _checkpoint_key(profile, controller, seed)
    if checkpoint_dir is not None:
        checkpoint_dir = Path(checkpoint_dir)
        done = _open_checkpoints(checkpoint_dir, key, (sim.steps + 1, sim.n_agents))
        resumed = sum(int(e) in done for e in idx)
        if progress is not None and resumed:
            progress(resumed * sim.steps)
    todo = np.array([e for e in idx if int(e) not in done], dtype=np.int64)
    for start in range(0, len(todo), batch_size):
        part = _rollout_batch(flight, controller, seed, todo[start : start + batch_size], progress)
        if checkpoint_dir is not None:
            _save_checkpoint(checkpoint_dir, key, part)
        for row, ep in enumerate(part.episode.tolist()):
            done[int(ep)] = (part, row)
    # join in the requested order: group consecutive rows that come from the same batch
    pieces: list[Trajectories] = []
    run: list[int] = []
    current = None
    for e in idx.tolist():
        part, row = done[e]
        if part is not current and run:
            pieces.append(current.take(np.array(run)))
            run = []
        current = part
        run.append(row)
    pieces.append(current.take(np.array(run)))
    return pieces[0] if len(pieces) == 1 else Trajectories.concat(pieces)
