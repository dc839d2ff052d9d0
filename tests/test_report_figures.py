"""Figure builders of the report: the small pure pieces and byte-stable output."""

import numpy as np
import pytest

from rlhab.errors import RlhabError
from rlhab.metrics import METRIC_COLUMNS
from rlhab.report import figures as F
from rlhab.report.compare import pick_episodes
from rlhab.report.labels import METRICS
from rlhab.report.select import Team
from rlhab.runs import read_train_metrics


def test_every_metric_column_has_a_label():
    assert list(METRICS) == METRIC_COLUMNS
    assert METRICS["group_twr"].show(0.6543) == "65.4" and METRICS["coverage_over_time"].show_diff(-0.012) == "-1.2"


def test_moving_average_by_hand_skipping_gaps():
    np.testing.assert_allclose(F.moving_average(np.array([1.0, 2.0, 3.0, 4.0]), 2), [1.0, 1.5, 2.5, 3.5])
    np.testing.assert_allclose(F.moving_average(np.array([1.0, np.nan, 3.0]), 2), [1.0, 1.0, 3.0])


def test_random_starts_are_seeded_and_inside_the_circle():
    a = F.random_disc_points(12, 150.0, seed=0)
    assert a.shape == (12, 2) and np.all(np.hypot(a[:, 0], a[:, 1]) <= 150.0)
    np.testing.assert_array_equal(a, F.random_disc_points(12, 150.0, seed=0))
    assert not np.array_equal(a, F.random_disc_points(12, 150.0, seed=1))


def test_rendering_the_same_figure_gives_the_same_bytes():
    rows = [{"group_twr": t, "separation_ratio_d": s} for t, s in [(0.2, 0.1), (0.9, 0.4), (0.5, 0.3)]]
    series = [F.Series("baseline", 4, rows), F.Series("qmix", 6, rows[::-1])]
    one = F.render(F.scatter_twr(series, "separation_ratio_d"), "s", "t", "c")
    two = F.render(F.scatter_twr(series, "separation_ratio_d"), "s", "t", "c")
    assert one.png == two.png and one.svg == two.svg
    assert F.team_markers(series) == {4: "o", 6: "^"}


def test_shown_episodes_spread_from_worst_to_best_baseline_twr():
    twr = [0.9, 0.1, 0.5, 0.7, 0.3]
    keys = [(0, e) for e in range(5)]
    rows = [{"group_twr": t} for t in twr]
    team = Team("p.yaml", 3, None, {"baseline": None}, keys, {"baseline": rows})
    assert pick_episodes(team, "baseline", 3) == [(0, 1), (0, 2), (0, 0)]  # TWR 0.1, 0.5, 0.9
    assert pick_episodes(team, "baseline", 9) == [(0, 1), (0, 4), (0, 2), (0, 3), (0, 0)]


def test_training_metrics_read_empty_cells_as_missing(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("env_steps,charts/group_twr,eval/group_twr\n100,0.5,\n200,0.6,0.7\n")
    cols = read_train_metrics(path)
    np.testing.assert_array_equal(cols["env_steps"], [100.0, 200.0])
    assert np.isnan(cols["eval/group_twr"][0]) and cols["eval/group_twr"][1] == 0.7
    path.write_text("steps\n1\n")
    with pytest.raises(RlhabError, match="no rows with an env_steps column"):
        read_train_metrics(path)
