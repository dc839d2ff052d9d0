"""`animate_episode`: one episode of a run folder as a GIF (what `--animate out.gif` writes)."""

import numpy as np
import pytest
from PIL import Image

from rlhab.baseline import VoronoiController
from rlhab.errors import RlhabError
from rlhab.report.animate import animate_episode, draw_frames, episode_frames, frame_steps
from rlhab.runs import load_run
from rlhab.store import Store
from report_helpers import untrained_qmix, make_run, tiny_profile


@pytest.fixture(scope="module")
def runs(tmp_path_factory, winds6):
    store = Store(tmp_path_factory.mktemp("animate_home"))
    p = tiny_profile(3)
    return {
        "baseline": load_run(make_run(store, winds6, p, VoronoiController(p), "baseline", episodes=[0, 5])),
        "qmix": load_run(make_run(store, winds6, p, untrained_qmix(p), "evaluate", episodes=[0, 5])),
    }


def frames(path):
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")))
        return out, im.info.get("duration")


def test_frame_steps_span_the_episode_evenly():
    assert frame_steps(40, 120).tolist() == list(range(41))
    s = frame_steps(2880, 120)
    assert len(s) == 120 and s[0] == 0 and s[-1] == 2880 and np.all(np.diff(s) > 0)


def test_baseline_episode_becomes_a_gif_of_the_requested_frames(runs, tmp_path):
    run = runs["baseline"]
    out = animate_episode(run.trajectories(), run.profile, tmp_path / "b.gif", episode=5, max_frames=11, fps=5)
    imgs, duration = frames(out)
    assert len(imgs) == 11 and imgs[0].shape == (500, 900, 3) and duration == 200
    assert np.abs(imgs[-1].astype(int) - imgs[0].astype(int)).sum() > 0  # trails, coverage and clock move
    assert [p.name for p in tmp_path.iterdir()] == ["b.gif"]  # written via a temporary file, nothing left over


def test_waypoints_and_partitions_are_drawn_for_the_baseline(runs, tmp_path):
    run = runs["baseline"]
    ds = run.trajectories()
    assert "waypoint_x_km" in ds
    with_wp = frames(animate_episode(ds, run.profile, tmp_path / "with.gif", max_frames=3))[0]
    without = frames(animate_episode(ds.drop_vars(["waypoint_x_km", "waypoint_y_km"]), run.profile, tmp_path / "without.gif", max_frames=3))[0]
    assert np.abs(with_wp[1].astype(int) - without[1].astype(int)).sum() > 0


def test_qmix_episode_without_waypoints(runs, tmp_path):
    run = runs["qmix"]
    imgs, _ = frames(animate_episode(run.trajectories(), run.profile, tmp_path / "q.gif", episode=0, max_frames=4))
    assert len(imgs) == 4


def test_bad_requests_are_one_line_errors(runs, tmp_path):
    run = runs["qmix"]
    ds = run.trajectories()
    with pytest.raises(RlhabError, match=r"episode 3 is not in these trajectories \(episodes 0, 5\)"):
        animate_episode(ds, run.profile, tmp_path / "x.gif", episode=3)
    with pytest.raises(RlhabError, match="must end in .gif"):
        animate_episode(ds, run.profile, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []


def test_frames_are_computed_first_and_drawn_as_animate_episode_draws_them(runs, tmp_path):
    run = runs["baseline"]
    ds = run.trajectories()
    fr = episode_frames(ds, run.profile, episode=5, max_frames=11)
    T = run.profile.episode.steps
    assert (fr.steps[0], fr.steps[-1], len(fr.steps), len(fr.titles), len(fr.area_pct), len(fr.cells)) == (0, T, 11, 11, 11, 11)
    row = next(r for r in run.rows if int(r["episode"]) == 5)
    assert fr.area_pct[0] == 0.0 and np.all(np.diff(fr.area_pct) >= 0)  # the start counts no step, as in the metrics
    assert fr.area_pct[-1] == pytest.approx(float(row["area_covered_pct"]))  # the whole episode's area, as episodes.csv has it
    assert fr.titles[-1].endswith(f"(step {T}/{T})  {int(ds.sel(episode=5)['inside'][-1].sum())}/3 inside")
    drawn = draw_frames(fr, tmp_path / "drawn.gif", fps=5)
    whole = animate_episode(ds, run.profile, tmp_path / "whole.gif", episode=5, max_frames=11, fps=5)
    assert drawn.read_bytes() == whole.read_bytes()
    assert episode_frames(ds.drop_vars(["waypoint_x_km", "waypoint_y_km"]), run.profile, episode=5).waypoints is None
