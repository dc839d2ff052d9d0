"""Rollout: what a step records, common random numbers across controllers and batch sizes, resume."""

from __future__ import annotations

import numpy as np
import pytest

from rlhab.baseline import VoronoiController
from rlhab.errors import StoreError
from rlhab.metrics import episode_metrics
from rlhab.rewards import team_terms
from rlhab.rollout import Trajectories, rollout
from rlhab.sim import Simulator

from baseline_helpers import tiny_profile


class _Constant:
    name = "constant"

    def __init__(self, action=1):
        self.action = action
        self.resets = 0

    def reset(self, view, observed):
        self.resets += 1

    def act(self, view, observed):
        return np.full(view.x_km.shape, self.action)

    def extras(self):
        return {}


def _equal(a: Trajectories, b: Trajectories):
    assert a.arrays().keys() == b.arrays().keys()
    for k, v in a.arrays().items():
        np.testing.assert_array_equal(v, b.arrays()[k], err_msg=k)


def test_records_start_state_actions_rewards_and_extras(winds6):
    profile = tiny_profile()
    T, A = profile.episode.steps, profile.agents
    traj = rollout(profile, winds6, VoronoiController(profile), seed=4, episodes=[0, 1])
    assert (traj.n_episodes, traj.n_steps, traj.n_agents) == (2, T, A)
    assert traj.x_km.shape == (2, T + 1, A) and traj.x_km.dtype == np.float32
    assert traj.lat.dtype == np.float64 and traj.action.dtype == np.int8 and traj.inside.dtype == bool
    start = Simulator(profile, winds6).reset(4, [0, 1])
    np.testing.assert_array_equal(traj.x_km[:, 0], start.x_km.astype(np.float32))
    np.testing.assert_array_equal(traj.start_time_s, start.start_time_s)
    np.testing.assert_array_equal(traj.episode, [0, 1])
    assert np.all(traj.action[:, T] == -1) and np.all(np.isin(traj.action[:, :T], [0, 1, 2]))
    assert np.all(traj.reward[:, 0] == 0)
    # the reward at t is the team reward of the recorded positions at t
    team = team_terms(traj.x_km[:, 1:].astype(np.float64), traj.y_km[:, 1:].astype(np.float64), traj.altitude_km[:, 1:], 150.0)
    np.testing.assert_allclose(traj.reward[:, 1:], 10.0 * team.coverage + 3.0 * team.dispersion, atol=1e-3)
    np.testing.assert_array_equal(traj.inside[:, 1:].mean(-1), team.coverage)
    assert set(traj.extras) == {"waypoint_x_km", "waypoint_y_km", "target_altitude_km"}
    assert np.all(np.isnan(traj.extras["waypoint_x_km"][:, T]))
    assert np.all(np.isfinite(traj.extras["waypoint_x_km"][:, :T]))


def test_episode_reward_is_ten_twr_plus_three_separation_per_step(winds6):
    # the metrics and the reward are one definition: R = 10 N_in / N + 3 R_disp each step
    profile = tiny_profile(**{"episode.steps": 120})
    traj = rollout(profile, winds6, VoronoiController(profile), seed=1, episodes=range(3))
    for row in episode_metrics(traj, profile):
        per_step = row["episode_reward"] / profile.episode.steps
        assert per_step == pytest.approx(10 * row["group_twr"] + 3 * row["separation_ratio"], abs=1e-4)


def test_results_do_not_depend_on_batch_size_or_order(winds6):
    profile = tiny_profile()
    whole = rollout(profile, winds6, VoronoiController(profile), seed=3, episodes=[0, 1, 2, 3, 4], batch_size=5)
    _equal(whole, rollout(profile, winds6, VoronoiController(profile), seed=3, episodes=[0, 1, 2, 3, 4], batch_size=2))
    _equal(whole.take(np.array([4, 2])), rollout(profile, winds6, VoronoiController(profile), seed=3, episodes=[4, 2], batch_size=1))


def test_episode_i_of_seed_s_is_the_same_for_every_controller(winds6):
    profile = tiny_profile()
    a = rollout(profile, winds6, VoronoiController(profile), seed=9, episodes=[0, 5])
    b = rollout(profile, winds6, _Constant(2), seed=9, episodes=[5, 0])
    np.testing.assert_array_equal(a.start_time_s, b.start_time_s[::-1])
    np.testing.assert_array_equal(a.x_km[:, 0], b.x_km[::-1, 0])
    np.testing.assert_array_equal(a.altitude_km[:, 0], b.altitude_km[::-1, 0])
    other_seed = rollout(profile, winds6, _Constant(2), seed=10, episodes=[0])
    assert not np.array_equal(other_seed.x_km[0, 0], a.x_km[0, 0])


class _Interrupting(_Constant):
    """Presses Ctrl-C during its second batch."""

    def reset(self, view, observed):
        super().reset(view, observed)
        if self.resets == 2:
            raise KeyboardInterrupt


def test_an_interrupted_rollout_resumes_from_its_finished_batches(winds6, tmp_path):
    profile = tiny_profile()
    ckpt = tmp_path / "partial"
    with pytest.raises(KeyboardInterrupt):
        rollout(profile, winds6, _Interrupting(), seed=0, episodes=range(5), batch_size=2, checkpoint_dir=ckpt)
    assert len(list(ckpt.glob("batch-*.npz"))) == 1
    again = _Constant()
    steps = []
    resumed = rollout(profile, winds6, again, seed=0, episodes=range(5), batch_size=2, checkpoint_dir=ckpt, progress=steps.append)
    assert again.resets == 2  # episodes 2-3 and 4: the first batch was not flown again
    assert steps[0] == 2 * profile.episode.steps  # resumed episodes reported up front
    assert sum(steps) == 5 * profile.episode.steps
    _equal(resumed, rollout(profile, winds6, _Constant(), seed=0, episodes=range(5)))
    assert not list(ckpt.glob(".*"))  # no temporary files left behind


def test_checkpoints_of_other_settings_are_refused(winds6, tmp_path):
    ckpt = tmp_path / "partial"
    rollout(tiny_profile(), winds6, _Constant(), seed=0, episodes=[0], checkpoint_dir=ckpt)
    with pytest.raises(StoreError, match="other settings"):
        rollout(tiny_profile(), winds6, _Constant(), seed=1, episodes=[0], checkpoint_dir=ckpt)


def test_bad_controllers_and_arguments_are_caught(winds6):
    profile = tiny_profile()

    class Wrong(_Constant):
        def act(self, view, observed):
            return np.ones((1, 1))

    with pytest.raises(ValueError, match="shape"):
        rollout(profile, winds6, Wrong(), seed=0, episodes=[0, 1])
    with pytest.raises(ValueError):
        rollout(profile, winds6, _Constant(), seed=0, episodes=[])
    with pytest.raises(ValueError):
        rollout(profile, winds6, _Constant(), seed=0, episodes=[1, 1])
    with pytest.raises(ValueError):
        rollout(profile, winds6, _Constant(), seed=0, episodes=[0], batch_size=0)
