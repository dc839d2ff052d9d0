"""Floating-point modes of the learner's CPU arithmetic.

Adam's first moment of a weight whose gradient stays zero (a dead ReLU unit of the hypernetwork,
a state feature that never varies) decays by beta1 = 0.9 each update into the subnormal range and
sticks there: rounding k * 2^-149 times 0.9 to the nearest gives k back for small k. Tens of
thousands of such entries made the fused Adam step about six times slower on x86 (subnormal
arithmetic takes a slow microcode path), for values that cannot change a weight: their update is
below 1e-40, far under a float32 weight's last bit.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


@contextlib.contextmanager
def flush_denormals(device: torch.device) -> Iterator[None]:
    """Subnormal inputs and results read and written as zero inside the block, on the calling CPU
    thread (torch's flag is the thread's MXCSR); a no-op on other devices or CPUs without the mode.
    Meant around the optimiser step only: nothing else the process computes sees the mode."""
    if device.type != "cpu" or not torch.set_flush_denormal(True):
        yield
        return
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
