"""Which runs the comparison report pairs, and how it names what it cannot compare."""

import json
import shutil

import pytest

from rlhab.baseline import VoronoiController
from rlhab.errors import RlhabError, StoreError
from rlhab.profile import Profile
from rlhab.report.select import DEFAULT_BASELINE_CONTROLLER, baseline_command, gather_runs, select_runs
from rlhab.runs import load_run, resolve_run_dir
from rlhab.store import Store
from report_helpers import untrained_qmix, make_run, make_train_run, tiny_profile


@pytest.fixture(scope="module")
def pool(tmp_path_factory, winds6):
    """Real runs of a 3-agent, 40-step profile: one baseline and QMIX runs that do and do not pair."""
    store = Store(tmp_path_factory.mktemp("report_select"))
    p = tiny_profile(3)
    runs = {
        "base": make_run(store, winds6, p, VoronoiController(p), "baseline"),
        "qmix": make_run(store, winds6, p, untrained_qmix(p), "evaluate"),
        "qmix_seed1": make_run(store, winds6, p, untrained_qmix(p), "evaluate", seed=1),
        "qmix_eps2_5": make_run(store, winds6, p, untrained_qmix(p), "evaluate", episodes=range(2, 6)),
    }
    p30 = tiny_profile(3, **{"episode.steps": 30})
    runs["qmix_steps30"] = make_run(store, winds6, p30, untrained_qmix(p30), "evaluate")
    runs["train"] = make_train_run(store, p)
    return store, runs


def specs(pool, *names):
    return [str(pool[1][n]) for n in names]


def test_runs_of_identical_episodes_form_one_team(pool):
    sel = select_runs(pool[0], specs(pool, "base", "qmix"))
    assert sel.issues == [] and sel.missing == []
    (team,) = sel.teams
    assert team.agents == 3 and team.controllers == ["baseline", "qmix"]
    assert team.keys == [(0, 0), (0, 1), (0, 2), (0, 3)]
    # rows are aligned episode by episode with the keys, for both controllers
    for c in ("baseline", "qmix"):
        assert [(r["seed"], r["episode"]) for r in team.rows[c]] == team.keys
    assert team.rows["baseline"][2]["start_time"] == team.rows["qmix"][2]["start_time"]


def test_other_seed_is_reported_and_never_mixed(pool):
    sel = select_runs(pool[0], specs(pool, "base", "qmix_seed1"))
    assert sel.teams[0].controllers == ["baseline"]
    (issue,) = sel.issues
    assert "seeds differ (0 vs 1)" in issue and "not compared" in issue and str(pool[1]["qmix_seed1"]) in issue


def test_other_profile_is_reported_with_the_key_that_differs(pool):
    sel = select_runs(pool[0], specs(pool, "base", "qmix_steps30"))
    assert sel.teams[0].controllers == ["baseline"]
    assert "profiles differ at episode.steps (40 vs 30)" in sel.issues[0]


def test_only_common_episodes_are_compared_and_the_rest_named(pool):
    sel = select_runs(pool[0], specs(pool, "base", "qmix_eps2_5"))
    (team,) = sel.teams
    assert team.keys == [(0, 2), (0, 3)]
    assert any("baseline: 2 of 4 episodes" in n for n in team.notes)
    assert any("qmix: 2 of 4 episodes" in n for n in team.notes)


def test_changed_wind_data_shows_in_start_times(pool, tmp_path):
    # the same episode index starting at another hour means the wind data's time span changed
    copy = tmp_path / "qmix-other-winds"
    shutil.copytree(pool[1]["qmix"], copy)
    rows = json.loads((copy / "episodes.json").read_text())
    rows[1]["start_time"] = "1999-07-01T00:00:00+00:00"
    (copy / "episodes.json").write_text(json.dumps(rows))
    sel = select_runs(pool[0], [str(pool[1]["base"]), str(copy)])
    assert "episode 1 starts at" in sel.issues[0] and "the wind data differ" in sel.issues[0]

    meta = json.loads((copy / "run.json").read_text())
    meta["winds"]["truth"] = "store:another-truth"
    (copy / "run.json").write_text(json.dumps(meta))
    sel = select_runs(pool[0], [str(pool[1]["base"]), str(copy)])
    assert "wind data differ" in sel.issues[0] and "store:another-truth" in sel.issues[0]


def test_missing_qmix_is_named_with_the_commands_to_make_it(pool):
    sel = select_runs(pool[0], specs(pool, "base"))
    (line,) = sel.missing
    assert line.startswith("no QMIX evaluation for six_agents.yaml (3 agents)")
    assert line.endswith(
        "run `rlhab train --profile six_agents.yaml --set agents=3 --set episode.steps=40` "
        "then `rlhab evaluate --run DIR --episodes 4 --seed 0`"
    )
    # with a training run of that profile, the command names it
    sel = select_runs(pool[0], specs(pool, "base", "train"))
    assert sel.missing[0].endswith(f"run `rlhab evaluate --run {pool[1]['train']} --episodes 4 --seed 0`")
    assert sel.teams[0].train_runs["qmix"].dir == pool[1]["train"]  # its learning curves are drawn already


def test_missing_baseline_is_named_with_the_command_that_flies_the_same_episodes(pool):
    sel = select_runs(pool[0], specs(pool, "qmix"))
    (line,) = sel.missing
    assert "no baseline run for six_agents.yaml (3 agents)" in line
    assert "rlhab baseline --profile six_agents.yaml" in line and "--set agents=3" in line
    assert "--set episode.steps=40" in line and "--episodes 4 --seed 0" in line
    assert sel.teams[0].controllers == ["qmix"]


