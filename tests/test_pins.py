"""Results reproduce: what is bit-identical on every machine is pinned against golden files; what
holds only on one machine is checked by doing it twice (docs/reproducibility.md).

1. The simulator, the baseline and a given checkpoint's evaluation: pinned byte for byte. The
   baseline and evaluation pins in tests/data/pins/ were rewritten in 0.2.0 with the commands
   below, when the wind lookup stopped summing its corners through the BLAS (whose kernels,
   chosen per CPU, had made the 0.1.0 pins hold on AVX-512 machines only); the metrics pin
   (train_metrics.csv) is 0.1.0's. The simulator's numbers are also checked not to change with
   the BLAS kernel or numpy's SIMD level, forced down on this machine. The checkpoint evaluated
   (train_run/) is the tiny training below as trained on an AMD EPYC.
2. A training, on one machine with the same versions and thread count: bit-identical, so it is
   trained twice here and every metric and tensor compared.
3. A training across CPU families: MKL's matrix products differ between Intel and AMD in the
   last bits, and training amplifies that until its curves diverge (after about 1,200 steps of
   the tiny training). What holds is pinned: the first logged update within a relative 1e-6,
   and the schedule columns exactly.

Never regenerate the golden files to make this test pass: a change that alters them is a change
of results and must be announced in CHANGELOG.md.
"""

from __future__ import annotations

import hashlib
import os
import platform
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


def _rlhab(*args: str, home: Path, env: dict[str, str] | None = None) -> None:
    exe = Path(sys.executable).with_name("rlhab")
    env = {**os.environ, "RLHAB_HOME": str(home), "OMP_NUM_THREADS": "1", **(env or {})}
    proc = subprocess.run([str(exe), *args], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def pinned_runs(root: Path, home: Path) -> dict[str, Path]:
    """The pinned commands (the training twice); returns their run folders."""
    runs = {k: root / k for k in ("baseline", "train", "train_again", "evaluate")}
    _rlhab("baseline", "--profile", "six_agents.yaml", "--episodes", "4", "--set", "episode.steps=240", "--seed", "3",
           "--out", str(runs["baseline"]), home=home)  # fmt: skip
    sets = [a for k, v in TRAIN_SETS.items() for a in ("--set", f"{k}={v}")]
    for name in ("train", "train_again"):
        _rlhab("train", *sets, "--seed", "0", "--threads", "1", "--out", str(runs[name]), home=home)
    _rlhab("evaluate", "--run", str(PINS / "train_run"), "--episodes", "4", "--seed", "3", "--out", str(runs["evaluate"]), home=home)
    return runs


def metrics_without_wall_time(path: Path) -> str:
    """metrics.csv less its wall_s column (the only column that depends on the machine)."""
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index("wall_s")
    return "\n".join(",".join(c for j, c in enumerate(ln.split(",")) if j != col) for ln in lines) + "\n"


def checkpoint_digest(path: Path) -> str:
    """sha256 over every tensor of a checkpoint (learner, optimiser, random states), by name, shape and bytes."""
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

    walk("", torch.load(path, map_location="cpu", weights_only=True))
    return h.hexdigest()


def metric_rows(path: Path) -> list[dict[str, str]]:
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    return [dict(zip(head, ln.split(","))) for ln in lines[1:]]


@pytest.fixture(scope="module")
def runs(tmp_path_factory, embedded_store_root):
    return pinned_runs(tmp_path_factory.mktemp("pins"), embedded_store_root)


def test_a_small_baseline_run_reproduces_its_pinned_episodes(runs):
    assert (runs["baseline"] / "episodes.csv").read_text() == (PINS / "baseline_episodes.csv").read_text()


def portable_kernels_env() -> dict[str, str]:
    """The environment that makes this machine compute as a lesser CPU would: the plainest
    OpenBLAS kernel and numpy's SIMD dispatch off (every optional feature it found)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    env = {"NPY_DISABLE_CPU_FEATURES": " ".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f))}
    if platform.machine() in ("x86_64", "AMD64"):
        env["OPENBLAS_CORETYPE"] = "Prescott"  # SSE3: no AVX, no FMA
    return env


def test_the_baseline_does_not_depend_on_the_cpus_kernels(tmp_path, embedded_store_root):
    out = tmp_path / "baseline"
    _rlhab("baseline", "--profile", "six_agents.yaml", "--episodes", "4", "--set", "episode.steps=240", "--seed", "3",
           "--out", str(out), home=embedded_store_root, env=portable_kernels_env())  # fmt: skip
    assert (out / "episodes.csv").read_text() == (PINS / "baseline_episodes.csv").read_text()


def test_a_training_repeats_bit_for_bit_on_one_machine(runs):
    a, b = runs["train"], runs["train_again"]
    assert metrics_without_wall_time(a / "metrics.csv") == metrics_without_wall_time(b / "metrics.csv")
    for name in ("best", "last"):
        assert checkpoint_digest(a / "checkpoints" / f"{name}.pt") == checkpoint_digest(b / "checkpoints" / f"{name}.pt")


# the schedules are exact everywhere; the first update's loss and Q agree to ~1e-8 across Intel and AMD
EXACT_COLUMNS = ("env_steps", "episodes", "charts/epsilon")
FIRST_UPDATE_COLUMNS = ("losses/td_loss", "losses/q_mean")
FIRST_UPDATE_RTOL = 1e-6


def test_a_training_on_any_cpu_matches_its_pin_where_that_holds(runs):
    got, pinned = metric_rows(runs["train"] / "metrics.csv"), metric_rows(PINS / "train_metrics.csv")
    assert [[r[c] for c in EXACT_COLUMNS] for r in got] == [[r[c] for c in EXACT_COLUMNS] for r in pinned]
    for c in FIRST_UPDATE_COLUMNS:
        assert float(got[0][c]) == pytest.approx(float(pinned[0][c]), rel=FIRST_UPDATE_RTOL), c


def test_a_given_checkpoint_evaluates_to_its_pinned_episodes(runs):
    assert (runs["evaluate"] / "episodes.csv").read_text() == (PINS / "evaluate_episodes.csv").read_text()


def test_run_json_records_the_machine(runs):
    import json

    from rlhab.runs.machine import machine_info

    here = machine_info()
    for name in ("baseline", "train", "evaluate"):
        block = json.loads((runs[name] / "run.json").read_text())["machine"]
        assert block["cpu"] == here["cpu"] and block["numpy"] == here["numpy"] and block["arch"] == here["arch"]
        assert block["torch"].split("+")[0] == here["torch"].split("+")[0]
    train = json.loads((runs["train"] / "run.json").read_text())["machine"]
    assert train["threads"] == 1 and train["blas"]  # torch's BLAS and capability, e.g. "mkl, AVX512"
