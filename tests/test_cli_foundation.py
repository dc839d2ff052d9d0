"""The `rlhab` CLI's foundation: profiles shown and refused (exit 2, one line, no traceback), bench."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from rlhab import __version__
from rlhab.cli.main import app

runner = CliRunner()


def refused(args) -> str:
    """Run the CLI expecting a user error: exit 2, one line on stderr, no traceback; return it."""
    result = runner.invoke(app, args)
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output and result.stdout == ""
    assert lines[0].startswith("error: ")
    return lines[0]


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"rlhab {__version__}"


def test_profile_list_names_the_bundled_profiles():
    result = runner.invoke(app, ["profile", "list"])
    assert result.exit_code == 0
    assert {"four_agents.yaml", "six_agents.yaml", "eleven_agents.yaml"} <= set(result.stdout.split())


def test_profile_show_prints_the_resolved_profile_with_overrides():
    result = runner.invoke(app, ["profile", "show", "six_agents.yaml", "--set", "episode.steps=100", "--set", "episode.altitude_km=[16, 24]"])
    assert result.exit_code == 0, result.output
    shown = yaml.safe_load(result.stdout)
    assert shown["agents"] == 6 and shown["episode"]["steps"] == 100
    assert shown["episode"]["altitude_km"] == [16.0, 24.0]
    assert shown["region"]["coverage_radius_km"] == 150.0 and shown["qmix"]["batch_size"] == 128  # defaults filled in


def test_profile_show_takes_a_path(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("agents: 2\n")
    result = runner.invoke(app, ["profile", "show", str(path)])
    assert result.exit_code == 0 and yaml.safe_load(result.stdout)["agents"] == 2


@pytest.mark.parametrize(
    "sets, must_say",
    [
        (["episode.stepz=3"], ["unknown key episode.stepz", "steps"]),
        (["agents=six"], ["agents = 'six'", "integer"]),
        (["agents=yes"], ["agents = True"]),
        (["agents=0"], ["agents = 0", "greater than or equal to 1"]),
        (["region.center_lat=123.4"], ["region.center_lat = 123.4"]),
        (["episode.altitude_km=[25, 15]"], ["episode.altitude_km = [25, 15]", "min < max"]),
        (["episode.altitude_km=[15]"], ["episode.altitude_km = [15]"]),
        (["observation.levels=1"], ["observation.levels = 1"]),
        (["episode.steps"], ["--set episode.steps", "key=value"]),
    ],
)
def test_bad_overrides_exit_2_with_one_line(sets, must_say):
    args = ["profile", "show", "six_agents.yaml"]
    for s in sets:
        args += ["--set", s]
    line = refused(args)
    for part in must_say:
        assert part in line, (part, line)


def test_missing_profile_exits_2_naming_it():
    line = refused(["profile", "show", "nine_agents.yaml"])
    assert "nine_agents.yaml" in line and "six_agents.yaml" in line


@pytest.mark.parametrize(
    "text, must_say",
    [
        ("agents: 3\nepisode: {steps: [1, 2\n", "not valid YAML"),
        ("agents: 3\nregion:\n  centre_lat: 30\n", "unknown key region.centre_lat"),
        ("- just\n- a list\n", "mapping"),
        ("episode:\n  dt_s: fast\n", "episode.dt_s = 'fast'"),
    ],
)
def test_bad_profile_files_exit_2_naming_the_file(tmp_path, text, must_say):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    line = refused(["profile", "show", str(path)])
    assert str(path) in line and must_say in line, line


def test_the_installed_console_script_refuses_without_a_traceback(tmp_path):
    script = Path(sys.executable).parent / "rlhab"
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: -3\n")
    out = subprocess.run([str(script), "profile", "show", str(bad)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stdout == "" and "Traceback" not in out.stderr
    assert out.stderr.strip().count("\n") == 0
    assert f"profile {bad}: agents = -3 is not allowed" in out.stderr


# ---- bench --------------------------------------------------------------------------------------
def test_bench_quick_json_reports_agent_steps_per_second(embedded_home):
    result = runner.invoke(app, ["bench", "--quick", "--json", "--only", "sim"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["sim_agent_steps_per_s"] > 0
    assert report["sim_agents"] == 6
    batches = {int(k): v for k, v in report["sim_batches"].items()}
    assert max(batches) >= 256 and all(v > 0 for v in batches.values())
    assert report["sim_agent_steps_per_s"] == max(batches.values())
    assert batches[report["sim_best_batch"]] == report["sim_agent_steps_per_s"]
    assert report["sim_agent_steps_per_s_batch_256"] == batches[256]


def test_bench_unknown_benchmark_exits_2():
    line = refused(["bench", "--only", "warp-drive"])
    assert "warp-drive" in line and "sim" in line


# ---- the error boundary and the library/CLI split ------------------------------------------------
def test_guarded_turns_user_errors_into_exit_2_and_ctrl_c_into_130(capsys):
    import typer

    from rlhab.cli.common import guarded
    from rlhab.errors import WindDataError

    @guarded
    def bad_file():
        raise WindDataError("wind file x.nc: no such file")

    @guarded
    def interrupted():
        raise KeyboardInterrupt

    with pytest.raises(typer.Exit) as info:
        bad_file()
    assert info.value.exit_code == 2
    assert capsys.readouterr().err.strip() == "error: wind file x.nc: no such file"
    with pytest.raises(typer.Exit) as info:
        interrupted()
    assert info.value.exit_code == 130


def test_library_parameters_are_shown_as_the_commands_flags():
    import typer

    from rlhab.cli.common import command_flags, flag_message
    from rlhab.errors import RlhabError

    def cmd(episodes: int = typer.Option(1, "--episodes", "-n"), out: str = typer.Option(None, "--out"),
            resume: str = typer.Option(None, "--resume"), steps: int = typer.Option(None, "--steps")) -> None: ...  # fmt: skip

    assert command_flags(cmd) == {"episodes": "--episodes", "out": "--out", "resume": "--resume", "steps": "--steps"}
    flags = command_flags(cmd, {"out_dir": "out"})  # the command's own mapping of a library name to its option
    assert flags == {"episodes": "--episodes", "out": "--out", "resume": "--resume", "steps": "--steps", "out_dir": "--out"}
    assert flag_message(RlhabError("episodes 0: must be at least 1", param="episodes"), flags) == "--episodes 0: must be at least 1"
    assert flag_message(RlhabError("out_dir x: not a folder", param="out_dir"), flags) == "--out x: not a folder"  # an alias
    # only `param` is the command's to write: the rest of the line is the library's, and an error without one is left alone
    assert flag_message(RlhabError("out r: has a run (resume r)", param="out"), flags) == "--out r: has a run (resume r)"
    assert flag_message(RlhabError("episodes 0: must be at least 1"), flags) == "episodes 0: must be at least 1"
    assert flag_message(RlhabError("steps: too many", param="steps"), flags) == "--steps: too many"
    assert flag_message(RlhabError("too many", param="steps"), flags) == "--steps: too many"
    # a parameter this command has no flag for, and a profile key that ends like one, stay as they are
    assert flag_message(RlhabError("mixer 'sum': not allowed", param="mixer"), flags) == "mixer 'sum': not allowed"
    assert flag_message(RlhabError("e.g. episode.steps=100"), flags) == "e.g. episode.steps=100"


def test_the_library_never_imports_typer_or_rich():
    code = (
        "import sys\n"
        "import rlhab, rlhab.env, rlhab.sim, rlhab.observe, rlhab.rewards, rlhab.views, rlhab.controllers, rlhab.winds, rlhab.profile\n"
        "import rlhab.store, rlhab.geometry.frame, rlhab.render, rlhab.bench, rlhab.winds.build.embedded, rlhab.winds.build.perturb\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('typer', 'rich', 'click'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
