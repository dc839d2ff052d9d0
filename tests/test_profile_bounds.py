"""Hostile numbers and hostile YAML (issue 10, classes 3, 7 and 8): every numeric profile key refuses
NaN, ±inf and values past its bounds with a ProfileError naming the key; every CLI number and
seed is checked before any work; a profile cannot exhaust memory or the stack; a bare profile
name is the bundled profile."""

from __future__ import annotations

import math
import typing
from pathlib import Path

import annotated_types as at
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.errors import ProfileError, RlhabError, shown
from rlhab.profile import SEED_MAX, Profile, load_profile, parse_override


def _numeric_keys(model: type[BaseModel] = Profile, prefix: str = "") -> dict[str, tuple[type, float | None, float | None]]:
    """Every numeric key of the profile (walking the pydantic models): dotted key -> (type, lowest, highest allowed)."""
    keys = {}
    for name, info in model.model_fields.items():
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            keys.update(_numeric_keys(ann, f"{prefix}{name}."))
            continue
        args = typing.get_args(ann)
        base = ann if ann in (int, float) else (args[0] if args and args[0] in (int, float) else None)
        if base is None:
            continue
        lo = hi = None
        for m in info.metadata:
            if isinstance(m, (at.Ge, at.Gt)):
                lo = m.ge if isinstance(m, at.Ge) else m.gt
            if isinstance(m, (at.Le, at.Lt)):
                hi = m.le if isinstance(m, at.Le) else m.lt
        keys[f"{prefix}{name}"] = (base, lo, hi, ann)
    return keys


NUMERIC = _numeric_keys()


def test_the_walk_finds_every_section_and_every_integer_is_bounded():
    assert {"agents", "seed", "region.center_lat", "episode.altitude_km", "dynamics.ascend_mps", "qmix.hidden_sizes",
            "reward.coverage_weight", "baseline.hysteresis_deg"} <= set(NUMERIC)  # fmt: skip
    unbounded = [k for k, (base, lo, hi, ann) in NUMERIC.items() if base is int and ann is int and hi is None]
    assert unbounded == [], f"integer keys without an upper bound (every size that allocates must have one): {unbounded}"


def _as_written(key: str, x):
    """x in the shape the key takes (a pair, a list of widths, a number)."""
    ann = NUMERIC[key][3]
    if typing.get_origin(ann) is tuple:
        return [x, x] if typing.get_args(ann)[-1] is not Ellipsis else [x]
    return x


def _bad_values(key: str):
    base, lo, hi, _ = NUMERIC[key]
    bad = [st.just(float("nan")), st.just(float("inf")), st.just(float("-inf"))]
    if base is int:
        if lo is not None:
            bad.append(st.integers(min_value=-(2**80), max_value=int(lo) - (0 if lo != int(lo) else 1)))
        if hi is not None:
            bad.append(st.integers(min_value=int(hi) + 1, max_value=2**80))
    else:
        if lo is not None:
            bad.append(st.floats(max_value=float(lo), exclude_max=True, min_value=float(lo) - 1e12))
        if hi is not None:
            bad.append(st.floats(min_value=float(hi), exclude_min=True, max_value=float(hi) + 1e12))
    return st.one_of(bad)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(NUMERIC)).flatmap(lambda k: st.tuples(st.just(k), _bad_values(k))))
def test_every_numeric_key_refuses_nan_inf_and_out_of_range_naming_the_key(case):
    key, x = case
    with pytest.raises(ProfileError) as err:
        load_profile("six_agents.yaml", {key: _as_written(key, x)})
    msg = str(err.value)
    assert key in msg and "\n" not in msg and len(msg) < 400, msg


@pytest.mark.parametrize("text", [".nan", ".inf", "-.inf", "[.nan, 0.1]"])
def test_non_finite_yaml_values_are_refused_through_set(text):
    with pytest.raises(ProfileError, match="finite"):
        load_profile("six_agents.yaml", dict([parse_override(f"dynamics.ascend_mps={text}" if "[" in text else f"reward.coverage_weight={text}")]))


