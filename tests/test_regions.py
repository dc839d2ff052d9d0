"""Coverage regions: polygons and no-fly zones wherever a circle was, the circle unchanged.

Lloyd's relaxation in a square and an L-shape, area metrics checked cell by cell on hand-drawn
polygons, starts outside no-fly zones, the frame's documented error, and bad outlines refused.
"""

from __future__ import annotations

import collections
import json
import math

import numpy as np
import pyproj
import pytest
import shapely
from shapely.geometry.polygon import orient

from baseline_helpers import make_traj
from rlhab.baseline import VoronoiController, lloyd_relaxation
from rlhab.geometry.frame import KM_PER_DEG, latlon_to_xy, xy_to_latlon
from rlhab.geometry.polygon_cells import clipped_polygon_cells, polygon_centroids
from rlhab.metrics import _covered_cells_per_step, coverage_heatmap, episode_metrics, metric_grid
from rlhab.profile import Reward, load_profile
from rlhab.regions import CircleRegion, PolygonRegion, build_region
from rlhab.regions.parse import outline_lonlat
from rlhab.rewards import paper_reward, team_terms

SQUARE = shapely.Polygon([(0, 0), (100, 0), (100, 100), (0, 100)])
L_SHAPE = shapely.Polygon([(0, 0), (100, 0), (100, 40), (40, 40), (40, 100), (0, 100)])


def second_moment(geom, p) -> float:
    """int over geom of |x - p|^2 dA, exactly (Green's theorem over every ring, holes subtracted)."""
    total = 0.0
    for part in shapely.get_parts(geom):
        if part.is_empty:
            continue
        part = orient(part, 1.0)  # exterior counter-clockwise, holes clockwise
        for ring in [part.exterior, *part.interiors]:
            c = np.asarray(ring.coords) - p
            x0, y0, x1, y1 = c[:-1, 0], c[:-1, 1], c[1:, 0], c[1:, 1]
            cross = x0 * y1 - x1 * y0
            total += float(np.sum(cross * (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1)) / 12.0)
    return total


def energy(points, domain) -> float:
    cells = clipped_polygon_cells(points, domain)
    return sum(second_moment(c, p) for c, p in zip(cells, points))


# ---- Lloyd's relaxation in polygons ------------------------------------------------------------
@pytest.mark.parametrize("domain", [SQUARE, L_SHAPE], ids=["square", "L-shape"])
def test_lloyd_lowers_the_energy_and_converges_to_the_centroids_inside(domain):
    start = np.random.default_rng(4).uniform(0.0, 30.0, (5, 2))  # bunched in one corner
    energies, p = [energy(start, domain)], start
    for _ in range(60):
        p = lloyd_relaxation(p, domain, iterations=1)
        energies.append(energy(p, domain))
        assert shapely.contains_xy(domain, p[:, 0], p[:, 1]).all()
    assert all(b <= a * (1 + 1e-12) for a, b in zip(energies, energies[1:]))
    assert energies[-1] < 0.5 * energies[0]
    p = lloyd_relaxation(p, domain, iterations=400)
    _, centroid = polygon_centroids(p, domain)
    np.testing.assert_allclose(p, centroid, atol=0.05)  # km in a 100 km domain: a fixed point


def test_the_square_splits_into_its_quarters():
    p = lloyd_relaxation(np.array([[10.0, 10.0], [60.0, 12.0], [14.0, 70.0], [80.0, 90.0]]), SQUARE, iterations=300)
    np.testing.assert_allclose(p, [[25, 25], [75, 25], [25, 75], [75, 75]], atol=0.01)


