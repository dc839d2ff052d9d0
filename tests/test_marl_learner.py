"""The learner's known traps: double-Q off-by-one, truncation, schedules, replay and config."""

import copy

import numpy as np
import pytest
import torch

from qmix_helpers import TwoStepGame
from rlhab.errors import RlhabError
from rlhab.marl.networks import MIXERS
from rlhab.marl.qmix import QMIXConfig, Trainer, check_device, double_q_targets, set_torch_threads, train
from rlhab.marl.schedules import linear_epsilon, linear_lr
from rlhab.marl.replay import ReplayBuffer
from rlhab.marl.vec import CoverageVecEnv, ParallelVecEnv, coverage_replay_fields
from rlhab.profile import QMIXSection
from rlhab.profile.learner import QUIET_KEYS


def _table_net(at_t, at_t1):
    """A Q 'network' that returns one table for observations of time t (marked 0) and another for
    t + 1 (marked 1): a target built from the wrong time step picks the wrong table."""

    def net(obs):
        return torch.where(obs[..., :1] > 0.5, at_t1, at_t)

    return net


def test_double_q_target_takes_argmax_from_online_and_value_from_target_at_t_plus_1():
    # one sample, two agents, three actions
    online_t = torch.tensor([[[9.0, 0.0, 0.0], [9.0, 0.0, 0.0]]])  # misleading: time t
    online_t1 = torch.tensor([[[0.0, 5.0, 1.0], [2.0, 0.0, 3.0]]])  # argmax: agent 0 -> 1, agent 1 -> 2
    target_t = torch.tensor([[[100.0, 100.0, 100.0], [100.0, 100.0, 100.0]]])
    target_t1 = torch.tensor([[[7.0, 4.0, 10.0], [6.0, 20.0, 1.5]]])  # its own max would be 10 and 20
    next_obs = torch.ones(1, 2, 1)  # marked t + 1
    y = double_q_targets(_table_net(online_t, online_t1), _table_net(target_t, target_t1), lambda q, s: q.sum(1, keepdim=True),
                         next_obs, torch.zeros(1, 1), torch.tensor([1.0]), torch.tensor([False]), gamma=0.5)
    # Q'_0[1] + Q'_1[2] = 4 + 1.5 = 5.5 ; y = 1 + 0.5 * 5.5
    assert y.shape == (1, 1)
    assert y.item() == pytest.approx(1.0 + 0.5 * 5.5)


def test_truncation_bootstraps_and_termination_does_not():
    q = torch.tensor([[[2.0, 8.0]]])
    net = lambda obs: q.expand(obs.shape[0], 1, 2)  # noqa: E731
    mix = lambda qs, s: qs  # noqa: E731
    obs = torch.zeros(2, 1, 1)
    y = double_q_targets(net, net, mix, obs, torch.zeros(2, 1), torch.tensor([3.0, 3.0]), torch.tensor([False, True]), gamma=0.9)
    assert y[:, 0].tolist() == pytest.approx([3.0 + 0.9 * 8.0, 3.0])


def test_epsilon_falls_linearly_then_stays():
    cfg = QMIXConfig(epsilon_start=1.0, epsilon_end=0.05, epsilon_decay_steps=1000)
    assert linear_epsilon(cfg, 0) == 1.0
    assert linear_epsilon(cfg, 500) == pytest.approx(0.525)
    assert linear_epsilon(cfg, 1000) == pytest.approx(0.05)
    assert linear_epsilon(cfg, 10**9) == pytest.approx(0.05)


def test_replay_bytes_per_transition_are_what_a_million_eleven_agent_steps_need():
    # 6 float32 arrays per agent (x, y, alt before and after) + float64 time + int8 action per
    # agent + float32 reward + bool terminated
    six = ReplayBuffer(1, coverage_replay_fields(6), 6)
    assert six.bytes_per_transition() == 6 * 6 * 4 + 8 + 6 + 4 + 1 == 163
    eleven = ReplayBuffer(1, coverage_replay_fields(11), 11)
    assert eleven.bytes_per_transition() == 288  # 1e6 transitions: 288 MB