# ---- CLI numbers: every float option finite, every --seed in the one range, before any work ----------
def _commands():
    """(argv prefix with the required options, callback) of every command of the app, groups included."""
    required = {"evaluate": ["--run", "nowhere"], "report": ["--compare", "baseline"], "sweep": ["--seeds", "0"],
                "fetch-era5": ["--month", "7"]}  # fmt: skip
    for c in app.registered_commands:
        name = c.name or c.callback.__name__.replace("_", "-")
        yield [name, *required.get(name, [])], c.callback
    for g in app.registered_groups:
        for c in g.typer_instance.registered_commands:
            yield [g.name, c.name or c.callback.__name__.replace("_", "-")], c.callback


def _options(callback, kind):
    hints = typing.get_type_hints(callback.__wrapped__)
    import inspect

    for name, p in inspect.signature(callback).parameters.items():
        ann = hints.get(name)
        if ann is kind or kind in typing.get_args(ann):
            yield [d for d in p.default.param_decls if d.startswith("--")][0]


FLOAT_OPTIONS = [(argv, flag) for argv, cb in _commands() for flag in _options(cb, float)]
SEED_OPTIONS = [(argv, flag) for argv, cb in _commands() for flag in _options(cb, int) if flag == "--seed"]


def test_the_walk_finds_the_float_and_seed_options():
    flags = {(a[0], f) for a, f in FLOAT_OPTIONS}
    assert {("baseline", "--grid-km"), ("evaluate", "--grid-km"), ("report", "--grid-km"), ("fetch-era5", "--retry-wait-s")} <= flags
    assert {a[0] for a, _ in SEED_OPTIONS} >= {"baseline", "train", "evaluate", "report"}


@pytest.mark.parametrize("argv,flag", FLOAT_OPTIONS, ids=[" ".join(a[:2]) + " " + f for a, f in FLOAT_OPTIONS])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_every_float_option_refuses_non_finite_values_before_any_work(argv, flag, value, tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "home"))
    r = CliRunner().invoke(app, [*argv, flag, value])
    assert r.exit_code == 2, r.output
    assert f"{flag} {value}: must be a finite number" in r.output
    assert not (tmp_path / "home").exists()  # nothing was started


@pytest.mark.parametrize("argv,flag", SEED_OPTIONS, ids=[a[0] for a, _ in SEED_OPTIONS])
@pytest.mark.parametrize("value", ["-1", str(SEED_MAX + 1), str(2**70)])
def test_every_seed_option_has_the_one_seed_range(argv, flag, value, tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "home"))
    r = CliRunner().invoke(app, [*argv, flag, value])
    assert r.exit_code == 2, r.output
    assert f"--seed {value}: must be at least 0 and at most {SEED_MAX:,}" in " ".join(r.output.split())
    assert not (tmp_path / "home").exists()


@pytest.mark.parametrize("args,flag", [
    (["baseline", "--episodes", str(2**70)], "--episodes"),
    (["baseline", "--batch-size", "100000000"], "--batch-size"),
    (["baseline", "--grid-km", "1e-6"], "--grid-km"),
    (["train", "--threads", "100000"], "--threads"),
    (["train", "--steps", str(2**70)], "--steps"),
    (["report", "--compare", "baseline", "--bootstrap", str(10**12)], "--bootstrap"),
    (["sweep", "--seeds", "0-10000000000", "--address", "none"], "--seeds"),
    (["sweep", "--seeds", "0", "--workers", "100000000", "--address", "none"], "--workers"),
])  # fmt: skip
def test_sizes_that_allocate_are_bounded(args, flag, tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "home"))
    r = CliRunner().invoke(app, [*args])
    assert r.exit_code == 2, r.output
    assert r.output.strip().startswith(f"error: {flag} ") and "at most" in r.output, r.output


# ---- YAML that would exhaust memory or the stack ------------------------------------------------------------
def _billion_laughs(levels: int = 8) -> str:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, levels + 1)]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("text,expected", [
    (_billion_laughs(), "expands to more than"),
    ("agents: " + "[" * 3000 + "]" * 3000, "nested deeper than"),
    ("agents: " + "{a: " * 3000 + "1" + "}" * 3000, "nested deeper than"),
    ("agents: &a [*a]", "refers to a value that contains it"),
])  # fmt: skip
def test_yaml_bombs_and_deep_nesting_are_refused_quickly_in_one_short_line(text, expected, tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError) as err:
        load_profile(str(path))
    assert expected in str(err.value) and len(str(err.value)) < 200, str(err.value)[:300]
    value = _flow_laughs() if text.startswith("a0") else text.split(": ", 1)[1]
    with pytest.raises(ProfileError, match=expected):  # the same bounds for --set values
        parse_override(f"agents={value}")