def test_polygon_given_as_vertices_or_shapely_is_the_same_and_outside_points_come_in():
    start = np.array([[-50.0, 20.0], [150.0, 150.0], [90.0, 90.0]])  # two outside the L
    a = lloyd_relaxation(start, L_SHAPE, iterations=3)
    b = lloyd_relaxation(start, np.asarray(L_SHAPE.exterior.coords)[:-1], iterations=3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (3, 2) and shapely.contains_xy(L_SHAPE, a[:, 0], a[:, 1]).all()
    np.testing.assert_array_equal(lloyd_relaxation(start[None], L_SHAPE, 3)[0], a)  # batches give the same


def test_a_centroid_outside_a_non_convex_cell_goes_to_the_nearest_interior_point():
    # a U: one generator owns both arms, whose joint centroid lies in the notch
    u = shapely.Polygon([(0, 0), (100, 0), (100, 100), (70, 100), (70, 20), (30, 20), (30, 100), (0, 100)])
    p = lloyd_relaxation(np.array([[50.0, 10.0], [50.0, 400.0]]), u, iterations=1)
    assert shapely.contains_xy(u, p[:, 0], p[:, 1]).all()
    _, centroid = polygon_centroids(np.array([[50.0, 10.0], [50.0, 99.0]]), u)
    assert not shapely.contains_xy(u, *centroid[1])  # the case this test is about


def test_a_circle_stays_the_exact_arc_code():
    p = np.random.default_rng(1).uniform(-100, 100, (6, 2))
    np.testing.assert_array_equal(lloyd_relaxation(p, CircleRegion(150.0), 5), lloyd_relaxation(p, 150.0, 5))


# ---- area metrics on hand-drawn polygons ---------------------------------------------------------
RECT = PolygonRegion(shapely.box(0.0, 0.0, 100.0, 50.0))
U_RECT = PolygonRegion(shapely.box(0.0, 0.0, 100.0, 50.0).difference(shapely.box(40.0, 20.0, 60.0, 60.0)))


def test_the_grid_of_a_rectangle_is_its_cells():
    gx, gy, mask = metric_grid(RECT, 5.0)
    np.testing.assert_array_equal(gx, 2.5 + 5.0 * np.arange(20))
    np.testing.assert_array_equal(gy, 2.5 + 5.0 * np.arange(10))
    assert mask.all() and mask.shape == (10, 20) and RECT.area_km2 == 5000.0


@pytest.mark.parametrize(("region", "sensor_km", "covered", "cells"), [
    (RECT, 7.5, 4, 200),    # the four cells round (50, 25): centres 3.5 km away; the next ring is 7.9 km
    (RECT, 8.0, 12, 200),   # ... and that ring's eight
    (U_RECT, 8.0, 2, 176),  # the notch (4 x 6 cells) is not region: only (47.5, 17.5) and (52.5, 17.5) count
])  # fmt: skip
def test_area_metrics_are_exact_on_a_hand_drawn_polygon(region, sensor_km, covered, cells, monkeypatch):
    T = 3
    traj = make_traj(np.full((1, T + 1, 1), 50.0), np.full((1, T + 1, 1), 25.0))
    profile = load_profile("six_agents.yaml", {"agents": 1, "episode.steps": T, "region.sensor_radius_km": sensor_km})
    monkeypatch.setattr("rlhab.metrics.build_region", lambda section: region)  # the hand-drawn region
    rows = episode_metrics(traj, profile)[0]
    assert rows["area_covered_pct"] == pytest.approx(100.0 * covered / cells, rel=1e-12)
    assert rows["agent_area_covered_pct"] == pytest.approx(100.0 * covered / cells, rel=1e-12)
    assert rows["coverage_over_time"] == pytest.approx(covered / cells, rel=1e-12)
    heat, _, _, mask = coverage_heatmap(np.array([50.0]), np.array([25.0]), region, sensor_km, 5.0)
    assert int(((heat > 0) & mask).sum()) == covered


def test_coverage_over_time_counts_any_region_shape_cell_by_cell():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-10, 110, (7, 4)), rng.uniform(-10, 60, (7, 4))
    gx, gy, mask = metric_grid(U_RECT, 5.0)
    X, Y = np.meshgrid(gx, gy)
    brute = [(mask & (np.hypot(X[..., None] - x[t], Y[..., None] - y[t]) <= 12.0).any(-1)).sum() for t in range(7)]
    np.testing.assert_array_equal(_covered_cells_per_step(x, y, 12.0, gx, gy, mask), brute)


# ---- New Mexico: starts, waypoints, rewards, metrics ---------------------------------------------
@pytest.fixture(scope="module")
def nm():
    return load_profile("new_mexico.yaml")


def test_the_new_mexico_outline_is_the_states(nm):
    region = build_region(nm.region)
    assert region.shape == "polygon" and region.has_no_fly
    bootheel = latlon_to_xy(np.array([31.5]), np.array([-108.6]), nm.region.center_lat, nm.region.center_lon)
    el_paso_south = latlon_to_xy(np.array([31.5]), np.array([-106.6]), nm.region.center_lat, nm.region.center_lon)
    assert region.inside(*bootheel)[0] and not region.inside(*el_paso_south)[0]  # non-convex
    wsmr = latlon_to_xy(np.array([33.0]), np.array([-106.45]), nm.region.center_lat, nm.region.center_lon)
    assert region.no_fly_inside(*wsmr)[0] and region.inside(*wsmr)[0]
    assert 300_000 < region.area_km2 < 330_000  # the state: 314,917 km^2
    tx, ty = region.target_km
    assert region.inside(tx, ty) and not region.no_fly_inside(tx, ty)


