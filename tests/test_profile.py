"""Mission profiles: the bundled paper set-ups, overrides, and every kind of bad profile."""

from __future__ import annotations

import hashlib
import math
from importlib import resources

import pytest
import yaml

from rlhab.errors import ProfileError
from rlhab.profile import Profile, bundled_profiles, load_profile, parse_override
from rlhab.runs.owner import profile_digest

PAPER_TEAMS = {"four_agents.yaml": 4, "six_agents.yaml": 6, "eleven_agents.yaml": 11}


# ---- the bundled profiles are the paper's set-up ----------------------------------------------
def test_three_paper_profiles_are_bundled():
    assert set(PAPER_TEAMS) <= set(bundled_profiles())


@pytest.mark.parametrize("name", sorted(PAPER_TEAMS))
def test_bundled_profile_has_the_papers_setup(name):
    p = load_profile(name)
    assert p.agents == PAPER_TEAMS[name]
    assert p.region.coverage_radius_km == 150.0
    assert p.region.sensor_radius_km == 50.0
    assert p.episode.steps == 2880 and p.episode.dt_s == 60.0  # 48 h of 1-minute steps
    assert p.episode.altitude_km == (15.0, 25.0)
    assert p.observation.levels == 37
    assert (p.reward.coverage_weight, p.reward.dispersion_weight) == (10.0, 3.0)
    # Southwestern US (Tucson 32.2 N 110.9 W ... Albuquerque 35.1 N 106.6 W)
    assert 31.0 <= p.region.center_lat <= 37.0 and -112.0 <= p.region.center_lon <= -104.0
    assert (p.winds.forecast, p.winds.truth) == ("embedded:sw-us-july", "embedded:sw-us-july-truth")
    # the paper's vertical-rate distributions (m/s): N(-2.8, 0.3^2), N(0, 1.25^2), N(1.8, 0.14^2)
    assert p.dynamics.descend_mps == (-2.80, 0.30)
    assert p.dynamics.maintain_mps == (0.00, 1.25)
    assert p.dynamics.ascend_mps == (1.80, 0.14)
    # the paper's QMIX settings that the trainer keeps (its documented departures -- layer
    # sizes, lr, epsilon schedule -- belong to the trainer's tests): hypernetwork mixer with a
    # 64-wide embedding, batch 128, replay 1e6, epsilon from 1.0 down to 0.05
    q = p.qmix
    assert q.mixer == "qmix" and q.mixer_embed_dim == 64
    assert (q.batch_size, q.buffer_size) == (128, 1_000_000)
    assert (q.epsilon_start, q.epsilon_end) == (1.0, 0.05)


# the resolved bundled profiles as 0.2.0 shipped them (every key written out): the overlays must
# resolve to exactly these, so the pins and the run folders made with them still pair by digest
# (the one profile changed since is marked)
RESOLVED_0_2_0 = {  # name: (profile_digest, sha256 of repr(model_dump()))
    "eleven_agents.yaml": ("555e1db03db4e908537d0a473c3aedcfe5858a65e20b4a1c2c031b7c48220b39", "d0c52b777b4d6b50c04fbb239887d3f13384f013379370e96ce8474a219ea485"),
    "four_agents.yaml": ("2d28b2e10f0f757d6289ee27487693c1782747c611447a27aac5f5acb924cfda", "88270338549257b10cc4b3f90acfebc61a000620e347e85445034f5ec14773dd"),
    "new_mexico.yaml": ("e28d5e15c4d6dd5c2aaabdf40dee724b8fef8b06d42e17f099e71f77e382c91e", "efb70d9b2fa361d3620e30af216e20bbc7e05cef366d5a9aa8995d215a5b99a4"),
    "six_agents.yaml": ("9106d39876b4a9bd10d41e7a28b9d9e93dfe1c4577f6eaf5494570555f40beba", "58d4c6bdfc90019b788110f5dd4cf8267d49817d0b55a5b97db02f1775c7290a"),
    # changed on purpose after 0.2.0: DAgger in target-altitude actions from the planner on the truth winds, no fine-tuning
    # (CHANGELOG, Unreleased); 0.2.0's was 32dc8c8e..., the forecast planner's c10f62e1...
    "six_agents_learned.yaml": ("11767dfa498c22b65301d276368924c163d5df11ca01a23a5127e632ef625be9", "4e651b09d5ec1378f8ba3bf4312ec20d2c9663b38e4bec1464422aced78bdca8"),
}  # fmt: skip


def test_every_bundled_profile_is_pinned():
    assert sorted(RESOLVED_0_2_0) == bundled_profiles()


@pytest.mark.parametrize("name", sorted(RESOLVED_0_2_0))
def test_bundled_overlay_resolves_to_the_profile_0_2_0_wrote_out(name):
    p = load_profile(name)
    assert (profile_digest(p), hashlib.sha256(repr(p.model_dump()).encode()).hexdigest()) == RESOLVED_0_2_0[name]


