"""QMIX can represent a non-additive team value; VDN cannot (the QMIX paper's two-step game)."""

import pytest
import torch

from qmix_helpers import TwoStepGame, greedy_return
from rlhab.marl import QMIXConfig, QMIXPolicy, train_qmix


def _cfg(mixer: str, seed: int) -> QMIXConfig:
    # uniform exploration covers every joint action; the greedy policy is what was learned
    return QMIXConfig(mixer=mixer, total_steps=4000, num_envs=8, buffer_size=4000, batch_size=64, lr=3e-3,
                      hidden_sizes=(32,), mixer_embed_dim=16, epsilon_start=1.0, epsilon_end=1.0, learning_starts=200,
                      updates_per_env_step=0.5, target_update_interval=50, gamma=0.99, reward_scale=1.0, seed=seed)  # fmt: skip


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_the_game_is_a_valid_parallel_env():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(TwoStepGame(), num_cycles=10)


@pytest.mark.parametrize("seed", [0, 1])
def test_qmix_finds_the_optimal_joint_action(seed):
    policy = train_qmix(TwoStepGame, _cfg("qmix", seed))
    assert isinstance(policy, QMIXPolicy)
    assert greedy_return(policy) == 8.0  # agent 0 picks 2B, then both play action 1


def test_vdn_settles_for_the_additive_best():
    # the least-squares additive fit of [[0, 1], [1, 8]] puts (1, 1) at 6.5 < 7, so VDN takes 2A
    assert greedy_return(train_qmix(TwoStepGame, _cfg("vdn", 0))) == 7.0


def test_policy_acts_one_dict_in_one_dict_out():
    policy = train_qmix(TwoStepGame, _cfg("qmix", 0).__class__(**{**_cfg("qmix", 0).__dict__, "total_steps": 400}))
    env = TwoStepGame()
    obs, _ = env.reset()
    actions = policy.act(obs)
    assert set(actions) == {"a0", "a1"} and all(a in (0, 1) for a in actions.values())