def test_no_balloon_starts_in_a_no_fly_zone(nm, winds6):
    from rlhab.sim import Simulator

    sim = Simulator(nm, winds6)
    st = sim.reset(0, range(300))
    assert sim.region.inside(st.x_km, st.y_km).all()
    assert not sim.region.no_fly_inside(st.x_km, st.y_km).any()
    again = sim.reset(0, [7, 3])
    np.testing.assert_array_equal(again.x_km, st.x_km[[7, 3]])  # per-episode draws, whatever the batch
    # uniform: the share of starts west of the frame's meridian is that of the free area
    free = build_region(nm.region)._free.geom
    west = free.intersection(shapely.box(-1e4, -1e4, 0.0, 1e4)).area / free.area
    assert abs((st.x_km < 0).mean() - west) < 0.03


def test_baseline_waypoints_never_lie_in_a_no_fly_zone(nm):
    region = build_region(nm.region)
    rng = np.random.default_rng(3)
    x, y = region.sample(rng, 8 * 6)
    x = x.reshape(8, 6) + rng.normal(0, 40, (8, 6))  # some start outside, some in the zone
    wp = VoronoiController(nm).assign_waypoints(x, y.reshape(8, 6))
    assert region.inside(wp[..., 0], wp[..., 1]).all()
    assert not region.no_fly_inside(wp[..., 0], wp[..., 1]).any()


def test_the_reward_penalises_balloons_in_a_zone_and_its_dispersion_target_is_documented(nm):
    region = build_region(nm.region)
    zx, zy = latlon_to_xy(np.array([33.0]), np.array([-106.45]), nm.region.center_lat, nm.region.center_lon)
    x, y = np.array([[zx[0], 200.0]]), np.array([[zy[0], 250.0]])
    team = team_terms(x, y, np.zeros((1, 2)), region)
    assert team.inside.tolist() == [[True, True]] and team.no_fly.tolist() == [[True, False]]
    plain = paper_reward(team, Reward())
    assert paper_reward(team, Reward(no_fly_weight=10.0)) == pytest.approx(plain - 10.0 * 0.5)
    assert region.dispersion_target_km(6) == pytest.approx(math.sqrt(region.area_km2 / (math.pi * 6)))
    assert nm.target_separation_km() == region.dispersion_target_km(6)


def test_observations_keep_their_layout_on_a_polygon(nm):
    region = build_region(nm.region)
    x = np.array([[region.target_km[0], region.bounds_km[0]]])  # deep inside; on the west edge
    y = np.array([[region.target_km[1], 0.0]])
    ratio = region.home_ratio(None, x, y)
    assert ratio[0, 0] < 0.6 and ratio[0, 1] == pytest.approx(1.0, abs=1e-9)
    assert region.boundary_distance_km(np.array([region.bounds_km[0] - 10.0]), np.array([0.0]))[0] == pytest.approx(-10.0)


def test_no_fly_columns_only_when_the_profile_has_zones(nm):
    T = 4
    inside_zone = latlon_to_xy(np.array([33.0]), np.array([-106.45]), nm.region.center_lat, nm.region.center_lon)
    x = np.tile([[inside_zone[0][0], 200.0]], (1, T + 1, 1)).reshape(1, T + 1, 2)
    y = np.tile([[inside_zone[1][0], 250.0]], (1, T + 1, 1)).reshape(1, T + 1, 2)
    p = load_profile("new_mexico.yaml", {"agents": 2, "episode.steps": T})
    row = episode_metrics(make_traj(x, y), p)[0]
    assert row["no_fly_fraction"] == 0.5
    assert (row["no_fly_fraction_balloon_0"], row["no_fly_fraction_balloon_1"]) == (1.0, 0.0)
    circle = episode_metrics(make_traj(x * 0.1, y * 0.1), load_profile("six_agents.yaml", {"agents": 2, "episode.steps": T}))[0]
    assert not any(k.startswith("no_fly") for k in circle)