def _flow_laughs(levels: int = 8) -> str:
    items = ["&a0 [x, x, x, x, x, x, x, x, x]"] + [f"&a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, levels + 1)]
    return "[" + ", ".join(items) + "]"


def test_a_profile_file_is_at_most_a_megabyte(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("# " + "x" * 1_100_000 + "\nagents: 4\n")
    with pytest.raises(ProfileError, match="larger than 1,000,000 bytes"):
        load_profile(str(path))


@pytest.mark.parametrize("overrides", [{"agents": "x" * 100_000}, {"qmix.hidden_sizes": list(range(50_000))}, {"x" * 10_000: 1}])
def test_echoed_values_are_capped_at_about_a_hundred_characters(overrides):
    with pytest.raises(ProfileError) as err:
        load_profile("six_agents.yaml", overrides)
    assert len(str(err.value)) < 400 and "characters)" in str(err.value), str(err.value)


def test_the_cli_error_line_is_one_short_line_whatever_the_input():
    r = CliRunner().invoke(app, ["profile", "show", "--set", "agents=" + "y" * 200_000])
    assert r.exit_code == 2 and len(r.output) < 400 and r.output.count("\n") <= 3, r.output[:500]


def test_shown_cuts_long_values_and_keeps_one_line():
    assert shown("a\nb") == "'a\\nb'" and shown("x" * 10) == repr("x" * 10)
    cut = shown("z" * 1000)
    assert len(cut) < 130 and cut.endswith("(1,002 characters)")


# ---- a bare name is the bundled profile; a path is a file --------------------------------------------------
def test_a_bare_name_is_the_bundled_profile_even_beside_a_local_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("six_agents.yaml").write_text("agents: 2\n")
    bundled = load_profile("six_agents.yaml")
    assert bundled.agents == 6 and bundled.name == "six_agents.yaml"
    local = load_profile("./six_agents.yaml")
    assert local.agents == 2 and local.name == "./six_agents.yaml"
    assert load_profile(None).agents == 6  # the default is the bundled one too
    r = CliRunner().invoke(app, ["profile", "show", "./six_agents.yaml"])
    assert r.exit_code == 0 and "agents: 2" in r.output


def test_a_bare_name_that_is_not_bundled_may_be_a_file_here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("mine.yaml").write_text("agents: 3\n")
    assert load_profile("mine.yaml").agents == 3
    with pytest.raises(ProfileError, match="no such file and no bundled profile"):
        load_profile("absent.yaml")


def test_profile_help_says_where_a_profile_comes_from():
    r = CliRunner().invoke(app, ["baseline", "--help"], env={"COLUMNS": "200"})
    assert "./NAME.yaml" in r.output
    r = CliRunner().invoke(app, ["profile", "show", "--help"], env={"COLUMNS": "200"})
    assert "./NAME.yaml" in r.output and "bundled" in r.output


def test_library_arguments_have_the_same_bounds(winds6, embedded_home, tmp_path):
    from rlhab.jobs import run_baseline

    prof = load_profile("six_agents.yaml", {"episode.steps": 10})
    for kwargs, param in [({"seed": -1}, "seed"), ({"seed": SEED_MAX + 1}, "seed"), ({"episodes": 2**70}, "episodes"),
                          ({"grid_km": math.nan}, "grid_km"), ({"grid_km": 0.01}, "grid_km")]:  # fmt: skip
        args = {"episodes": 2, **kwargs}
        with pytest.raises(RlhabError) as err:
            run_baseline(profile=prof, out_dir=tmp_path / "b", winds=winds6, **args)
        assert err.value.param == param and str(err.value).startswith(param), str(err.value)
    assert not (tmp_path / "b").exists()
