"""Named data regions: the bundled table, a user's extension, and helpful refusals."""

from __future__ import annotations

import json

import pytest

from rlhab.winds.era5 import plan_era5
from rlhab.winds.build.igra2 import read_station_list
from rlhab.winds.areas import RegionError, get_region, regions
from rlhab.geometry.frame import KM_PER_DEG
from rlhab.profile import load_profile


def test_sw_us_holds_the_coverage_circle_plus_an_eight_degree_drift_margin():
    reg = get_region("sw-us")
    p = load_profile("six_agents.yaml")
    assert (reg.center_lat, reg.center_lon) == (p.region.center_lat, p.region.center_lon)
    margin_deg = 8.0 + p.region.coverage_radius_km / KM_PER_DEG  # 8 deg + 1.35 deg of circle
    assert reg.south <= 35.0 - margin_deg and reg.north >= 35.0 + margin_deg
    assert reg.west <= -106.6 - margin_deg and reg.east >= -106.6 + margin_deg
    assert reg.area == (45.0, -125.0, 25.0, -95.0)


def test_every_bundled_sw_us_station_lies_in_the_region():
    reg = get_region("sw-us")
    stations = read_station_list(reg.stations)
    assert len(stations) == 11 and {"USM00072365", "USM00072274", "USM00072376"} <= {s.id for s in stations}
    assert all(reg.contains(s.lat, s.lon) for s in stations)


def test_a_user_table_in_rlhab_home_adds_regions(tmp_path):
    (tmp_path / "regions.json").write_text(json.dumps({"alps": {"title": "Alps", "area": [50, 2, 42, 16], "center": [46, 9]}}))
    table = regions(tmp_path)
    assert "sw-us" in table and table["alps"].area == (50.0, 2.0, 42.0, 16.0)
    plan = plan_era5("alps", 1, [2023], home=tmp_path)
    assert plan.parts[0].request()["area"] == [50.0, 2.0, 42.0, 16.0]


def test_longitudes_in_0_360_are_brought_to_minus_180_180(tmp_path):
    (tmp_path / "regions.json").write_text(json.dumps({"box": {"area": [40, 250, 30, 260]}}))
    reg = get_region("box", tmp_path)
    assert (reg.west, reg.east) == (-110.0, -100.0) and reg.contains(35.0, 255.0)


@pytest.mark.parametrize(
    "table, says",
    [
        ("{not json", "not valid JSON"),
        ('{"x": {"area": [30, 0, 40, 10]}}', "need -90 <= S < N <= 90"),
        ('{"x": {"area": [40, 10, 30, 0]}}', "need W < E"),
        ('{"x": {"title": "no area"}}', "area [N, W, S, E] is required"),
        ('{"x": {"area": [40, 0, 30, 10], "colour": "red"}}', "unknown key(s) colour"),
    ],
)
def test_a_bad_user_table_is_one_line_naming_the_file(tmp_path, table, says):
    (tmp_path / "regions.json").write_text(table)
    with pytest.raises(RegionError) as info:
        regions(tmp_path)
    assert says in str(info.value) and "regions.json" in str(info.value)


def test_an_unknown_region_lists_the_known_ones():
    with pytest.raises(RegionError) as info:
        get_region("mars")
    assert "'mars'" in str(info.value) and "sw-us" in str(info.value)