def test_a_circle_profile_writes_exactly_its_old_keys():
    p = load_profile("six_agents.yaml")
    assert list(p.to_dict()["region"]) == ["name", "center_lat", "center_lon", "coverage_radius_km", "sensor_radius_km"]
    assert list(p.to_dict()["reward"]) == ["kind", "coverage_weight", "dispersion_weight"]
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    r = 150.0 * np.sqrt(rng_b.random(6))
    theta = rng_b.uniform(0.0, 2.0 * np.pi, 6)
    x, y = build_region(p.region).sample(rng_a, 6)
    np.testing.assert_array_equal(x, r * np.sin(theta))  # the simulator's draws since 0.1.0
    np.testing.assert_array_equal(y, r * np.cos(theta))


# ---- the frame: exact membership, documented distortion ------------------------------------------
def test_the_frame_keeps_lon_lat_edges_straight_and_its_error_is_as_documented(nm):
    lat0, lon0 = nm.region.center_lat, nm.region.center_lon
    lat, lon = xy_to_latlon(*latlon_to_xy(np.array([37.0, 31.33]), np.array([-109.05, -103.0]), lat0, lon0), lat0, lon0)
    np.testing.assert_allclose([lat, lon], [[37.0, 31.33], [-109.05, -103.0]], atol=1e-12)
    geod = pyproj.Geod(ellps="WGS84")
    for edge_lat, err in ((31.33, -0.033), (37.0, 0.034)):  # east-west scale at the state's edges
        ground_km = geod.inv(-106.0, edge_lat, -105.0, edge_lat)[2] / 1000.0
        assert KM_PER_DEG * math.cos(math.radians(lat0)) / ground_km - 1 == pytest.approx(err, abs=0.001)
    lon, lat = np.asarray(shapely.segmentize(outline_lonlat(nm.region), 0.01).exterior.coords).T
    geodesic_km2 = abs(geod.polygon_area_perimeter(lon, lat)[0]) / 1e6
    assert build_region(nm.region).area_km2 / geodesic_km2 - 1 == pytest.approx(0.0036, abs=0.0002)


def test_winds_cover_new_mexico(nm, winds6):
    from rlhab.winds.areas import get_region

    for field in (winds6.forecast, winds6.truth):
        field.check_holds(nm)  # the embedded grid (25-45 N, 118.6-94.6 W) holds the state
    lon, lat = np.asarray(outline_lonlat(nm.region).exterior.coords).T
    assert get_region(nm.region.name).contains(lat, lon).all()  # fetch-era5 --region sw-us


# ---- bad outlines are refused with one line ------------------------------------------------------
def _profile_error(tmp_path, region_yaml: str) -> str:
    from typer.testing import CliRunner

    from rlhab.cli.main import app

    path = tmp_path / "p.yaml"
    path.write_text("region:\n  center_lat: 34.0\n  center_lon: -106.0\n" + region_yaml)
    result = CliRunner().invoke(app, ["profile", "show", str(path)])
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    return lines[0]


@pytest.mark.parametrize(("region_yaml", "must_say"), [
    ("  shape: polygon\n  polygon: [[34, -106], [35, -106]]\n", ["region.polygon", "at least 3"]),
    ("  shape: polygon\n  polygon: [[34, -107], [35, -105], [35, -107], [34, -105]]\n", ["region.polygon", "self-intersecting"]),
    ("  shape: polygon\n  geojson: /no/such/file.json\n", ["region.geojson", "no such file"]),
    ("  shape: polygon\n", ["region.polygon", "region.geojson"]),
    ("  polygon: [[34, -107], [35, -105], [35, -107]]\n", ["region.shape: polygon"]),
    ("  no_fly: [[[34, -106], [35, -106]]]\n", ["region.no_fly", "zone 0", "at least 3"]),
    ("  shape: oval\n", ["region.shape", "circle", "polygon"]),
])  # fmt: skip
def test_bad_polygons_are_refused_naming_the_key(tmp_path, region_yaml, must_say):
    msg = _profile_error(tmp_path, region_yaml)
    assert all(s in msg for s in must_say), msg


@pytest.mark.parametrize("content", ["not json {", json.dumps({"type": "Point", "coordinates": [0, 0]}), json.dumps([1, 2])])
def test_garbage_geojson_is_refused(tmp_path, content):
    (tmp_path / "g.json").write_text(content)
    msg = _profile_error(tmp_path, f"  shape: polygon\n  geojson: {tmp_path / 'g.json'}\n")
    assert "region.geojson" in msg and ("GeoJSON" in msg or "Point" in msg), msg