def test_default_takes_the_newest_run_of_each_profile_and_controller(pool, winds6, tmp_path):
    store = Store(tmp_path)
    p = tiny_profile(3)
    make_run(store, winds6, p, VoronoiController(p), "baseline", episodes=range(2))
    newest = make_run(store, winds6, p, VoronoiController(p), "baseline")
    q = make_run(store, winds6, p, untrained_qmix(p), "evaluate")
    sel = select_runs(store)
    (team,) = sel.teams
    assert team.runs["baseline"].dir == newest and team.runs["qmix"].dir == q
    assert len(team.keys) == 4


def test_two_runs_of_one_controller_profile_and_seed_are_refused(pool):
    with pytest.raises(RlhabError, match="both evaluate runs of qmix .* with seed 0"):
        select_runs(pool[0], specs(pool, "base", "qmix", "qmix_eps2_5"))


def test_two_evaluations_of_one_profile_and_seed_trained_otherwise_are_named_by_what_differs(pool, winds6):
    """`rlhab report --runs` with two QMIX evaluations of one profile and seed whose trainings
    differ in a setting: each becomes a controller named by it, the same name on both seeds, so
    each pools over its seeds; the seed itself names nothing."""
    store, runs = pool
    p = tiny_profile(3, **{"qmix.lr": 0.001})
    other = {s: make_run(store, winds6, p, untrained_qmix(p), "evaluate", seed=s) for s in (0, 1)}
    base1 = make_run(store, winds6, tiny_profile(3), VoronoiController(tiny_profile(3)), "baseline", seed=1)
    sel = select_runs(store, [*specs(pool, "base", "qmix", "qmix_seed1"), str(other[0]), str(other[1]), str(base1)])
    lr = tiny_profile(3).qmix.lr
    named = [f"qmix (qmix.lr={lr})", "qmix (qmix.lr=0.001)"]
    assert sel.pooled and [(t.seed, t.controllers) for t in sel.teams] == [(0, ["baseline", *named]), (1, ["baseline", *named])]
    assert sel.teams[0].runs["qmix (qmix.lr=0.001)"].dir == other[0] and sel.teams[1].runs[named[0]].dir == runs["qmix_seed1"]


def test_runs_of_one_controller_with_other_seeds_are_pooled_one_team_per_seed(pool):
    sel = select_runs(pool[0], specs(pool, "base", "qmix", "qmix_seed1"))
    assert sel.pooled and [(t.seed, t.controllers) for t in sel.teams] == [(0, ["baseline", "qmix"]), (1, ["qmix"])]
    (line,) = sel.missing  # seed 1 has no baseline: the command that flies its episodes
    assert "no baseline run for six_agents.yaml (3 agents)" in line and "--seed 1" in line


def test_an_empty_store_says_what_to_run(tmp_path):
    with pytest.raises(RlhabError, match="no baseline or evaluation runs .*rlhab baseline"):
        select_runs(Store(tmp_path))


def test_run_names_resolve_inside_the_store_only(pool, tmp_path):
    store = Store(tmp_path)
    base = store.runs_dir / "baseline" / "my-run"
    shutil.copytree(pool[1]["base"], base)
    assert resolve_run_dir(store, "my-run") == base
    assert resolve_run_dir(store, "baseline/my-run") == base
    for bad in ("../../no-such-dir", "baseline/../../x", "no-such-run", "a/b/c"):
        with pytest.raises(StoreError, match="no such run folder"):
            resolve_run_dir(store, bad)
    shutil.copytree(pool[1]["qmix"], store.runs_dir / "evaluate" / "my-run")
    with pytest.raises(StoreError, match="several runs of that name .* give <kind>/my-run"):
        resolve_run_dir(store, "my-run")
    with pytest.raises(StoreError, match="^run_specs no-such-run: no such run folder"):
        select_runs(store, ["no-such-run"])  # the library names its parameter
    (base / "run.json").write_text("{")
    with pytest.raises(StoreError, match=f"^run_specs {base / 'run.json'}: corrupt or not written by rlhab"):
        select_runs(store, ["baseline/my-run"])


def test_runs_given_are_gathered_into_evaluations_and_trainings(pool):
    gathered = gather_runs(pool[0], specs(pool, "base", "qmix", "train"))
    assert [r.dir for r in gathered.compared] == [pool[1]["base"], pool[1]["qmix"]]
    assert [t.dir for t in gathered.trains] == [pool[1]["train"]] and gathered.issues == []


def test_the_baseline_command_names_a_controller_only_when_it_is_not_the_profiles_default(pool):
    run = load_run(pool[1]["qmix"])
    assert DEFAULT_BASELINE_CONTROLLER == Profile().baseline.controller
    assert "--controller" not in baseline_command(run)
    assert baseline_command(run, "lookahead").strip("`").endswith("--controller lookahead")


def test_a_controller_named_apart_keeps_its_settings_in_figures_wrapped():
    from rlhab.report.labels import controller_label, controller_name

    assert controller_name("qmix (qmix.lr=0.001)") == "QMIX (qmix.lr=0.001)" and controller_name("mappo") == "mappo"
    # a figure's row label: wrapped at spaces, a settings key kept whole
    assert controller_label("qmix (qmix.demonstration_winds=forecast)") == "QMIX\n(qmix.demonstration_winds=forecast)"
    assert controller_label("baseline") == "Baseline"
