"""Results reproduce across rlhab versions: small runs pinned against files written by rlhab 0.1.0.

The golden files in tests/data/pins/ were produced by the code before the one-source-of-each-fact
restructuring (commit 6236ed7) with exactly the commands below; a refactor, a speed-up or a new
feature must leave them byte-identical. Never regenerate them to make this test pass: a change
that alters them is a change of results and must be announced in CHANGELOG.md.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

PINS = Path(__file__).parent / "data" / "pins"

# the real six-agent profile shrunk to seconds (3 balloons, 240-step episodes, a 16-unit network)
TRAIN_SETS = {
    "agents": "3",
    "episode.steps": "240",
    "qmix.decision_interval_steps": "5",
    "qmix.num_envs": "4",
    "qmix.total_steps": "1920",
    "qmix.learning_starts": "240",
    "qmix.batch_size": "16",
    "qmix.buffer_size": "1000",
    "qmix.hidden_sizes": "[16]",
    "qmix.mixer_embed_dim": "8",
    "qmix.updates_per_env_step": "0.25",
    "qmix.epsilon_decay_steps": "960",
    "qmix.target_update_interval": "5",
    "qmix.eval_interval_steps": "960",
    "qmix.eval_episodes": "2",
    "qmix.checkpoint_interval_steps": "960",
    "qmix.log_interval_steps": "240",
}


def _rlhab(*args: str, home: Path) -> None:
    exe = Path(sys.executable).with_name("rlhab")
    env = {**os.environ, "RLHAB_HOME": str(home), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([str(exe), *args], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def pinned_runs(root: Path, home: Path) -> dict[str, Path]:
    """The three pinned commands; returns their run folders."""
    runs = {"baseline": root / "baseline", "train": root / "train", "evaluate": root / "evaluate"}
    _rlhab("baseline", "--profile", "six_agents.yaml", "--episodes", "4", "--set", "episode.steps=240", "--seed", "3",
           "--out", str(runs["baseline"]), home=home)  # fmt: skip
    sets = [a for k, v in TRAIN_SETS.items() for a in ("--set", f"{k}={v}")]
    _rlhab("train", *sets, "--seed", "0", "--threads", "1", "--out", str(runs["train"]), home=home)
    _rlhab("evaluate", "--run", str(runs["train"]), "--episodes", "4", "--seed", "3", "--out", str(runs["evaluate"]), home=home)
    return runs


def metrics_without_wall_time(path: Path) -> str:
    """metrics.csv less its wall_s column (the only column that depends on the machine)."""
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index("wall_s")
    return "\n".join(",".join(c for j, c in enumerate(ln.split(",")) if j != col) for ln in lines) + "\n"


def checkpoint_digest(path: Path) -> str:
    """sha256 over every tensor of the learner (networks, targets, optimiser), by name, shape and bytes."""
    import torch

    h = hashlib.sha256()

    def walk(prefix: str, value) -> None:
        if isinstance(value, torch.Tensor):
            h.update(f"{prefix}{tuple(value.shape)}{value.dtype}".encode())
            h.update(value.detach().contiguous().numpy().tobytes())
        elif isinstance(value, dict):
            for k in sorted(value, key=str):
                walk(f"{prefix}.{k}", value[k])
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(f"{prefix}[{i}]", v)

    walk("learner", torch.load(path, map_location="cpu", weights_only=True)["learner"])
    return h.hexdigest()


@pytest.fixture(scope="module")
def runs(tmp_path_factory, embedded_store_root):
    return pinned_runs(tmp_path_factory.mktemp("pins"), embedded_store_root)


def test_a_small_baseline_run_reproduces_its_pinned_episodes(runs):
    assert (runs["baseline"] / "episodes.csv").read_text() == (PINS / "baseline_episodes.csv").read_text()


def test_a_tiny_training_reproduces_its_pinned_metrics_and_weights(runs):
    assert metrics_without_wall_time(runs["train"] / "metrics.csv") == (PINS / "train_metrics.csv").read_text()
    digests = {name: checkpoint_digest(runs["train"] / "checkpoints" / f"{name}.pt") for name in ("best", "last")}
    assert digests == dict(ln.split() for ln in (PINS / "train_weights.sha256").read_text().splitlines())


def test_a_tiny_evaluate_reproduces_its_pinned_episodes(runs):
    assert (runs["evaluate"] / "episodes.csv").read_text() == (PINS / "evaluate_episodes.csv").read_text()
