"""IGRA2 radiosonde station files: read soundings, turn (direction, speed) into u, v; download.

A station file ``<ID>-data.txt`` (often zipped as ``<ID>-data.txt.zip``) holds soundings, each a
header line starting with ``#`` and one fixed-column line per level (NOAA NCEI's IGRA v2 format description;
docs/winds.md, 'IGRA2 format'). What is used, in 1-based columns:

    header  ID 2-12, YEAR 14-17, MONTH 19-20, DAY 22-23, HOUR 25-26,
            LAT 56-62, LON 64-71 (degrees x 1e4); a sounding's levels are the lines up to the
            next header (NUMLEV is not trusted)
    level   PRESS 10-15 (Pa), GPH 17-21 (m), WDIR 41-45 (degrees, where the wind blows FROM),
            WSPD 47-51 (m/s x 10); -9999 missing, -8888 removed by quality control

Heights are the geopotential heights (GPH); a wind level that reports pressure but no height
gets one interpolated in ln(p) from the sounding's levels that have both. Malformed lines,
missing values, unusable soundings and unreadable files (a damaged zip) are skipped and counted
(`SondeCounts`), never fatal.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import os
import time
import zipfile
import zlib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable, Iterable, Iterator, TextIO

import numpy as np

from rlhab.errors import WindDataError
from rlhab.winds.inputs import check_url

IGRA2_POR_URL = "https://www.ncei.noaa.gov/pub/data/igra/data/data-por"  # full period of record
MISSING = (-9999, -8888)  # missing, removed by quality control
SYNOPTIC_HOURS = (0, 12)


class SondeDataError(WindDataError):
    """A radiosonde folder, station list or download that cannot give a truth field."""


@dataclass(frozen=True)
class Station:
    id: str
    name: str
    lat: float
    lon: float
    elev_m: float


def read_station_list(source: Path | str, base_dir: Path | None = None) -> list[Station]:
    """An IGRA2 station list CSV (id,name,lat,lon,elev_m): a path, or a file bundled with rlhab.

    A relative path is looked for under `base_dir` first (the user's region table lives there).
    """
    name = str(source)
    path = Path(name).expanduser()
    if not path.is_absolute() and base_dir is not None and (base_dir / path).is_file():
        path = base_dir / path
    try:
        if path.is_file():
            text = path.read_text(encoding="utf-8")
        elif "/" not in name and resources.files("rlhab.winds").joinpath(name).is_file():
            text = resources.files("rlhab.winds").joinpath(name).read_text(encoding="utf-8")
        else:
            raise SondeDataError(f"station list {name}: no such file (and no bundled list of that name)")
    except (OSError, UnicodeDecodeError) as err:
        raise SondeDataError(f"station list {name}: cannot be read ({err})") from None
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows or not {"id", "lat", "lon"} <= set(rows[0]):
        raise SondeDataError(f"station list {name}: expected CSV columns id,name,lat,lon,elev_m and at least one row")
    out = []
    for i, row in enumerate(rows, start=2):
        try:
            out.append(Station(row["id"].strip(), (row.get("name") or "").strip(), float(row["lat"]), float(row["lon"]), float(row.get("elev_m") or "nan")))
        except (AttributeError, TypeError, ValueError):
            raise SondeDataError(f"station list {name}: line {i} is not id,name,lat,lon,elev_m with numbers") from None
    return out


def wind_uv(direction_deg, speed_mps) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) in m/s from a meteorological direction (where the wind comes FROM) and a speed.

    A wind from the west (270 deg) blows east: u = +speed; from the north (0 deg): v = -speed.
    """
    rad = np.deg2rad(np.asarray(direction_deg, dtype=np.float64))
    s = np.asarray(speed_mps, dtype=np.float64)
    return -s * np.sin(rad), -s * np.cos(rad)


@dataclass(frozen=True)
class Sounding:
    """One sounding's wind levels, sorted by height."""

    station_id: str
    time: np.datetime64  # nominal time (UTC)
    lat: float
    lon: float
    height_m: np.ndarray  # [L] geopotential height
    u_mps: np.ndarray  # [L]
    v_mps: np.ndarray  # [L]


@dataclass
class SondeCounts:
    """What was read and what was skipped, for the summary a user sees."""

    files_read: int = 0
    files_unreadable: list[str] = field(default_factory=list)
    files_other_stations: int = 0
    soundings_in_month: int = 0
    soundings_used: int = 0
    skipped_off_synoptic_hour: int = 0
    skipped_outside_region: int = 0
    skipped_duplicate: int = 0
    skipped_no_wind: int = 0
    skipped_never_reach_band: int = 0
    malformed_lines: int = 0
    levels_missing_wind: int = 0
    levels_missing_height: int = 0
    heights_from_pressure: int = 0
    stations_used: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)

    def add(self, other: "SondeCounts") -> None:
        """Add another's counts (and lists) to these."""
        for key, value in asdict(other).items():
            setattr(self, key, getattr(self, key) + value)


