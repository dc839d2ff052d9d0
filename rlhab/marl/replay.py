"""A ring replay buffer of named, compact fields.

What a transition (one decision) holds is chosen by the environment adaptor (`rlhab.marl.vec`):
for rlhab's own environment the balloons' positions and altitudes before and after, and the time,
from which observations and the global state are recomputed at sampling time (6 agents: 163
bytes a transition, against 12.5 kB for float32 observations and states before and after; 1e6
transitions of 11 agents take 288 MB); for a generic PettingZoo env the observations and states. Actions, the team
reward and the termination flag (truncation is not stored: it bootstraps) are added here.
"""

from __future__ import annotations

import numpy as np
import torch

from rlhab.errors import RlhabError

FieldSpec = dict[str, tuple[tuple[int, ...], np.dtype]]


DEMO = "demo"  # the column that marks demonstration rows (`qmix.demonstrations`), only where there are any


class ReplayBuffer:
    """`capacity` rows; with `demo_column` a boolean column `demo` marks demonstration rows, and
    `keep()` makes the rows added so far permanent: the ring then wraps over the rest only."""

    def __init__(self, capacity: int, fields: FieldSpec, n_agents: int, demo_column: bool = False):
        self.capacity = int(capacity)
        spec: FieldSpec = dict(fields)
        spec["action"] = ((n_agents,), np.dtype(np.int8))
        spec["reward"] = ((), np.dtype(np.float32))
        spec["terminated"] = ((), np.dtype(np.bool_))
        if demo_column:
            spec[DEMO] = ((), np.dtype(np.bool_))
        self.spec = spec
        self.data = {k: np.zeros((self.capacity, *shape), dtype=dt) for k, (shape, dt) in spec.items()}
        self.pos = 0
        self.size = 0
        self.kept = 0  # rows at the front that are never overwritten (the demonstrations)

    def keep(self) -> int:
        """Make every row added so far permanent (before the ring has wrapped); returns their count."""
        if self.size >= self.capacity:
            raise RlhabError(f"buffer_size {self.capacity}: the demonstrations fill the replay; it must hold more rows than they take",
                             param="buffer_size")  # fmt: skip
        self.kept = self.size
        return self.kept

    def bytes_per_transition(self) -> int:
        return sum(int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize for shape, dt in self.spec.values())

    def add(self, rows: dict[str, np.ndarray]) -> None:
        """Append a batch of transitions: each field [n, ...]."""
        n, k0, ring = len(rows["reward"]), self.kept, self.capacity - self.kept
        idx = k0 + (self.pos - k0 + np.arange(n)) % ring
        for k, arr in self.data.items():
            arr[idx] = rows[k] if k != DEMO or DEMO in rows else False  # the trainer's own rows are no demonstrations
        self.pos = int(k0 + (self.pos - k0 + n) % ring)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, n: int, rng: np.random.Generator, kept_only: bool = False) -> dict[str, np.ndarray]:
        """n rows drawn uniformly (with replacement) from the filled rows, or from the kept ones only."""
        idx = rng.integers(0, self.kept if kept_only else self.size, n)
        return {k: arr[idx] for k, arr in self.data.items()}

    # ---- checkpoints: torch tensors only, so torch.load(weights_only=True) reads them -----------
    def state_dict(self) -> dict:
        # the ring's order is kept as is: only the filled part is written
        sd = {
            "capacity": self.capacity,
            "pos": self.pos,
            "size": self.size,
            "fields": {k: torch.from_numpy(np.ascontiguousarray(arr[: self.size])) for k, arr in self.data.items()},
        }
        if self.kept:  # written only where there are kept rows: other checkpoints stay as they were
            sd["kept"] = self.kept
        return sd

    def load_state_dict(self, sd: dict) -> None:
        if int(sd["capacity"]) != self.capacity:
            raise RlhabError(
                f"buffer_size {self.capacity}: the checkpoint's replay holds {int(sd['capacity'])} transitions; "
                "resume with the checkpoint's own settings",
                param="buffer_size",
            )
        if set(sd["fields"]) != set(self.data):
            raise RlhabError(f"replay checkpoint: fields {', '.join(sorted(sd['fields']))} are not this environment's "
                             f"({', '.join(sorted(self.data))})")  # fmt: skip
        self.pos, self.size, self.kept = int(sd["pos"]), int(sd["size"]), int(sd.get("kept", 0))
        for k, t in sd["fields"].items():
            self.data[k][: self.size] = t.numpy()
