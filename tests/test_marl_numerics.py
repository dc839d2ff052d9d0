"""The learner's flush-to-zero around Adam: subnormal moments go to zero, weights do not move."""

from __future__ import annotations

import pytest
import torch

from rlhab.marl.numerics import flush_denormals

CPU = torch.device("cpu")
SMALLEST = 2.0**-149  # the smallest positive float32 (subnormal)


def test_a_subnormal_moment_sticks_under_decay_and_the_mode_flushes_it():
    m = torch.tensor([4 * SMALLEST], dtype=torch.float32)
    assert torch.equal(m * 0.9, m)  # 4 * 0.9 = 3.6 rounds back to 4 units of 2^-149: it never decays
    with flush_denormals(CPU):
        assert (m * 0.9).item() == 0.0
    assert torch.equal(m * 0.9, m)  # the mode ends with the block


def test_the_mode_ends_with_the_block_when_it_raises():
    with pytest.raises(ZeroDivisionError), flush_denormals(CPU):
        1 / 0
    assert (torch.tensor([SMALLEST]) * 1.0).item() == SMALLEST


def _adam_with_dead_weight(flush: bool, steps: int = 1500):
    """A fused Adam on two weights: one with a live gradient, one whose gradient is zero after step 1."""
    torch.manual_seed(0)
    w = torch.nn.Parameter(torch.randn(2))
    opt = torch.optim.Adam([w], lr=5e-4, fused=True)
    for k in range(steps):
        w.grad = torch.stack([torch.sin(w[0].detach() + k), torch.tensor(1e-3 if k == 0 else 0.0)])
        if flush:
            with flush_denormals(CPU):
                opt.step()
        else:
            opt.step()
    return w.detach().clone(), opt.state[w]["exp_avg"].clone()


def test_flushing_adams_subnormal_moments_changes_no_weight():
    w_plain, m_plain = _adam_with_dead_weight(flush=False)
    w_flush, m_flush = _adam_with_dead_weight(flush=True)
    # without the mode the dead weight's moment is stuck in the subnormal range; with it, zero
    assert 0 < abs(m_plain[1].item()) < torch.finfo(torch.float32).tiny
    assert m_flush[1].item() == 0.0
    assert torch.equal(w_plain, w_flush)  # bit for bit: the stuck moment moved nothing
    assert torch.equal(m_plain[0], m_flush[0])