# ---------------------------------------------------------------------------------------------
# parsing
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Header:
    station_id: str
    year: int
    month: int
    day: int
    hour: int
    lat: float
    lon: float


def _header(line: str) -> _Header | None:
    try:
        return _Header(
            line[1:12].strip(), int(line[13:17]), int(line[18:20]), int(line[21:23]), int(line[24:26]),
            int(line[55:62]) / 1e4, int(line[63:71]) / 1e4,
        )
    except ValueError:
        return None


def _levels(lines: list[str], counts: SondeCounts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(height_m, u_mps, v_mps) of the wind levels with a height, sorted by height."""
    rows = []
    for line in lines:
        if len(line.rstrip("\r\n")) < 51:
            counts.malformed_lines += 1
            continue
        try:
            rows.append((int(line[9:15]), int(line[16:21]), int(line[40:45]), int(line[46:51])))
        except ValueError:
            counts.malformed_lines += 1
    if not rows:
        return np.empty(0), np.empty(0), np.empty(0)
    a = np.array(rows, dtype=np.float64)
    p_pa, gph_m, wdir, wspd = a.T
    p_ok = ~np.isin(p_pa, MISSING) & (p_pa > 0)
    z_ok = ~np.isin(gph_m, MISSING)
    wind_ok = ~np.isin(wdir, MISSING) & ~np.isin(wspd, MISSING) & (wdir >= 0) & (wdir <= 360) & (wspd >= 0)
    counts.levels_missing_wind += int((~wind_ok).sum())
    # heights for wind levels that report only pressure: linear in ln(p) between levels with both
    both = p_ok & z_ok
    need = wind_ok & ~z_ok & p_ok
    height = np.where(z_ok, gph_m, np.nan)
    if need.any() and both.sum() >= 2:
        lnp = -np.log(p_pa[both])
        order = np.argsort(lnp)
        x = -np.log(p_pa[need])
        inside = (x >= lnp[order][0]) & (x <= lnp[order][-1])
        filled = np.interp(x, lnp[order], gph_m[both][order])
        height[np.flatnonzero(need)[inside]] = filled[inside]
        counts.heights_from_pressure += int(inside.sum())
    use = wind_ok & np.isfinite(height)
    counts.levels_missing_height += int((wind_ok & ~use).sum())
    h = height[use]
    u, v = wind_uv(wdir[use], wspd[use] / 10.0)
    order = np.argsort(h, kind="stable")
    return h[order], u[order], v[order]


def parse_station_text(
    lines: Iterable[str],
    years: Iterable[int],
    month: int,
    counts: SondeCounts,
    hours: tuple[int, ...] = SYNOPTIC_HOURS,
) -> Iterator[Sounding]:
    """Soundings of `month` in `years` at `hours` UTC from one station file's lines.

    A sounding's levels are the lines up to the next header (NUMLEV is not trusted), so a
    damaged header or a wrong level count costs that sounding only.
    """
    years = set(int(y) for y in years)
    hdr: _Header | None = None  # the sounding being collected, if it is one we want
    block: list[str] = []
    in_sounding = False  # inside some sounding (wanted or not): its level lines are not orphans
    for line in itertools.chain(lines, ["#"]):  # a final sentinel header flushes the last one
        if not line.startswith("#"):
            if hdr is not None:
                block.append(line)
            elif not in_sounding:
                counts.malformed_lines += 1  # a level line before any header
            continue
        if hdr is not None:
            s = _sounding(hdr, block, counts)
            if s is not None:
                yield s
        hdr, block, in_sounding = None, [], True
        if line == "#":
            continue
        parsed = _header(line)
        if parsed is None:
            counts.malformed_lines += 1
        elif parsed.year in years and parsed.month == month:
            counts.soundings_in_month += 1
            if parsed.hour in hours:
                hdr = parsed
            else:
                counts.skipped_off_synoptic_hour += 1


def _sounding(hdr: _Header, block: list[str], counts: SondeCounts) -> Sounding | None:
    try:
        t = np.datetime64(f"{hdr.year:04d}-{hdr.month:02d}-{hdr.day:02d}T{hdr.hour:02d}:00", "s")
    except ValueError:
        counts.malformed_lines += 1
        return None
    h, u, v = _levels(block, counts)
    if len(h) == 0:
        counts.skipped_no_wind += 1
        return None
    return Sounding(hdr.station_id, t, hdr.lat, hdr.lon, h, u, v)


def station_files(folder: Path) -> list[tuple[str, Path, str | None]]:
    """(station id, file, zip member or None) for every IGRA2 station file in a folder."""
    out = []
    for path in sorted(Path(folder).iterdir()):
        name = path.name
        if name.startswith(".") or not path.is_file():
            continue
        if name.endswith("-data.txt"):
            out.append((name[: -len("-data.txt")], path, None))
        elif name.endswith(".zip"):
            try:
                with zipfile.ZipFile(path) as zf:
                    members = [m for m in zf.namelist() if m.endswith("-data.txt")]
            except (zipfile.BadZipFile, OSError):
                out.append(("", path, ""))  # unreadable: reported by read_soundings
                continue
            out.extend((Path(m).name[: -len("-data.txt")], path, m) for m in members)
    return out


@contextlib.contextmanager
def _open_text(path: Path, member: str | None) -> Iterator[TextIO]:
    """The station file's text, from disk or from inside a zip (stray bytes become '?')."""
    if member is None:
        with open(path, encoding="ascii", errors="replace") as fh:
            yield fh
        return
    with zipfile.ZipFile(path) as zf, zf.open(member) as raw:
        yield io.TextIOWrapper(raw, encoding="ascii", errors="replace")


def read_soundings(
    folder: Path | str,
    stations: list[Station],
    inside: Callable[[float, float], bool],
    years: Iterable[int],
    month: int,
    counts: SondeCounts | None = None,
) -> tuple[list[Sounding], SondeCounts]:
    """Every 00Z/12Z sounding of `month` in `years` from the listed stations found in `folder`.

    `inside(lat, lon)` says whether a sounding's own position lies in the region.
    """
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise SondeDataError(f"sondes {folder}: no such folder", param="sondes")
    counts = counts or SondeCounts()
    wanted = {s.id for s in stations}
    years = sorted(set(int(y) for y in years))
    seen: set[tuple[str, np.datetime64]] = set()
    out: list[Sounding] = []
    for sid, path, member in station_files(folder):
        if member == "":
            counts.files_unreadable.append(path.name)
            continue
        if sid not in wanted:
            counts.files_other_stations += 1
            continue
        mine = SondeCounts()  # a file that breaks half-way counts nothing but itself
        try:
            with _open_text(path, member) as fh:
                found = list(parse_station_text(fh, years, month, mine))
        except (OSError, zipfile.BadZipFile, EOFError, zlib.error) as err:  # zlib: a damaged deflate stream
            why = "damaged compressed data" if isinstance(err, zlib.error) else type(err).__name__
            counts.files_unreadable.append(f"{path.name} ({why})")
            continue
        counts.add(mine)
        counts.files_read += 1
        for s in found:
            key = (sid, s.time)
            if key in seen:
                counts.skipped_duplicate += 1
            elif not inside(s.lat, s.lon):
                counts.skipped_outside_region += 1
            else:
                seen.add(key)
                out.append(s)
    out.sort(key=lambda s: (s.time, s.station_id))
    return out, counts


# ---------------------------------------------------------------------------------------------
# download (NOAA's IGRA2 archive, or any server laid out like it)
# ---------------------------------------------------------------------------------------------
Progress = Callable[[str, int, int | None], None]  # (station id, bytes so far, total or None)


def _valid_zip(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as zf:
            return any(m.endswith("-data.txt") for m in zf.namelist()) and zf.testzip() is None
    except (zipfile.BadZipFile, OSError, EOFError, zlib.error):
        return False


def download_station_files(
    station_ids: Iterable[str],
    dest: Path | str,
    base_url: str = IGRA2_POR_URL,
    *,
    retries: int = 5,
    retry_wait_s: float = 5.0,
    timeout_s: float = 60.0,
    progress: Progress | None = None,
    log: Callable[[str], None] | None = None,
) -> tuple[list[Path], list[str]]:
    """Fetch ``<ID>-data.txt.zip`` for each station into `dest`; (files, ids the archive lacks).

    A file already in `dest` that unzips is kept. Bytes arrive in ``.<name>.part`` and the
    transfer resumes from there (HTTP Range) after a dropped connection, a 5xx reply or an
    interrupted run; the file takes its final name only once it is a complete zip.
    """
    import requests

    check_url(base_url, "igra2_url", SondeDataError, param="igra2_url")
    dest = Path(dest).expanduser()
    dest.mkdir(parents=True, exist_ok=True)
    say = log or (lambda msg: None)
    files, missing = [], []
    with requests.Session() as session:
        for sid in station_ids:
            final = dest / f"{sid}-data.txt.zip"
            if final.is_file() and _valid_zip(final):
                files.append(final)
                continue
            url = f"{base_url.rstrip('/')}/{final.name}"
            part = dest / f".{final.name}.part"
            for attempt in range(1, retries + 2):
                try:
                    done = _transfer(session, url, part, sid, timeout_s, progress)
                except _Missing:
                    missing.append(sid)
                    break
                except (requests.ConnectionError, requests.Timeout, requests.exceptions.ChunkedEncodingError, _Transient) as err:
                    if attempt > retries:
                        raise SondeDataError(
                            f"download {url}: failed after {attempt} tries ({_reason(err)}); "
                            "run again to resume (bytes so far are kept)"
                        , param="download") from None
                    say(f"{sid}: {_reason(err)}; retry {attempt}/{retries} in {retry_wait_s * attempt:g} s")
                    time.sleep(retry_wait_s * attempt)
                    continue
                if done and _valid_zip(part):
                    os.replace(part, final)
                    files.append(final)
                    break
                part.unlink(missing_ok=True)  # complete but not a zip: start over
                if attempt > retries:
                    raise SondeDataError(f"download {url}: the archive sent something that is not a zip of an IGRA2 station file", param="download")
                say(f"{sid}: download was not a valid zip; retry {attempt}/{retries}")
    return files, missing


class _Missing(Exception):
    pass


class _Transient(Exception):
    pass


def _reason(err: Exception) -> str:
    return str(err) if isinstance(err, _Transient) else type(err).__name__


def _transfer(session, url: str, part: Path, sid: str, timeout_s: float, progress: Progress | None) -> bool:
    """Append the rest of `url` to `part`; True when the server says the file is complete."""
    have = part.stat().st_size if part.exists() else 0
    headers = {"Range": f"bytes={have}-"} if have else {}
    with session.get(url, headers=headers, stream=True, timeout=timeout_s) as r:
        if r.status_code == 404:
            raise _Missing()
        if r.status_code == 416 and have:  # nothing left to send: what we have is all of it
            return True
        if r.status_code >= 500 or r.status_code == 429:
            raise _Transient(f"HTTP {r.status_code}")
        if r.status_code not in (200, 206):
            raise SondeDataError(f"download {url}: HTTP {r.status_code} {r.reason}", param="download")
        if r.status_code == 200:
            have = 0  # the server ignored the range: start over
        length = r.headers.get("Content-Length")
        total = have + int(length) if length is not None and length.isdigit() else None
        with open(part, "ab" if have else "wb") as fh:
            got = have
            for chunk in r.iter_content(chunk_size=1 << 16):
                fh.write(chunk)
                got += len(chunk)
                if progress:
                    progress(sid, got, total)
        if total is not None and got < total:
            raise _Transient(f"connection closed at {got} of {total} bytes")
    return True