def test_replay_ring_overwrites_the_oldest_and_round_trips():
    buf = ReplayBuffer(5, {"v": ((), np.dtype(np.float32))}, n_agents=2)
    for k in range(3):
        n = 2
        buf.add({"v": np.arange(n) + 10 * k, "action": np.zeros((n, 2)), "reward": np.full(n, k), "terminated": np.zeros(n, bool)})
    assert buf.size == 5 and buf.pos == 1
    assert sorted(buf.data["v"].tolist()) == [1, 10, 11, 20, 21]  # 0 was overwritten by 21
    other = ReplayBuffer(5, {"v": ((), np.dtype(np.float32))}, n_agents=2)
    other.load_state_dict(buf.state_dict())
    assert other.pos == buf.pos and other.size == buf.size
    a, b = buf.sample(7, np.random.default_rng(3)), other.sample(7, np.random.default_rng(3))
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_config_is_the_profile_section_plus_seed_and_device():
    assert issubclass(QMIXConfig, QMIXSection)
    assert list(QMIXConfig.model_fields) == [*QMIXSection.model_fields, "seed", "device"]  # run.json's key order
    cfg, section = QMIXConfig(), QMIXSection()
    dumped = section.model_dump()  # the demonstration keys are written only where they differ from their defaults
    assert {k: getattr(cfg, k) for k in dumped} == dumped and set(QMIXSection.model_fields) - set(dumped) == set(QUIET_KEYS)
    assert cfg.decision_interval_steps == section.decision_interval_steps == 1  # the one default (bundled profiles: 10)
    assert (cfg.seed, cfg.device) == (0, "cpu")
    assert [QMIXSection(mixer=m).mixer for m in MIXERS] == list(MIXERS)  # the profile takes the mixer registry's names


def test_config_round_trips_through_its_dict_with_the_types_it_was_given():
    cfg = QMIXConfig(total_steps=40, hidden_sizes=(8, 4), lr=0.01, seed=3)
    d = cfg.to_dict()
    assert d["hidden_sizes"] == [8, 4] and d["seed"] == 3 and d["device"] == "cpu"
    assert QMIXConfig.from_dict({**d, "not_a_setting": 1}) == cfg


@pytest.mark.parametrize(
    "change, message, param",
    [({"mixer": "sum"}, "mixer 'sum': unknown mixer (allowed: qmix, vdn, none)", "mixer"),
     ({"gamma": 1.5}, "gamma 1.5: Input should be less than or equal to 1", "gamma"),
     ({"updates_per_env_step": 0}, "updates_per_env_step 0: Input should be greater than 0", "updates_per_env_step"),
     ({"hidden_sizes": (8, 0)}, "hidden_sizes (8, 0): must be a list of positive layer widths", "hidden_sizes"),
     ({"seed": -1}, "seed -1: Input should be greater than or equal to 0", "seed"),
     ({"device": "tpu"}, "device 'tpu': Input should be 'cpu' or 'cuda'", "device")],
)
def test_bad_config_is_one_error_naming_the_parameter(change, message, param):
    with pytest.raises(RlhabError) as info:
        QMIXConfig(**change)
    assert str(info.value) == message and info.value.param == param


def test_an_unknown_setting_is_refused():
    with pytest.raises(RlhabError, match="lr_decay: not a QMIXConfig setting"):
        QMIXConfig(lr_decay=0.5)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA present")
def test_cuda_without_cuda_is_a_clear_error():
    with pytest.raises(RlhabError, match="device cuda: CUDA is not available") as info:
        check_device("cuda")
    assert info.value.param == "device"


def test_loading_a_checkpoint_into_a_trainer_with_another_buffer_size_names_it():
    small = dict(total_steps=8, num_envs=2, batch_size=2, learning_starts=0, hidden_sizes=(4,), mixer_embed_dim=2)
    trainer = train(QMIXConfig(buffer_size=100, **small), ParallelVecEnv(TwoStepGame, 2, 0))
    other = Trainer(QMIXConfig(buffer_size=50, **small), ParallelVecEnv(TwoStepGame, 2, 0))
    with pytest.raises(RlhabError, match="buffer_size 50: the checkpoint's replay holds 100 transitions") as info:
        other.load_state_dict(trainer.state_dict())
    assert info.value.param == "buffer_size"


def _coverage_trainer(winds6, overlap: bool, **changes) -> Trainer:
    from rlhab.profile import load_profile
    from rlhab.sim import Simulator

    profile = load_profile("six_agents.yaml", {"episode.steps": 40})
    cfg = QMIXConfig.from_profile(profile, num_envs=8, batch_size=16, learning_starts=64, buffer_size=500,
                                  hidden_sizes=(16,), mixer_embed_dim=8, updates_per_env_step=0.1, target_update_interval=3, **changes)  # fmt: skip
    return Trainer(cfg, CoverageVecEnv(Simulator(profile, winds6), cfg.num_envs, 0, cfg.decision_interval_steps), overlap=overlap)


def _losses_and_weights(tr: Trainer, iterations: int = 12):
    losses = []
    for _ in range(iterations):
        tr.iterate()
        losses += tr.recent_losses
        tr.recent_losses = []
    tr.close()
    return losses, [p.detach().clone() for p in tr.learner.params], tr.learner.updates


