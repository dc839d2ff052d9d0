"""Builders of small IGRA2 station files, and a stand-in IGRA2 archive on 127.0.0.1.

`level_line` and `header_line` write the fixed columns of the IGRA v2 format (docs/winds.md, 'IGRA2 format') exactly;
`write_station` puts soundings into ``<ID>-data.txt`` (or a zip of it). `direction_speed` turns
u, v back into the (from-direction, speed x 10) that IGRA2 stores.

`ArchiveStub` serves station files like NOAA's data-por folder, with Range requests, and faults
a test can ask for: `fail_next` (5xx replies), `drop_next` (half a body, then the connection
closes), `missing` (404s).

Run by hand to write a month of July-like soundings for every SW-US station (walk-through):
``python tests/igra2_helpers.py DIR --year 2023 --month 7``.
"""

from __future__ import annotations

import calendar
import threading
import zipfile
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from loopback_helpers import LoopbackServer, send_file

MISSING = -9999

# id, lat, lon of a few SW-US stations (as the bundled list has them)
ALBUQUERQUE = ("USM00072365", 35.0378, -106.6219)
FLAGSTAFF = ("USM00072376", 35.2303, -111.8214)
TUCSON = ("USM00072274", 32.2278, -110.9558)


def header_line(station_id: str, year: int, month: int, day: int, hour: int, numlev: int, lat: float, lon: float, reltime: int = 9999) -> str:
    """'#' + ID (2-12) YEAR (14-17) MONTH (19-20) DAY (22-23) HOUR (25-26) RELTIME (28-31)
    NUMLEV (33-36) P_SRC (38-45) NP_SRC (47-54) LAT (56-62) LON (64-71), degrees x 1e4."""
    return (
        f"#{station_id:<11} {year:4d} {month:02d} {day:02d} {hour:02d} {reltime:04d} {numlev:4d} "
        f"{'ncdc-gts':<8} {'ncdc-gts':<8} {round(lat * 1e4):7d} {round(lon * 1e4):8d}"
    )


def level_line(press_pa: int = MISSING, gph_m: int = MISSING, wdir_deg: int = MISSING, wspd_x10: int = MISSING, lvltyp: str = "10", temp_x10: int = MISSING) -> str:
    """LVLTYP (1-2) ETIME (4-8) PRESS (10-15) flag GPH (17-21) flag TEMP (23-27) flag RH (29-33)
    DPDP (35-39) WDIR (41-45) WSPD (47-51)."""
    return f"{lvltyp:2s} {-8888:5d} {press_pa:6d}{' '}{gph_m:5d}{' '}{temp_x10:5d}{' '}{MISSING:5d} {MISSING:5d} {wdir_deg:5d} {wspd_x10:5d}"


def direction_speed(u_mps, v_mps) -> tuple[np.ndarray, np.ndarray]:
    """(direction the wind comes FROM in whole degrees, speed in tenths of m/s), as IGRA2 stores."""
    u, v = np.asarray(u_mps, dtype=np.float64), np.asarray(v_mps, dtype=np.float64)
    direction = np.rint(np.degrees(np.arctan2(-u, -v)) % 360.0).astype(int)
    return direction, np.rint(np.hypot(u, v) * 10.0).astype(int)


def std_pressure_pa(height_m) -> np.ndarray:
    from rlhab.winds.atmosphere import pressure_pa

    return np.rint(pressure_pa(np.asarray(height_m, dtype=np.float64) / 1000.0)).astype(int)


def wind_levels(u_mps, v_mps, heights_m: Sequence[float]) -> list[str]:
    """Level lines at `heights_m` with winds u, v (scalars or per-height arrays) and std pressures."""
    h = np.asarray(heights_m, dtype=np.float64)
    u = np.broadcast_to(np.asarray(u_mps, dtype=np.float64), h.shape)
    v = np.broadcast_to(np.asarray(v_mps, dtype=np.float64), h.shape)
    d, s = direction_speed(u, v)
    p = std_pressure_pa(h)
    return [level_line(int(pi), int(round(hi)), int(di), int(si)) for pi, hi, di, si in zip(p, h, d, s)]


