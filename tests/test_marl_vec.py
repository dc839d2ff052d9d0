"""The batched coverage environment the trainer uses: truncation, compact replay, stats, resume."""

import numpy as np
import pytest

from tiny import tiny_profile
from rlhab.marl.vec import CoverageVecEnv
from rlhab.rewards import reward_function
from rlhab.sim import Simulator

from baseline_helpers import observer_of


@pytest.fixture()
def sim(winds6):
    return Simulator(tiny_profile(**{"episode.steps": 5}), winds6)


def _actions(k: int, E: int, A: int) -> np.ndarray:
    return np.random.default_rng(k).integers(0, 3, (E, A))


def test_time_limit_truncates_stores_the_last_state_and_restarts_the_next_episodes(sim):
    env = CoverageVecEnv(sim, n_envs=2, seed=7)
    for k in range(4):
        out = env.step(_actions(k, 2, 3))
        assert not out.finished
    before = env.state
    out = env.step(_actions(4, 2, 3))
    last = sim.step(before, _actions(4, 2, 3))  # what the fifth step reaches
    assert len(out.finished) == 2
    assert not out.rows["terminated"].any()  # a time limit is not a terminal state: bootstrap
    np.testing.assert_array_equal(out.rows["next_x_km"], last.x_km)
    # the agents now act on fresh episodes 2 and 3 of the seed, step 0
    fresh = sim.reset(7, [2, 3])
    assert env.state.episode.tolist() == [2, 3] and env.state.step.tolist() == [0, 0]
    np.testing.assert_allclose(out.obs, observer_of(sim)(fresh).obs)


def test_replay_rows_decode_to_the_observations_and_states_the_agents_saw(sim):
    env = CoverageVecEnv(sim, n_envs=3, seed=1)
    observer = observer_of(sim)
    seen_obs, seen_state = env.obs.copy(), env.observed.state.copy()
    out = env.step(_actions(0, 3, 3))
    obs, state, next_obs, next_state = env.decode(out.rows)
    np.testing.assert_allclose(obs, seen_obs, atol=1e-5)
    np.testing.assert_allclose(state, seen_state, atol=1e-5)
    after = observer(env.state)
    np.testing.assert_allclose(next_obs, after.obs, atol=1e-5)
    np.testing.assert_allclose(next_state, after.state, atol=1e-5)


def test_episode_stats_match_rlhab_metrics_on_the_same_episodes(sim):
    from rlhab.metrics import episode_metrics
    from rlhab.rollout import rollout

    class Replay:
        name = "fixed"

        def __init__(self):
            self.t = 0

        def reset(self, view, observed):
            self.t = 0

        def act(self, view, observed):
            self.t += 1
            return _actions(self.t - 1, 2, 3)

        def extras(self):
            return {}

    env = CoverageVecEnv(sim, n_envs=2, seed=11)
    finished = []
    for k in range(5):
        finished += env.step(_actions(k, 2, 3)).finished
    rows = episode_metrics(rollout(sim.profile, sim.winds, Replay(), 11, [0, 1]), sim.profile)
    for mine, theirs in zip(finished, rows):
        for key in ("episode_reward", "group_twr", "separation_ratio"):
            assert mine[key] == pytest.approx(theirs[key], rel=1e-5, abs=1e-6), key


def test_state_dict_continues_the_episodes_exactly(sim):
    a = CoverageVecEnv(sim, n_envs=2, seed=3)
    for k in range(3):
        a.step(_actions(k, 2, 3))
    b = CoverageVecEnv(sim, n_envs=2, seed=3)
    b.load_state_dict(a.state_dict())
    for k in range(3, 9):  # across the time limit and into the next episodes
        ra, rb = a.step(_actions(k, 2, 3)), b.step(_actions(k, 2, 3))
        for key in ra.rows:
            np.testing.assert_array_equal(ra.rows[key], rb.rows[key])
        assert ra.finished == rb.finished


def test_a_decision_holds_the_actions_and_sums_the_reward_of_its_steps(winds6):
    from rlhab.errors import RlhabError

    sim = Simulator(tiny_profile(**{"episode.steps": 6}), winds6)
    env = CoverageVecEnv(sim, n_envs=2, seed=4, decision_steps=3)
    observer, a = observer_of(sim), _actions(0, 2, 3)
    s, total = env.state, np.zeros(2)
    for _ in range(3):
        s = sim.step(s, a)
        total += reward_function(sim.profile.reward)(observer(s).team)
    out = env.step(a)
    assert out.env_steps == 2 * 3
    np.testing.assert_array_equal(out.rows["next_alt_km"], s.alt_km)
    np.testing.assert_allclose(out.rows["reward"], total)
    _, _, next_obs, _ = env.decode(out.rows)  # the decoded next time is 3 steps on
    np.testing.assert_allclose(next_obs, observer(s).obs, atol=1e-5)
    assert len(env.step(a).finished) == 2  # 6 steps: two decisions
    with pytest.raises(RlhabError, match="must divide episode.steps"):
        CoverageVecEnv(sim, n_envs=1, seed=0, decision_steps=4)


def test_a_pettingzoo_time_limit_is_stored_as_truncation_with_its_last_observation():
    from qmix_helpers import TimeLimitGame
    from rlhab.marl.vec import ParallelVecEnv

    env = ParallelVecEnv(TimeLimitGame, n_envs=2, seed=0)
    for _ in range(2):
        env.step(np.zeros((2, 2), dtype=np.int64))
    out = env.step(np.zeros((2, 2), dtype=np.int64))
    assert not out.rows["terminated"].any()  # bootstraps
    np.testing.assert_allclose(out.rows["next_obs"][:, :, 0], 1.0)  # the state the time limit hit
    np.testing.assert_allclose(out.obs[:, :, 0], 0.0)  # the agents act on the restarted episodes
    assert [f["episode_reward"] for f in out.finished] == [3.0, 3.0]