@pytest.mark.parametrize("name", sorted(RESOLVED_0_2_0))
def test_bundled_profile_is_an_overlay(name):
    """Every key a bundled file writes differs from its default, but for agents and seed."""
    data = yaml.safe_load((resources.files("rlhab") / "profiles" / name).read_text(encoding="utf-8"))
    defaults = Profile().model_dump(mode="json")
    resolved = load_profile(name).model_dump(mode="json")
    restated = [f"{section}.{key}" for section, keys in data.items() if isinstance(keys, dict)
                for key in keys if key in defaults[section] and resolved[section][key] == defaults[section][key]]  # fmt: skip
    assert not restated, restated
    assert {"agents", "seed"} <= set(data)


def test_derived_sizes_match_the_papers_formulas():
    p = load_profile("six_agents.yaml", {"agents": 3})
    assert p.obs_size() == 127  # 6 + 3 * 37 + 5 * 2, the paper's figure
    assert p.state_size() == 355  # 3 * (6 + 3 * 37) + 4
    assert load_profile("six_agents.yaml").target_separation_km() == pytest.approx(150.0 / math.sqrt(6))
    assert load_profile("six_agents.yaml").episode_duration_s() == 172_800.0


# ---- finding a profile --------------------------------------------------------------------------
def test_bundled_profile_found_without_extension():
    assert load_profile("four_agents").agents == 4


