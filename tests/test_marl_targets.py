"""The target half computed ahead crosses the helper process as one flat tuple: named on both ends."""

from __future__ import annotations

import numpy as np

from rlhab.marl.targets import Decoded, TargetHalf, flatten, unflatten


def _decoded() -> Decoded:
    rng = np.random.default_rng(0)
    obs, nxt = rng.normal(size=(2, 3, 2, 5)).astype(np.float32)
    state, next_state = rng.normal(size=(2, 3, 7)).astype(np.float32)
    return Decoded(obs, state, nxt, next_state)


def test_a_flattened_target_half_comes_back_with_its_fields():
    decoded = _decoded()
    half = TargetHalf(7, np.ones((3, 2, 3), dtype=np.float32), (np.zeros((3, 4)), np.full((3, 1), 2.0)))
    flat = flatten(decoded, half)
    assert all(isinstance(a, np.ndarray) for a in flat)  # what the shared-memory hand-over takes
    back, back_half = unflatten(flat)
    assert all(a is b for a, b in zip(back, decoded))
    assert back_half.version == 7 and back_half.q_all is half.q_all
    assert len(back_half.hyper) == 2 and all(a is b for a, b in zip(back_half.hyper, half.hyper))


def test_a_bare_decoding_has_no_target_half_and_still_unpacks_as_four_arrays():
    obs, state, next_obs, next_state = decoded = _decoded()
    back, half = unflatten(tuple(decoded))
    assert half is None and back.next_obs is next_obs and back.next_state is next_state
    assert tuple(back) == (obs, state, next_obs, next_state)
