"""One registry per choice (`rlhab.choices`): the profile takes exactly its names, conditional settings
ask an entry's properties, and every builder a name needs is registered for it."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

import rlhab.controllers  # noqa: F401  (registers the controllers' factories)
import rlhab.marl.set_vec  # noqa: F401  (registers the networks' and the training envs' builders)
from rlhab.choices import (
    AGENT_NETS, ALGORITHMS, CONTROLLER_KINDS, DEMO_LOSSES, DEMONSTRATIONS, HYPER_ACTIVATIONS, LAYOUTS, MIXERS, STATE_NORMS,
    AgentNetKind, MixerKind, UnknownChoice, recorded_name,
)  # fmt: skip
from rlhab.cli.main import app
from rlhab.controllers import CONTROLLERS, VoronoiController
from rlhab.env import CoverageEnv
from rlhab.errors import ProfileError, RlhabError
from rlhab.integrations import BENCHMARL_ALGORITHMS
from rlhab.layouts import generic_agent_nets
from rlhab.profile import load_profile
from rlhab.report.labels import REFERENCES
from rlhab.rewards import REWARDS

REGISTRIES = [AGENT_NETS, LAYOUTS, MIXERS, HYPER_ACTIVATIONS, STATE_NORMS, CONTROLLER_KINDS, DEMONSTRATIONS, DEMO_LOSSES, ALGORITHMS, REWARDS]
# profile key -> the registry its names come from (and the settings a name needs beside it, if any)
PROFILE_KEYS = {
    "qmix.agent_net": AGENT_NETS,
    "qmix.mixer": MIXERS,
    "qmix.hyper_activation": HYPER_ACTIVATIONS,
    "qmix.state_norm": STATE_NORMS,
    "qmix.demonstrations": DEMONSTRATIONS,
    "qmix.demo_loss": DEMO_LOSSES,
    "reward.kind": REWARDS,
}
NEEDS = {"qmix.demo_loss": {"qmix.demonstrations": "greedy"}}


def test_every_registered_builder_covers_every_name():
    provided = [(r.what, role, set(b)) for r in REGISTRIES for role, b in r.builders.items()]
    assert {(what, role) for what, role, _ in provided} >= {("agent_net", "agent"), ("agent_net", "mixer"), ("mixer", "flat"), ("mixer", "set"),
                                                           ("layout", "bounds"), ("layout", "relayer"), ("layout", "vec_env"),
                                                           ("controller", "factory"), ("state_norm", "module")}  # fmt: skip
    for r in REGISTRIES:
        for role, builders in r.builders.items():
            assert set(builders) == set(r), (r.what, role)
    assert all(net.layout in LAYOUTS for net in AGENT_NETS.values())
    assert CONTROLLERS is CONTROLLER_KINDS.builders["factory"]  # one table: a test's swapped factory is the one flown


@pytest.mark.parametrize("key", list(PROFILE_KEYS))
def test_the_profile_takes_exactly_the_registry_names(key):
    registry = PROFILE_KEYS[key]
    for name in registry:
        profile = load_profile("six_agents.yaml", {**NEEDS.get(key, {}), key: name})
        section, field = key.split(".")
        assert getattr(getattr(profile, section), field) == name
    with pytest.raises(ProfileError) as info:
        load_profile("six_agents.yaml", {key: "no-such-name"})
    assert str(info.value) == (f"profile six_agents.yaml: {key} = 'no-such-name' is not allowed: "
                               f"unknown {registry.what} (allowed: {', '.join(registry)})")  # fmt: skip


def test_the_baseline_controller_is_one_that_a_profile_alone_builds():
    assert load_profile("six_agents.yaml", {"baseline.controller": "lookahead"}).baseline.controller == "lookahead"
    with pytest.raises(ProfileError, match=r"baseline.controller = 'qmix' is not allowed: controller qmix cannot be used here \(allowed: greedy, lookahead\)"):
        load_profile("six_agents.yaml", {"baseline.controller": "qmix"})
    assert DEMONSTRATIONS.names(lambda d: d.on) == CONTROLLER_KINDS.names(lambda c: c.from_profile)


@pytest.mark.parametrize("key, value", [("qmix.agent_net", "resnet"), ("baseline.controller", "planner"), ("qmix.state_norm", "batchnorm")])
def test_the_cli_refuses_an_unknown_name_in_one_line_naming_the_key(embedded_home, tmp_path, key, value):
    result = CliRunner().invoke(app, ["baseline", "--set", f"{key}={value}", "--episodes", "1", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "unknown" in lines[0] and "allowed:" in lines[0], lines
    assert not (tmp_path / "r").exists()


def test_conditional_settings_ask_the_entry_not_the_name(monkeypatch):
    """A new mixer with hypernetworks takes their settings; a new any-size network takes qmix.train_agents."""
    with pytest.raises(ProfileError, match="needs qmix.mixer qmix"):
        load_profile("six_agents.yaml", {"qmix.mixer": "vdn", "qmix.state_norm": "layernorm"})
    monkeypatch.setitem(MIXERS, "hyper-sum", MixerKind(hypernetworks=True))
    monkeypatch.setitem(AGENT_NETS, "pooled", AgentNetKind(layout="set", any_team_size=True))
    profile = load_profile("six_agents.yaml", {"qmix.mixer": "hyper-sum", "qmix.state_norm": "layernorm", "qmix.agent_net": "pooled",
                                               "qmix.train_agents": [2, 5]})  # fmt: skip
    assert (profile.qmix.mixer, profile.qmix.state_norm, profile.qmix.train_agents) == ("hyper-sum", "layernorm", (2, 5))
    with pytest.raises(ProfileError, match=r"needs qmix.agent_net set or pooled \(an mlp network flies one team size\)"):
        load_profile("six_agents.yaml", {"qmix.train_agents": [2, 5]})


def test_demonstrations_check_the_interval_of_the_controller_that_flies_them():
    profile = load_profile("six_agents.yaml")
    for name in DEMONSTRATIONS.names(lambda d: d.on):
        assert isinstance(profile.value(CONTROLLER_KINDS[name].replan_key), int)
    assert load_profile("six_agents.yaml", {"qmix.demonstrations": "greedy"}).qmix.demonstrates()
    assert not profile.qmix.demonstrates() and profile.qmix.demonstration_rows(2880) == 0


def test_an_unknown_name_is_one_line_naming_the_allowed_ones(winds6):
    with pytest.raises(UnknownChoice) as info:
        AGENT_NETS.entry("resnet")
    assert str(info.value) == "agent_net 'resnet' is not known (allowed: mlp, set)" and info.value.param == "agent_net"
    assert isinstance(info.value, RlhabError) and isinstance(info.value, ValueError)
    with pytest.raises(ValueError, match=r"layout 'grid' is not known \(allowed: flat, set\)"):
        CoverageEnv("six_agents.yaml", overrides={"agents": 3, "episode.steps": 4}, winds=winds6, layout="grid")


def test_generic_envs_take_the_networks_of_the_generic_layout():
    from rlhab.marl.generic import train_qmix
    from rlhab.marl.qmix import QMIXConfig

    assert generic_agent_nets() == ["mlp"]
    with pytest.raises(RlhabError, match=r"agent_net set: needs rlhab's set-layout observations \(rlhab train\); use mlp on a PettingZoo env"):
        train_qmix(lambda: None, QMIXConfig(agent_net="set", total_steps=1))


def test_the_greedy_controller_has_one_name_and_records_the_one_run_folders_always_had():
    assert CONTROLLERS["greedy"] is VoronoiController
    assert VoronoiController.name == recorded_name("greedy") == "baseline"  # what 0.2.0's run folders and the report read
    assert REFERENCES == {"baseline": "greedy", "lookahead": "lookahead"}  # `rlhab report --compare` -> baseline.controller
    assert list(BENCHMARL_ALGORITHMS) == ALGORITHMS.names(lambda a: not a.native) and ALGORITHMS.names(lambda a: a.native) == ["qmix"]
