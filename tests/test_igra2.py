"""IGRA2 station files: fixed columns, the wind convention, what is skipped and counted; download."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from igra2_helpers import ALBUQUERQUE, FLAGSTAFF, TUCSON, ArchiveStub, header_line, level_line, sounding, wind_levels, write_station
from rlhab.winds.build.igra2 import (
    SondeCounts,
    SondeDataError,
    download_station_files,
    parse_station_text,
    read_soundings,
    read_station_list,
    wind_uv,
)

EVERYWHERE = lambda lat, lon: True  # noqa: E731
STATIONS = read_station_list("igra2_sw_us_stations.csv")


@pytest.mark.parametrize(
    "direction, u, v",
    [(270, 10.0, 0.0), (90, -10.0, 0.0), (0, 0.0, -10.0), (360, 0.0, -10.0), (180, 0.0, 10.0), (225, 7.0711, 7.0711)],
)
def test_direction_is_where_the_wind_comes_from(direction, u, v):
    """A wind from the west (270) blows toward the east: +u. From the north (0): -v."""
    got_u, got_v = wind_uv(direction, 10.0)
    assert float(got_u) == pytest.approx(u, abs=1e-4) and float(got_v) == pytest.approx(v, abs=1e-4)


def test_the_fixed_columns_are_read_as_the_format_says():
    hdr = header_line("USM00072365", 2023, 7, 4, 12, 2, 35.0378, -106.6219)
    assert hdr[1:12] == "USM00072365" and hdr[13:17] == "2023" and hdr[18:20] == "07" and hdr[21:23] == "04"
    assert hdr[24:26] == "12" and hdr[32:36] == "   2" and hdr[55:62] == " 350378" and hdr[63:71] == "-1066219"
    lvl = level_line(5475, 20100, 270, 123)
    assert lvl[9:15] == "  5475" and lvl[16:21] == "20100" and lvl[40:45] == "  270" and lvl[46:51] == "  123"
    counts = SondeCounts()
    [s] = parse_station_text([hdr, lvl, level_line(10000, 16200, 90, 55)], [2023], 7, counts)
    assert s.station_id == "USM00072365" and s.time == np.datetime64("2023-07-04T12:00")
    assert (s.lat, s.lon) == (pytest.approx(35.0378), pytest.approx(-106.6219))
    assert list(s.height_m) == [16200.0, 20100.0]  # sorted by height
    assert s.u_mps == pytest.approx([-5.5, 12.3])  # 5.5 m/s from the east; 12.3 m/s from the west
    assert s.v_mps == pytest.approx([0.0, 0.0], abs=1e-9)


def test_missing_values_and_malformed_lines_are_skipped_and_counted():
    lines = [
        level_line(10000, 16000, 270, 100),  # a level before any header
        *sounding(ALBUQUERQUE, "2023-07-01T00", [
            level_line(10000, 16000, 270, 100),
            level_line(7000, 18500, -9999, 50),  # missing direction
            level_line(5000, 20500, 90, -8888),  # speed removed by QC
            level_line(3000, -9999, 90, 40),  # no height: one from pressure, between 5000 and 2000 Pa
            "21 garbage",  # too short
            level_line(2000, 26500, 80, 60),
        ]),
        "#USM00072365 20x3 07 01 12 0000    1",  # a damaged header: its level goes with it
        level_line(10000, 16000, 270, 100),
        *sounding(ALBUQUERQUE, "2023-07-01T06", [level_line(10000, 16000, 270, 100)]),  # not 00Z/12Z
        *sounding(ALBUQUERQUE, "2023-06-30T12", [level_line(10000, 16000, 270, 100)]),  # another month
        *sounding(ALBUQUERQUE, "2023-07-02T00", [level_line(10000, 16000, -9999, -9999)]),  # no wind at all
    ]
    counts = SondeCounts()
    found = list(parse_station_text(lines, [2023], 7, counts))
    # 3000 Pa: 20500 + 6000 ln(5000/3000) / ln(5000/2000) = 23845 m
    assert len(found) == 1 and found[0].height_m == pytest.approx([16000.0, 23845.0, 26500.0], abs=1.0)
    assert found[0].u_mps == pytest.approx([10.0, -4.0, -5.9088], abs=1e-4)  # 80 deg at 6.0 m/s: u = -6 sin(80)
    assert counts.malformed_lines == 3  # the orphan level, the short line, the damaged header
    assert counts.levels_missing_wind == 3  # missing direction, QC'd speed, and the all-missing level
    assert counts.levels_missing_height == 0 and counts.heights_from_pressure == 1
    assert counts.skipped_off_synoptic_hour == 1 and counts.skipped_no_wind == 1
    assert counts.soundings_in_month == 3  # 01 00Z, 01 06Z, 02 00Z (the damaged header is not counted)


def test_a_wind_level_without_height_gets_one_from_pressure_in_log_p():
    # 7071 Pa is the geometric mean of 10000 and 5000 Pa: halfway in ln(p), so halfway in height
    lines = sounding(ALBUQUERQUE, "2023-07-01T12", [
        level_line(10000, 16000, -9999, -9999),
        level_line(7071, -9999, 270, 80),
        level_line(5000, 20000, -9999, -9999),
        level_line(3000, -9999, 270, 80),  # above the highest level with a height: dropped
    ])
    counts = SondeCounts()
    [s] = parse_station_text(lines, [2023], 7, counts)
    assert s.height_m == pytest.approx([18000.0], abs=0.5) and s.u_mps == pytest.approx([8.0])
    assert counts.heights_from_pressure == 1 and counts.levels_missing_height == 1


def test_a_folder_of_txt_and_zip_files(tmp_path):
    levels = wind_levels(10.0, 0.0, [15000, 20000, 25000])
    write_station(tmp_path, ALBUQUERQUE[0], sounding(ALBUQUERQUE, "2023-07-01T00", levels))
    write_station(tmp_path, FLAGSTAFF[0], sounding(FLAGSTAFF, "2023-07-01T00", levels) + sounding(FLAGSTAFF, "2023-07-01T00", levels), zipped=True)
    write_station(tmp_path, "USM00072520", sounding(("USM00072520", 40.5, -80.2), "2023-07-01T00", levels))  # Pittsburgh: not listed
    (tmp_path / "broken.zip").write_bytes(b"PK\x03\x04 not really")
    (tmp_path / "notes.txt").write_text("ignored")
    found, counts = read_soundings(tmp_path, STATIONS, EVERYWHERE, [2023], 7)
    assert sorted(s.station_id for s in found) == [ALBUQUERQUE[0], FLAGSTAFF[0]]
    assert counts.files_read == 2 and counts.files_other_stations == 1 and counts.skipped_duplicate == 1
    assert counts.files_unreadable == ["broken.zip"]
    assert found[0].u_mps == pytest.approx([10.0, 10.0, 10.0]) and found[0].v_mps == pytest.approx([0, 0, 0], abs=1e-9)


def test_soundings_outside_the_region_are_counted(tmp_path):
    levels = wind_levels(5.0, 0.0, [15000, 20000])
    write_station(tmp_path, TUCSON[0], sounding(TUCSON, "2023-07-01T00", levels))
    found, counts = read_soundings(tmp_path, STATIONS, lambda lat, lon: lat > 33.0, [2023], 7)
    assert found == [] and counts.skipped_outside_region == 1


def test_a_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(SondeDataError) as info:
        read_soundings(tmp_path / "nope", STATIONS, EVERYWHERE, [2023], 7)
    assert "no such folder" in str(info.value)


def test_a_station_list_that_is_not_csv_is_refused(tmp_path):
    bad = tmp_path / "list.csv"
    bad.write_text("id,lat,lon\nUSM1,north,west\n")
    with pytest.raises(SondeDataError) as info:
        read_station_list(bad)
    assert "line 2" in str(info.value)


# ---- download (a stand-in archive on 127.0.0.1) ----------------------------------------------------
def _zip_bytes(station_id: str) -> bytes:
    """A July of soundings, ~170 kB stored: several 64 kB chunks, so a drop half-way keeps some."""
    lines = []
    for day in range(1, 32):
        for hour in (0, 12):
            lines += sounding((station_id, 35.0, -106.6), f"2023-07-{day:02d}T{hour:02d}", wind_levels(10.0, 0.0, np.arange(14000, 27000, 250)))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:  # stored: big enough to split
        zf.writestr(f"{station_id}-data.txt", "\n".join(lines) + "\n")
    return buf.getvalue()


@pytest.fixture()
def archive():
    files = {f"{sid}-data.txt.zip": _zip_bytes(sid) for sid in (ALBUQUERQUE[0], TUCSON[0])}
    with ArchiveStub(files) as stub:
        yield stub


def test_download_retries_5xx_and_resumes_a_dropped_transfer(archive, tmp_path):
    archive.fail_next(503)
    archive.drop_next = 1
    messages: list[str] = []
    got, missing = download_station_files([ALBUQUERQUE[0], TUCSON[0], FLAGSTAFF[0]], tmp_path, archive.url, retry_wait_s=0.0, log=messages.append)
    assert [p.name for p in got] == [f"{ALBUQUERQUE[0]}-data.txt.zip", f"{TUCSON[0]}-data.txt.zip"]
    assert missing == [FLAGSTAFF[0]]  # the archive has no file for it (404)
    for p in got:
        assert p.read_bytes() == archive.files[p.name]
    assert any(rng.startswith("bytes=") for _, rng in archive.hits), (archive.hits, messages)  # the drop was resumed, not restarted
    assert any("HTTP 503" in m for m in messages)
    assert not list(tmp_path.glob(".*.part"))
    hits = len(archive.hits)
    download_station_files([ALBUQUERQUE[0], TUCSON[0]], tmp_path, archive.url)
    assert len(archive.hits) == hits  # complete files are kept


def test_download_resumes_a_part_left_by_an_interrupted_run(archive, tmp_path):
    name = f"{ALBUQUERQUE[0]}-data.txt.zip"
    (tmp_path / f".{name}.part").write_bytes(archive.files[name][:1000])
    [got], _ = download_station_files([ALBUQUERQUE[0]], tmp_path, archive.url)
    assert got.read_bytes() == archive.files[name]
    assert archive.hits == [(f"/data-por/{name}", "bytes=1000-")]


def test_download_gives_up_in_one_line(archive, tmp_path):
    archive.fail_next(503, times=10)
    with pytest.raises(SondeDataError) as info:
        download_station_files([ALBUQUERQUE[0]], tmp_path, archive.url, retries=2, retry_wait_s=0.0)
    assert "failed after 3 tries (HTTP 503)" in str(info.value) and "run again to resume" in str(info.value)
