"""run.json's `machine` block: the facts that decide a run's floating-point numbers.

A training is bit-identical only on the same CPU family, library versions and thread count
(docs/reproducibility.md): torch's matrix products come from MKL, whose kernels differ between
Intel and AMD processors in the last bits, and a training amplifies such a difference until its
metrics diverge. A user comparing two runs reads here why they may differ; `rlhab report` says
so when it pools or pairs learned runs of different machines (`machine_signature`).

    cpu       the processor's model name (/proc/cpuinfo), else what `platform` knows
    arch      the instruction set (x86_64, aarch64, ...)
    torch     torch's version (read without importing torch when the run did not use it)
    numpy     numpy's version
    blas      torch's BLAS and ATen's CPU capability ("mkl, AVX512"), when the run used torch
    threads   torch's intra-op CPU threads, when the run used torch
    env       the environment variables that change those kernels, where set
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import re
import sys
from pathlib import Path

import numpy as np

# each selects other float kernels or changes their reduction order when set
NUMERICS_ENV = ("MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "OMP_NUM_THREADS",
                "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")  # fmt: skip
# what makes two runs' numbers comparable bit for bit (env is recorded for the reader, not compared)
SIGNATURE_KEYS = ("cpu", "arch", "torch", "numpy", "blas", "threads")


@functools.cache
def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The processor's model name, e.g. "AMD EPYC" or "Intel(R) Xeon(R) Platinum 8488C"."""
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    # x86 says "model name"; arm64 kernels often give only "CPU implementer"/"CPU part"
    for key in ("model name", "Hardware", "Processor"):
        if m := re.search(rf"^{key}\s*:\s*(.+)$", text, re.MULTILINE):
            return " ".join(m.group(1).split())
    if m := re.search(r"^CPU implementer\s*:\s*(\S+)$.*?^CPU part\s*:\s*(\S+)$", text, re.MULTILINE | re.DOTALL):
        return f"implementer {m.group(1)} part {m.group(2)}"
    return platform.processor() or platform.machine() or "unknown"


def _package_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def _torch_blas() -> str:
    import torch  # only reached when the process has imported torch already

    found = re.search(r"BLAS_INFO=(\w+)", torch.__config__.show())
    return f"{found.group(1) if found else 'unknown'}, {torch.backends.cpu.get_cpu_capability()}"


def machine_info() -> dict:
    """The `machine` block for this process now (torch's kernels only where torch is loaded)."""
    torch = sys.modules.get("torch")
    return {
        "cpu": cpu_model(),
        "arch": platform.machine(),
        "torch": torch.__version__ if torch is not None else _package_version("torch"),
        "numpy": np.__version__,
        "blas": _torch_blas() if torch is not None else None,
        "threads": torch.get_num_threads() if torch is not None else None,
        "env": {k: os.environ[k] for k in NUMERICS_ENV if k in os.environ},
    }


def _signature(block) -> tuple | None:
    return tuple(str(block.get(k)) for k in SIGNATURE_KEYS) if isinstance(block, dict) else None


def run_signatures(meta: dict) -> list[tuple]:
    """What of a run's machine(s) must agree for two learned runs to be comparable bit for bit:
    one signature per machine it ran on (a training resumed elsewhere lists its earlier ones in
    `earlier_machines`); none for a run written before run.json recorded it."""
    blocks = [meta.get("machine"), *(meta.get("earlier_machines") or [])]
    return list(dict.fromkeys(sig for b in blocks if (sig := _signature(b)) is not None))


def resumed_machines(meta_prev: dict, machine: dict) -> list[dict]:
    """`earlier_machines` for a training resumed on `machine`: the earlier sessions' machines that differ from it."""
    earlier = [b for b in [*(meta_prev.get("earlier_machines") or []), meta_prev.get("machine")] if isinstance(b, dict)]
    now = _signature(machine)
    return [b for i, b in enumerate(earlier) if _signature(b) != now and _signature(b) not in map(_signature, earlier[:i])]


def describe_signature(sig: tuple) -> str:
    """A signature in a few words for a report note: "AMD EPYC, torch 2.13.0, mkl, AVX512, 1 thread"."""
    info = dict(zip(SIGNATURE_KEYS, sig))
    threads = info["threads"]
    parts = [info["cpu"], f"torch {info['torch']}", info["blas"] if info["blas"] != "None" else None,
             f"{threads} thread{'s' if threads != '1' else ''}" if threads != "None" else None]  # fmt: skip
    return ", ".join(p for p in parts if p)