@pytest.fixture
def one_thread():
    """torch on one thread, as `rlhab train` runs it (the helper computes target halves only then)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _count_ahead(tr: Trainer) -> list[bool]:
    """Record, per update, whether it used a target half computed ahead by the helper."""
    learn, used = tr.learner.learn, []

    def counted(batch, ahead=None):
        used.append(ahead is not None)
        return learn(batch, ahead)

    tr.learner.learn = counted
    return used


def test_decoding_the_next_batch_in_a_thread_or_a_helper_process_changes_no_number(winds6, one_thread):
    """The overlap of decoding with the update is a speed setting only: the same losses in the
    same order, the same weights, bit for bit, whether the trainer decodes, a second thread does,
    or the forked helper process (`rlhab train`'s default here) does, which also computes the
    target networks' half of each TD target ahead: across target copies every 3 updates, each
    batch whose half predates a copy computed again in line."""
    l0, w0, n0 = _losses_and_weights(_coverage_trainer(winds6, "none"))
    assert n0 > 10
    for overlap in ("thread", "process", True):
        tr = _coverage_trainer(winds6, overlap)
        used = _count_ahead(tr)
        l1, w1, n1 = _losses_and_weights(tr)
        assert (n1, l1) == (n0, l0), overlap
        assert all(torch.equal(a, b) for a, b in zip(w0, w1)), overlap
        if overlap == "process":  # two in three batches keep their half; without a refresh after a copy, none would
            assert 0.5 < sum(used) / len(used) < 0.8 and not all(used), used
        else:
            assert not any(used)


def test_soft_target_updates_or_two_threads_compute_the_target_half_in_the_update(winds6, one_thread):
    tr = _coverage_trainer(winds6, "process", tau=0.01)
    assert tr.ahead is None and tr.decoding.helper is None
    torch.set_num_threads(2)  # a forked child must not start OpenMP threads
    assert _coverage_trainer(winds6, "process").ahead is None


def test_the_helper_process_decodes_every_team_size_of_a_set_training(winds6, one_thread):
    """A set training's replay holds team sizes the helper's fork never stepped: it builds their
    observers itself, and the numbers are still the trainer's own."""
    from rlhab.marl.set_vec import SetCoverageVecEnv
    from rlhab.profile import load_profile
    from rlhab.sim import Simulator

    profile = load_profile("six_agents.yaml", {"episode.steps": 40})
    cfg = QMIXConfig.from_profile(profile, num_envs=8, batch_size=16, learning_starts=64, buffer_size=500, hidden_sizes=(16,),
                                  mixer_embed_dim=8, updates_per_env_step=0.1, agent_net="set", train_agents=(2, 5))  # fmt: skip
    make = lambda mode: Trainer(cfg, SetCoverageVecEnv(Simulator(profile, winds6), 8, 0, 1, (2, 5)), overlap=mode)  # noqa: E731
    reference = _losses_and_weights(make("none"), 120)
    tr = make("process")
    while tr.decoding._helper is None:
        tr.iterate()
    sizes_at_fork = set(tr.venv.teams)
    used = _count_ahead(tr)
    losses, weights, updates = _losses_and_weights(tr, 120 - tr.env_steps // 8)
    assert all(used)  # the set networks' target half, computed ahead (no target copy in these updates)
    assert set(tr.venv.teams) > sizes_at_fork  # later episodes brought sizes the fork never had
    assert updates == reference[2] > 50 and tr.recent_losses == [] and reference[0][-len(losses):] == losses
    assert all(torch.equal(a, b) for a, b in zip(reference[1], weights))


def test_a_helper_process_that_dies_is_one_clear_error(winds6):
    tr = _coverage_trainer(winds6, "process")
    while tr.decoding._helper is None:
        tr.iterate()
    tr.decoding._helper._proc.kill()
    tr.decoding._helper._proc.join()
    with pytest.raises(RlhabError, match="replay decoding process ended unexpectedly"):
        for _ in range(5):
            tr.iterate()
    tr.close()


def test_a_helper_that_cannot_be_forked_leaves_decoding_to_a_thread_with_the_same_numbers(winds6, monkeypatch, one_thread):
    import multiprocessing.context

    def no_fork(self):
        raise BlockingIOError(11, "Resource temporarily unavailable")  # what fork(2) gives at the process limit

    monkeypatch.setattr(multiprocessing.context.ForkProcess, "start", no_fork)
    l0, w0, n0 = _losses_and_weights(_coverage_trainer(winds6, "none"))
    tr = _coverage_trainer(winds6, "process")
    l1, w1, n1 = _losses_and_weights(tr)
    assert tr.decoding.mode == "thread" and tr.decoding._helper is None
    assert (n1, l1) == (n0, l0) and all(torch.equal(a, b) for a, b in zip(w0, w1))


def test_updates_interrupted_mid_way_leave_the_helper_usable(winds6, one_thread):
    """Ctrl-C inside an update leaves the helper's next batch unread: the next updates drop it
    and go on, on the numbers of a trainer that decodes in line from the same state."""
    tr, ref = _coverage_trainer(winds6, "process"), _coverage_trainer(winds6, "none")
    while tr.decoding._helper is None:
        tr.iterate()
        ref.iterate()
    learn, calls = tr.learner.learn, []

    def interrupted(*args):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return learn(*args)

    tr.learner.learn = interrupted
    with pytest.raises(KeyboardInterrupt):
        tr._updates(4)
    assert tr.decoding._helper._pending is not None
    tr.learner.learn = learn
    ref.learner.load_state_dict(copy.deepcopy(tr.learner.state_dict()))  # the optimiser's moments must not be shared
    ref.sample_rng.bit_generator.state = tr.sample_rng.bit_generator.state
    tr.recent_losses, ref.recent_losses = [], []
    tr._updates(3)
    ref._updates(3)
    tr.close()
    assert len(tr.recent_losses) == 3 and tr.recent_losses == ref.recent_losses


def test_an_unknown_overlap_is_refused(winds6):
    with pytest.raises(RlhabError, match="overlap 'gpu': not allowed \\(allowed: none, thread, process\\)"):
        _coverage_trainer(winds6, "gpu")


def test_update_is_prepare_then_learn_on_the_same_numbers(winds6):
    a, b = _coverage_trainer(winds6, False), _coverage_trainer(winds6, False)
    for _ in range(3):
        a.iterate()
    rows = a.replay.sample(16, np.random.default_rng(0))
    obs, state, next_obs, next_state = a.venv.decode(rows)

    def t(x):
        return torch.as_tensor(np.ascontiguousarray(x))

    raw = (t(obs), t(state), t(rows["action"]), t(rows["reward"]), t(next_obs), t(next_state), t(rows["terminated"]))
    b.learner.load_state_dict(a.learner.state_dict())
    assert a.learner.update(*raw) == b.learner.learn(b.learner.prepare(*raw))


def test_torch_threads_default_to_one_and_refuse_zero():
    before = torch.get_num_threads()
    try:
        assert set_torch_threads() == 1 and torch.get_num_threads() == 1
        assert torch.get_num_interop_threads() == 1
        with pytest.raises(RlhabError, match="threads 0: must be at least 1") as info:
            set_torch_threads(0)
        assert info.value.param == "threads"
    finally:
        torch.set_num_threads(before)


def test_the_learning_rate_schedule_is_linear_then_stays_and_off_by_default():
    cfg = QMIXConfig(lr=1e-3, lr_end=1e-4, lr_decay_steps=1000)
    assert linear_lr(cfg, 0) == 1e-3
    assert linear_lr(cfg, 500) == pytest.approx(5.5e-4, rel=1e-12)  # halfway: (1e-3 + 1e-4) / 2
    assert linear_lr(cfg, 1000) == pytest.approx(1e-4, rel=1e-12) and linear_lr(cfg, 10**9) == linear_lr(cfg, 1000)
    assert linear_lr(QMIXConfig(lr=1e-3), 10**9) == 1e-3  # no lr_end: the lr throughout
    with pytest.raises(RlhabError, match="lr_end"):
        QMIXConfig(lr_end=0.0)


def _run_updates(tr: Trainer, iterations: int = 12) -> tuple[list, list]:
    losses = []
    for _ in range(iterations):
        tr.iterate()
        losses += tr.recent_losses
        tr.recent_losses = []
    return losses, [p.detach().clone() for p in tr.learner.params]


def test_a_learning_rate_schedule_reaches_the_optimiser_and_changes_only_what_it_says(winds6):
    plain_losses, plain_w = _run_updates(_coverage_trainer(winds6, False))
    # lr_end equal to lr: the optimiser is handed the same rate, so every number is the same
    same_losses, same_w = _run_updates(_coverage_trainer(winds6, False, lr_end=5e-4))
    assert same_losses == plain_losses and all(torch.equal(a, b) for a, b in zip(plain_w, same_w))
    tr = _coverage_trainer(winds6, False, lr_end=5e-5, lr_decay_steps=1000)
    losses, w = _run_updates(tr)
    # the rate of the last update is the schedule's at the step count when it ran
    steps_per_iteration = tr.cfg.num_envs * tr.cfg.decision_interval_steps
    assert tr.learner.optimizer.param_groups[0]["lr"] == linear_lr(tr.cfg, tr.env_steps) == linear_lr(tr.cfg, 12 * steps_per_iteration)
    assert tr.learner.optimizer.param_groups[0]["lr"] < 5e-4
    # the first loss is measured before any step at the new rate; every later one follows other steps
    assert losses[0] == plain_losses[0] and all(a != b for a, b in zip(losses[1:], plain_losses[1:]))
    assert not all(torch.equal(a, b) for a, b in zip(plain_w, w))