def sounding(station: tuple[str, float, float], when: str, levels: Iterable[str], numlev: int | None = None) -> list[str]:
    """Header + level lines; `when` is 'YYYY-MM-DDTHH'."""
    levels = list(levels)
    date, hour = when.split("T")
    y, m, d = (int(x) for x in date.split("-"))
    sid, lat, lon = station
    return [header_line(sid, y, m, d, int(hour), len(levels) if numlev is None else numlev, lat, lon), *levels]


def write_station(folder: Path, station_id: str, lines: Iterable[str], zipped: bool = False) -> Path:
    """Write ``<ID>-data.txt`` (or ``<ID>-data.txt.zip``) into folder."""
    folder.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines) + "\n"
    if zipped:
        path = folder / f"{station_id}-data.txt.zip"
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(f"{station_id}-data.txt", text)
        return path
    path = folder / f"{station_id}-data.txt"
    path.write_text(text, encoding="ascii")
    return path


def july_winds(h_km: np.ndarray, day: int, hour: int, lat: float, lon: float) -> tuple[np.ndarray, np.ndarray]:
    """July-like winds for the walk-through files: westerlies below ~18.6 km, easterlies above."""
    phase = 2 * np.pi * (day + hour / 24.0) / 5.0 + np.deg2rad(lon) * 3
    u = 9.0 * np.tanh((18.6 + 0.3 * np.sin(phase) - h_km) / 1.6) + 0.1 * (lat - 35.0)
    v = 2.0 * np.sin(2 * np.pi * (h_km - 15.0) / 5.0 + phase)
    return u, v


def write_month(folder: Path, year: int, month: int, stations_csv: Path | None = None, top_km: float = 28.0) -> list[Path]:
    """Every 00Z/12Z sounding of a month for every station of the bundled SW-US list (zipped)."""
    from rlhab.winds.build.igra2 import read_station_list

    stations = read_station_list(stations_csv or "igra2_sw_us_stations.csv")
    heights_m = np.arange(12000.0, top_km * 1000.0 + 1, 300.0)
    paths = []
    for st in stations:
        lines = []
        for day in range(1, calendar.monthrange(year, month)[1] + 1):
            for hour in (0, 12):
                u, v = july_winds(heights_m / 1000.0, day, hour, st.lat, st.lon)
                lines += sounding((st.id, st.lat, st.lon), f"{year:04d}-{month:02d}-{day:02d}T{hour:02d}", wind_levels(u, v, heights_m))
        paths.append(write_station(folder, st.id, lines, zipped=True))
    return paths


class ArchiveStub(LoopbackServer):
    """Station files served as ``/data-por/<ID>-data.txt.zip`` from memory on 127.0.0.1."""

    def __init__(self, files: dict[str, bytes]):
        super().__init__()
        self.files = dict(files)
        self.hits: list[tuple[str, str]] = []  # (path, Range header)
        self._fail: list[int] = []
        self.drop_next = 0
        self._lock = threading.Lock()

    def fail_next(self, status: int = 503, times: int = 1) -> None:
        with self._lock:
            self._fail.extend([status] * times)

    @property
    def url(self) -> str:
        return f"{self.base}/data-por"

    def handler(self) -> type[BaseHTTPRequestHandler]:
        stub = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:
                pass

            def do_GET(self) -> None:
                stub.hits.append((self.path, self.headers.get("Range", "")))
                body = stub.files.get(self.path.removeprefix("/data-por/"))
                with stub._lock:
                    status = stub._fail.pop(0) if stub._fail else (404 if body is None else None)
                    drop = status is None and stub.drop_next > 0
                    stub.drop_next -= drop
                if status is not None:
                    self.send_response(status)
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                send_file(self, body, "application/zip", drop=drop)

        return Handler


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="write a month of generated IGRA2 soundings for the SW-US stations")
    ap.add_argument("folder", type=Path)
    ap.add_argument("--year", type=int, default=2023)
    ap.add_argument("--month", type=int, default=7)
    args = ap.parse_args()
    for p in write_month(args.folder, args.year, args.month):
        print(p)