def test_profile_found_by_path(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("agents: 3\nepisode:\n  steps: 100\n")
    p = load_profile(str(path))
    assert (p.agents, p.episode.steps) == (3, 100)
    assert p.episode.dt_s == 60.0  # defaults fill what the file leaves out
    assert load_profile(path).agents == 3  # a Path works too


def test_resolved_profile_round_trips_through_yaml(tmp_path):
    p = load_profile("eleven_agents.yaml", {"episode.steps": 99})
    path = tmp_path / "again.yaml"
    path.write_text(p.to_yaml())
    again = load_profile(path)
    assert again.model_dump(exclude={"name"}) == p.model_dump(exclude={"name"})


def test_profiles_are_frozen():
    p = load_profile("six_agents.yaml")
    with pytest.raises(Exception):
        p.agents = 3
    with pytest.raises(Exception):
        p.episode.steps = 3


# ---- overrides --------------------------------------------------------------------------------
def test_dotted_overrides_in_python():
    p = load_profile("six_agents.yaml", {"episode.steps": 30, "agents": 3, "region.center_lat": 33.5})
    assert (p.episode.steps, p.agents, p.region.center_lat) == (30, 3, 33.5)
    assert p.region.coverage_radius_km == 150.0  # siblings untouched


def test_overrides_apply_to_a_loaded_profile_without_changing_it():
    base = load_profile("six_agents.yaml")
    p = load_profile(base, {"agents": 4})
    assert p.agents == 4 and base.agents == 6


@pytest.mark.parametrize(
    "item, key, value",
    [
        ("episode.steps=100", "episode.steps", 100),
        ("region.center_lat=33.5", "region.center_lat", 33.5),
        ("episode.altitude_km=[16, 24]", "episode.altitude_km", [16, 24]),
        ("winds.forecast=store:era5-july", "winds.forecast", "store:era5-july"),
        ("winds.truth=/data/a=b.nc", "winds.truth", "/data/a=b.nc"),  # only the first '=' splits
        (" seed = 7 ", "seed", 7),
    ],
)
def test_cli_override_values_are_read_as_yaml(item, key, value):
    assert parse_override(item) == (key, value)


def test_cli_overrides_become_a_valid_profile():
    p = load_profile("six_agents.yaml", dict(parse_override(s) for s in ["episode.altitude_km=[16, 24]", "seed=7"]))
    assert p.episode.altitude_km == (16.0, 24.0) and p.seed == 7


def test_override_without_equals_is_refused():
    with pytest.raises(ProfileError, match=r"^override episode\.steps: expected key=value") as info:
        parse_override("episode.steps")
    assert info.value.param == "override"  # the CLI shows it as --set


# ---- every kind of bad profile: one line naming the key (or file), the value, what is allowed -----
def _error(name="six_agents.yaml", overrides=None) -> str:
    with pytest.raises(ProfileError) as info:
        load_profile(name, overrides)
    msg = str(info.value)
    assert "\n" not in msg, msg
    return msg


@pytest.mark.parametrize(
    "overrides, must_say",
    [
        ({"episode.stepz": 3}, ["episode.stepz", "steps", "dt_s", "altitude_km"]),  # unknown key + allowed ones
        ({"colour": "red"}, ["colour", "agents", "region"]),
        ({"foo.bar": 1}, ["foo"]),
        ({"agents": "six"}, ["agents", "'six'", "integer"]),  # wrong type
        ({"agents": 2.5}, ["agents", "2.5", "integer"]),
        ({"agents": True}, ["agents", "True"]),  # YAML's yes/true is not a number
        ({"episode.dt_s": True}, ["episode.dt_s", "True"]),
        ({"region": 5}, ["region", "5"]),
        ({"agents": 0}, ["agents", "0", "greater than or equal to 1"]),  # out of range
        ({"region.center_lat": 95}, ["region.center_lat", "95", "less than or equal to 89"]),
        ({"episode.steps": -5}, ["episode.steps", "-5"]),
        ({"seed": -1}, ["seed", "-1"]),
        ({"qmix.mixer": "foo"}, ["qmix.mixer", "'foo'", "unknown mixer (allowed: qmix, vdn, none)"]),  # its registry's names
        ({"winds.forecast": ""}, ["winds.forecast", "''"]),
        ({"reward.coverage_weight": "ten"}, ["reward.coverage_weight", "'ten'"]),
        ({"dynamics.ascend_mps": [1.8, -1]}, ["dynamics.ascend_mps", "[1.8, -1]", "std >= 0"]),
        ({"region.sensor_radius_km": 400}, ["region.sensor_radius_km", "400", "coverage_radius_km"]),
        ({"agents.x": 1}, ["agents.x", "agents is not a section"]),
    ],
)
def test_bad_values_are_refused_naming_key_and_value(overrides, must_say):
    msg = _error(overrides=overrides)
    assert msg.startswith("profile six_agents.yaml: ")
    for part in must_say:
        assert part in msg, (part, msg)


@pytest.mark.parametrize(
    "band",
    [[25, 15], [15, 15], [-1, 25], [15, 70], [15], [15, 20, 25], 20, ["low", 25]],
)
def test_bad_altitude_band_is_refused_showing_the_whole_band(band):
    msg = _error(overrides={"episode.altitude_km": band})
    assert f"episode.altitude_km = {band!r}" in msg, msg
    assert "is not allowed" in msg and "required" not in msg


def test_model_level_error_names_the_key_not_the_whole_profile():
    msg = _error(overrides={"region.sensor_radius_km": 400})
    assert "coverage_radius_km" in msg and "'episode'" not in msg and len(msg) < 200, msg


def test_empty_override_key_is_refused():
    msg = _error(overrides={"": 5})
    assert "''" in msg or "empty" in msg, msg


def test_unparsable_yaml_names_the_file_and_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("agents: 3\nepisode:\n  steps: [1, 2\n")
    msg = _error(str(path))
    assert str(path) in msg and "not valid YAML" in msg and "line" in msg, msg


def test_yaml_that_is_not_a_mapping_is_refused(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- agents\n- 3\n")
    msg = _error(str(path))
    assert str(path) in msg and "mapping" in msg, msg


def test_unknown_key_in_a_file_names_the_file(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("agents: 3\nregion:\n  centre_lat: 30\n")
    msg = _error(str(path))
    assert str(path) in msg and "region.centre_lat" in msg and "center_lat" in msg, msg


def test_missing_profile_names_it_and_lists_the_bundled_ones():
    msg = _error("nine_agents.yaml")
    assert "nine_agents.yaml" in msg and "no such file" in msg
    for name in PAPER_TEAMS:
        assert name in msg


def test_missing_profile_path_is_not_looked_up_among_the_bundled(tmp_path):
    msg = _error(str(tmp_path / "six_agents.yaml"))
    assert str(tmp_path) in msg and "no such file" in msg


def test_empty_file_gives_the_defaults(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    assert load_profile(path) == load_profile(Profile(name=str(path)))


# ---- the commands' defaults are named once, in rlhab.profile ------------------------------------
DEFAULTED = {"episodes": "DEFAULT_EPISODES", "batch_size": "DEFAULT_BATCH", "batch": "DEFAULT_BATCH", "grid_km": "DEFAULT_GRID_KM"}


def test_every_episodes_batch_and_grid_default_is_the_named_one():
    """No function or CLI option of rlhab restates 100 episodes, a batch of 128 or the 5 km grid:
    each takes rlhab.profile's constant, so a change of default is one line."""
    import ast
    from pathlib import Path

    import rlhab
    from rlhab import profile

    assert (profile.DEFAULT_EPISODES, profile.DEFAULT_BATCH, profile.DEFAULT_GRID_KM) == (100, 128, 5.0)
    literal, named = [], 0
    for path in sorted(Path(rlhab.__file__).parent.rglob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            args = [*fn.args.args, *fn.args.kwonlyargs]
            defaults = [None] * (len(fn.args.args) - len(fn.args.defaults)) + [*fn.args.defaults, *fn.args.kw_defaults]
            for arg, default in zip(args, defaults):
                if arg.arg not in DEFAULTED or default is None:
                    continue
                if isinstance(default, ast.Call) and default.args:  # typer.Option(DEFAULT, "--flag", ...)
                    default = default.args[0]
                if isinstance(default, ast.Constant) and isinstance(default.value, (int, float)) and not isinstance(default.value, bool):
                    literal.append(f"{path.name}:{fn.lineno} {fn.name}({arg.arg}={default.value})")
                elif isinstance(default, ast.Name) and default.id == DEFAULTED[arg.arg]:
                    named += 1
    assert not literal, literal
    assert named >= 15  # the library's and the CLI's baseline, evaluate, report, sweep, rollout, animation ...
