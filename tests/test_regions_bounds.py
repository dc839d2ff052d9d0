"""Issue 24, the region's share: geometry recorded by content (2), regions with no room (6), one
vertex bound and a file cap (7), deep GeoJSON (9a), type errors in words (10c), longitudes (12)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.errors import ProfileError
from rlhab.profile import load_profile
from rlhab.regions import build_region
from rlhab.regions import parse as region_parse
from rlhab.regions.region import MIN_ACCEPTANCE
from rlhab.report.select import geometry_problem, pairing_problems
from rlhab.runs.meta import read_profile

SQUARE = [[-107.0, 33.0], [-105.0, 33.0], [-105.0, 35.0], [-107.0, 35.0], [-107.0, 33.0]]
CENTRE = {"region.center_lat": 34.0, "region.center_lon": -106.0}


def _poly(**over):
    return load_profile("six_agents.yaml", {"region.shape": "polygon", **CENTRE, **over})


def _write(path, coords, kind="Polygon"):
    path.write_text(json.dumps({"type": kind, "coordinates": coords}))
    return path


def _refusal(overrides) -> str:
    with pytest.raises(ProfileError) as err:
        load_profile("six_agents.yaml", overrides)
    msg = str(err.value)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


# ---- defect 2: a GeoJSON region is recorded by content ------------------------------------------
def test_the_profile_records_the_files_content_and_sha256(tmp_path):
    path = _write(tmp_path / "r.geojson", [SQUARE])
    p = _poly(**{"region.geojson": str(path)})
    rec = p.region.geojson_file
    assert rec.path == str(path) and rec.sha256 == region_parse.sha256_text(rec.geometry)
    assert json.loads(rec.geometry) == {"type": "Polygon", "coordinates": [SQUARE]}  # the numbers as read
    # 2 x 2 degrees at 34 N in the frame: (2 K cos 34)(2 K), K km per degree
    k = 6371.0088 * math.pi / 180.0
    assert build_region(p.region).area_km2 == pytest.approx(4 * k * k * math.cos(math.radians(34.0)), rel=1e-12)


def test_a_run_folders_profile_needs_no_file_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "rel.geojson", [SQUARE])
    _write(tmp_path / "zone.geojson", [[[-106.5, 33.5], [-106.0, 33.5], [-106.0, 34.0], [-106.5, 33.5]]])
    p = _poly(**{"region.geojson": "rel.geojson", "region.no_fly": "zone.geojson"})
    run = tmp_path / "run"
    run.mkdir()
    (run / "profile.yaml").write_text(p.to_yaml())
    (tmp_path / "rel.geojson").unlink()  # the files are gone, and we report from elsewhere
    (tmp_path / "zone.geojson").unlink()
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    back = read_profile(run)
    assert back == p and build_region(back.region).no_fly.area == build_region(p.region).no_fly.area


def test_an_edited_file_makes_another_geometry_and_runs_do_not_pair(tmp_path):
    path = _write(tmp_path / "r.geojson", [SQUARE])
    a = _poly(**{"region.geojson": str(path)})
    os.utime(path, ns=(1, 1))  # a different mtime: the edit is seen even within one clock tick
    _write(path, [[[-107.0, 33.0], [-104.0, 33.0], [-104.0, 35.0], [-107.0, 35.0], [-107.0, 33.0]]])
    b = _poly(**{"region.geojson": str(path)})
    assert a.region.geojson == b.region.geojson and a.region.geojson_file.sha256 != b.region.geojson_file.sha256
    line = geometry_problem(a, b)
    assert line and a.region.geojson_file.sha256[:12] in line and b.region.geojson_file.sha256[:12] in line

    class Run:  # what pairing_problems reads of a run
        def __init__(self, profile):
            self.profile, self.meta, self.rows = profile, {"seed": 0, "winds": {}}, [{"seed": 0, "episode": 0}]

    problems = pairing_problems(Run(a), Run(b))
    assert len(problems) == 1 and "geometry differs" in problems[0]


def test_same_content_under_another_path_pairs(tmp_path):
    one, two = _write(tmp_path / "one.geojson", [SQUARE]), _write(tmp_path / "two.geojson", [SQUARE])
    assert geometry_problem(_poly(**{"region.geojson": str(one)}), _poly(**{"region.geojson": str(two)})) is None


def test_a_record_whose_geometry_was_edited_is_refused(tmp_path):
    path = _write(tmp_path / "r.geojson", [SQUARE])
    data = _poly(**{"region.geojson": str(path)}).to_dict()
    data["region"]["geojson_file"]["geometry"] = data["region"]["geojson_file"]["geometry"].replace("-105.0", "-104.0")
    from rlhab.profile import profile_from_dict

    with pytest.raises(ProfileError, match="region.geojson_file: its geometry does not match its sha256"):
        profile_from_dict(data)


def test_overriding_the_path_reads_the_new_file(tmp_path):
    one = _write(tmp_path / "one.geojson", [SQUARE])
    two = _write(tmp_path / "two.geojson", [[[-107.0, 33.0], [-106.0, 33.0], [-106.0, 34.0], [-107.0, 33.0]]])
    p = load_profile(_poly(**{"region.geojson": str(one)}), {"region.geojson": str(two)})
    assert p.region.geojson_file.path == str(two) and build_region(p.region).area_km2 < 0.3 * build_region(_poly(**{"region.geojson": str(one)}).region).area_km2


# ---- defect 6: regions with (almost) no room ------------------------------------------------------
def test_a_no_fly_strip_of_1e8_degrees_is_refused_at_load():
    west = [[30, -110], [40, -110], [40, -106 - 1e-8], [30, -106 - 1e-8]]
    east = [[30, -106], [40, -106], [40, -100], [30, -100]]
    msg = _refusal({**CENTRE, "region.no_fly": [west, east]})
    assert "region.no_fly" in msg and "km2" in msg and "at least 1 km2" in msg


def test_a_circle_whose_zone_leaves_a_2_km_hole_is_refused_on_the_samplers_odds(tmp_path):
    d = 1.0 / 111.195  # 1 km in degrees of latitude: the hole is about 2 km across
    ring = [[-110, 30], [-100, 30], [-100, 40], [-110, 40], [-110, 30]]
    hole = [[-106 - d, 34 - d], [-106 + d, 34 - d], [-106 + d, 34 + d], [-106 - d, 34 + d], [-106 - d, 34 - d]]
    msg = _refusal({**CENTRE, "region.no_fly": str(_write(tmp_path / "z.geojson", [ring, hole]))})
    # free area ~ (2 km)^2 / cos-scale, over the 150 km disc: ~5e-5 of the draws land in it
    assert "region.no_fly" in msg and f"at least {MIN_ACCEPTANCE:g}" in msg, msg


def test_a_polygon_1e9_degrees_across_is_refused_at_load():
    msg = _refusal({"region.shape": "polygon", **CENTRE, "region.polygon": [[34, -106], [34, -106 + 1e-9], [34 + 1e-9, -106]]})
    assert msg.startswith("profile six_agents.yaml: region.polygon: the region has") and "at least 1 km2" in msg


def test_the_cli_refuses_before_any_run_folder_exists(tmp_path):
    out = tmp_path / "run"
    zone = [[30, -110], [40, -110], [40, -100], [30, -100]]  # covers the whole circle
    result = CliRunner().invoke(app, ["baseline", "-n", "1", "--set", f"region.no_fly=[{json.dumps(zone)}]", "--out", str(out)])
    assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1, result.output
    assert not out.exists()


def test_a_polygon_sampler_draws_in_bounded_rounds():
    region = build_region(_poly(**{"region.polygon": [[33, -107], [33, -105], [35, -105], [35, -107]]}).region)
    x, y = region.sample(np.random.default_rng(0), 3_000_000)  # > one round's 2**20 draws
    assert len(x) == 3_000_000 and region.inside(x, y).all()


# ---- defect 7: one vertex bound for every source, a file cap --------------------------------------
def _circle_ring(n, lon0, lat0, r_deg):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([lon0 + r_deg * np.cos(t), lat0 + r_deg * np.sin(t)], axis=-1).tolist()
    return ring + [ring[0]]


def test_outline_and_zones_share_one_vertex_bound(tmp_path):
    half = region_parse.MAX_VERTICES // 2 + 10
    outline = _write(tmp_path / "o.geojson", [_circle_ring(half, -106.0, 34.0, 1.0)])
    zone = _write(tmp_path / "z.geojson", [_circle_ring(half, -106.0, 34.0, 0.2)])
    _poly(**{"region.geojson": str(outline)})  # each alone is within the bound
    msg = _refusal({"region.shape": "polygon", **CENTRE, "region.geojson": str(outline), "region.no_fly": str(zone)})
    assert "vertices together" in msg and f"{region_parse.MAX_VERTICES:,}" in msg


def test_a_geojson_past_the_vertex_bound_is_refused_before_shapely(tmp_path, monkeypatch):
    path = _write(tmp_path / "big.geojson", [_circle_ring(region_parse.MAX_VERTICES + 1, -106.0, 34.0, 1.0)])
    monkeypatch.setattr(region_parse.shapely, "Polygon", None)  # never built
    msg = _refusal({"region.shape": "polygon", **CENTRE, "region.geojson": str(path)})
    assert "region.geojson" in msg and f"more than {region_parse.MAX_VERTICES:,} vertices" in msg


def test_a_geojson_file_past_the_size_cap_is_refused_before_it_is_read(tmp_path, monkeypatch):
    path = tmp_path / "huge.geojson"
    with open(path, "wb") as fh:
        fh.truncate(region_parse.MAX_GEOJSON_BYTES + 1)  # sparse: no disk used
    monkeypatch.setattr("builtins.open", None)  # never opened
    msg = _refusal({"region.shape": "polygon", **CENTRE, "region.geojson": str(path)})
    assert "region.geojson" in msg and f"at most {region_parse.MAX_GEOJSON_BYTES:,}" in msg


# ---- defect 9a: GeoJSON nested past the recursion limit -------------------------------------------
@pytest.mark.parametrize("text", [
    '{"type": "Polygon", "coordinates": ' + "[" * 100_000 + "]" * 100_000 + "}",
    '{"type": "Polygon", "coordinates": [[' + "[" * 60 + "1" + "]" * 60 + "]]}",
    json.dumps({"type": "FeatureCollection", "features": [{"type": "FeatureCollection", "features": []}]}),
])  # fmt: skip
def test_deeply_nested_geojson_is_one_line(tmp_path, text):
    (tmp_path / "d.geojson").write_text(text)
    msg = _refusal({"region.shape": "polygon", **CENTRE, "region.geojson": str(tmp_path / "d.geojson")})
    assert msg.startswith("profile six_agents.yaml: region.geojson = ")


# ---- defect 10c: type errors in words --------------------------------------------------------------
@pytest.mark.parametrize(("key", "value", "words"), [
    ("region.no_fly", 7, "must be a list or text"),
    ("region.polygon", 7, "must be a list"),
    ("episode.altitude_km", "x", "must be a list"),
    ("region.geojson", 7, "must be text"),
    ("region", 7, "must be a section"),
])  # fmt: skip
def test_type_errors_say_what_is_allowed_in_words(key, value, words):
    msg = _refusal({key: value})
    assert f"{key} = {value!r} is not allowed: {words}" in msg and "tuple" not in msg and "[float" not in msg, msg


# ---- defect 12: longitudes normalised once, on input ----------------------------------------------
def test_a_polygon_mixing_longitude_forms_is_one_square():
    plain = _poly(**{"region.polygon": [[33, -107], [33, -105], [35, -105], [35, -107]]})
    mixed = _poly(**{"region.polygon": [[33, -107], [33, 255], [35, -105], [35, 253]]})
    assert mixed.region.latlon_bounds() == pytest.approx(plain.region.latlon_bounds()) == (33, 35, -107, -105)
    assert build_region(mixed.region).area_km2 == pytest.approx(build_region(plain.region).area_km2, rel=1e-12)


def test_normalising_leaves_longitudes_in_the_window_bit_for_bit():
    lon = np.array([-106.6 + 1e-13, -286.5, 73.3, 253.4, -180.0, 360.0])
    out = region_parse.near_lon(lon, -106.6)
    assert out[0] == lon[0] and out[2] == lon[2] and np.all((out - -106.6 >= -180) & (out - -106.6 < 180))
    assert out[3] == 253.4 - 360.0 and out[5] == 0.0