def test_a_geojson_multipolygon_with_a_hole(tmp_path):
    outer = [[-107, 33], [-105, 33], [-105, 35], [-107, 35], [-107, 33]]
    hole = [[-106.5, 33.5], [-105.5, 33.5], [-105.5, 34.5], [-106.5, 34.5], [-106.5, 33.5]]
    island = [[-104, 33], [-103.5, 33], [-103.5, 33.5], [-104, 33]]
    gj = {"type": "Feature", "geometry": {"type": "MultiPolygon", "coordinates": [[outer, hole], [island]]}}
    (tmp_path / "r.geojson").write_text(json.dumps(gj))
    p = load_profile("six_agents.yaml", {"region.shape": "polygon", "region.geojson": str(tmp_path / "r.geojson"), "region.center_lat": 34.0, "region.center_lon": -106.0})
    region = build_region(p.region)
    assert not region.inside(0.0, 0.0) and region.inside(*latlon_to_xy(33.2, -106.8, 34.0, -106.0))  # the hole; the ring
    x, y = region.sample(np.random.default_rng(0), 2000)
    assert region.inside(x, y).all() and (x > 150).any()  # the island gets its share


def test_controllers_see_the_region_and_the_env_renders_it(nm, winds6):
    from rlhab import parallel_env
    from rlhab.sim import Simulator
    from rlhab.views import ForecastView

    sim = Simulator(nm, winds6)
    view = ForecastView.of(sim)
    assert view.region is sim.region and view.radius_km == sim.region.size_km
    env = parallel_env("new_mexico.yaml", render_mode="rgb_array", overrides={"episode.steps": 3}, winds=winds6)
    obs, _ = env.reset(seed=0)
    assert len(next(iter(obs.values()))) == nm.obs_size()
    env.step({a: 1 for a in env.agents})
    assert env.render().ndim == 3


@pytest.mark.parametrize("source", ["geojson", "polygon"])
def test_one_baseline_run_reads_its_geojson_once_and_builds_its_region_once(source, tmp_path, embedded_store_root, monkeypatch):
    """From load to run folder: a GeoJSON file is read once (at load, into the profile's record),
    the region built once and shared by the checks, the winds' bounds, the simulator, the
    controller and the metrics; nothing parses the outline or the zones again while it runs."""
    import rlhab.regions as regions
    import rlhab.regions.parse as parse
    from rlhab.jobs import run_baseline
    from rlhab.store import Store

    for cached in (regions.build_region, parse.outline_lonlat, parse.section_no_fly, parse.recorded_geometry, parse._read_record):
        cached.cache_clear()
    counts = collections.Counter()

    class Counted(PolygonRegion):
        def __init__(self, *args, **kwargs):
            counts["built"] += 1
            super().__init__(*args, **kwargs)

    def counted(name, fn):
        def call(*args, **kwargs):
            counts[name] += 1
            return fn(*args, **kwargs)
        return call

    monkeypatch.setattr(regions, "PolygonRegion", Counted)
    monkeypatch.setattr(parse, "geojson_record", counted("read", parse.geojson_record))
    monkeypatch.setattr(parse, "polygon_from_latlon", counted("parsed", parse.polygon_from_latlon))
    outline = [[-109.05, 37.0], [-103.0, 37.0], [-103.06, 32.0], [-109.05, 31.33], [-109.05, 37.0]]
    (tmp_path / "nm.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [outline]}))
    sets = {"agents": 3, "episode.steps": 20}
    if source == "geojson":
        sets.update({"region.polygon": None, "region.geojson": str(tmp_path / "nm.geojson")})
    profile = load_profile("new_mexico.yaml", sets)
    assert counts["built"] == 1 and counts["read"] == (source == "geojson")  # the profile's checks build it
    loaded = counts.copy()
    result = run_baseline(profile=profile, episodes=2, out_dir=tmp_path / "run", store=Store(embedded_store_root))
    assert len(result.rows) == 2 and (tmp_path / "run" / "episodes.csv").is_file()
    assert counts == loaded  # the run built, read and parsed nothing again
    if source == "geojson":
        assert parse.recorded_geometry.cache_info().misses == 1  # the file's outline, parsed for its centre once
