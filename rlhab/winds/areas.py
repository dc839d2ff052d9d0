"""Named fetch areas: the lat/lon box that ERA5 is fetched for and truth winds are gridded on.

The table is data (`regions.json` beside this module); a user extends or overrides it with
``$RLHAB_HOME/regions.json`` in the same schema::

    {"my-box": {"title": "...", "area": [N, W, S, E], "center": [lat, lon],
                "stations": "stations.csv"}}

``stations`` (optional) names an IGRA2 station list: a file bundled with rlhab, or a path
(relative paths in the user's file are taken from RLHAB_HOME). A region's box must hold the
coverage circle plus the drift margin of an episode (balloons drift > 1,000 km in 48 h), so
`sw-us` spans 25-45 N, 125-95 W around the bundled profiles' centre (35.0 N, 106.6 W).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from rlhab.errors import RlhabError
from rlhab.winds.inputs import echo

USER_REGIONS_FILE = "regions.json"


class RegionError(RlhabError):
    """An unknown region name, or a region table entry that is not valid."""


@dataclass(frozen=True)
class DataRegion:
    """A lat/lon box in degrees (west/east in [-180, 180), west < east: no date-line boxes)."""

    name: str
    title: str
    north: float
    west: float
    south: float
    east: float
    center_lat: float
    center_lon: float
    stations: str | None = None  # an IGRA2 station list: bundled file name or a path
    base_dir: Path | None = None  # where a relative `stations` path is taken from (user table)

    @property
    def area(self) -> tuple[float, float, float, float]:
        """[N, W, S, E], the order the Climate Data Store wants."""
        return (self.north, self.west, self.south, self.east)

    def contains(self, lat, lon) -> np.ndarray:
        """Whether points lie in the box (longitudes in any convention); broadcasts."""
        lon = (np.asarray(lon, dtype=np.float64) + 180.0) % 360.0 - 180.0
        lat = np.asarray(lat, dtype=np.float64)
        return (lat >= self.south) & (lat <= self.north) & (lon >= self.west) & (lon <= self.east)


def check_area(area, what: str, param: str | None = None) -> tuple[float, float, float, float]:
    """Validate [N, W, S, E] and return it as floats with longitudes in [-180, 180) (`param`: the
    argument that gave it, which errors name)."""
    try:
        n, w, s, e = (float(x) for x in area)
    except (TypeError, ValueError):
        raise RegionError(f"{what}: area {echo(area)} is not allowed: expected four numbers N,W,S,E (degrees)", param=param) from None
    if not (-180.0 <= w <= 360.0 and -180.0 <= e <= 360.0):  # past 360 is a typo, never wrapped into a huge box
        raise RegionError(f"{what}: area {echo(area)} is not allowed: longitudes W and E must lie in [-180, 360]", param=param)
    w = (w + 180.0) % 360.0 - 180.0
    e = (e + 180.0) % 360.0 - 180.0 if e != 180.0 else 180.0
    if not (-90.0 <= s < n <= 90.0):
        raise RegionError(f"{what}: area {echo(area)} is not allowed: need -90 <= S < N <= 90", param=param)
    if not w < e:
        raise RegionError(
            f"{what}: area {echo(area)} is not allowed: need W < E once both are read in [-180, 180] "
            f"(here W {w:g}, E {e:g}; boxes across the date line are not supported)",
            param=param,
        )
    return n, w, s, e


def _parse(name: str, entry: Any, source: str, base_dir: Path | None) -> DataRegion:
    where = f"region {name!r} in {source}"
    if not isinstance(entry, dict):
        raise RegionError(f"{where}: expected a mapping with title, area, center")
    unknown = set(entry) - {"title", "area", "center", "stations", "why"}
    if unknown:
        raise RegionError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} (allowed: title, area, center, stations, why)")
    if "area" not in entry:
        raise RegionError(f"{where}: area [N, W, S, E] is required")
    n, w, s, e = check_area(entry["area"], where)
    center = entry.get("center", [(n + s) / 2, (w + e) / 2])
    try:
        clat, clon = (float(x) for x in center)
    except (TypeError, ValueError):
        raise RegionError(f"{where}: center {center!r} is not allowed: expected [lat, lon]") from None
    stations = entry.get("stations")
    if stations is not None and not isinstance(stations, str):
        raise RegionError(f"{where}: stations must be a file name, got {stations!r}")
    return DataRegion(name, str(entry.get("title", name)), n, w, s, e, clat, clon, stations, base_dir)


def _read_table(text: str, source: str, base_dir: Path | None) -> dict[str, DataRegion]:
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as err:
        raise RegionError(f"region table {source}: not valid JSON ({err.msg} at line {err.lineno})", param="region") from None
    if not isinstance(raw, dict):
        raise RegionError(f"region table {source}: expected an object of name -> region", param="region")
    return {name: _parse(name, entry, source, base_dir) for name, entry in raw.items()}


def regions(home: Path | None = None) -> dict[str, DataRegion]:
    """The bundled table, overlaid with ``<home>/regions.json`` when it exists."""
    table = _read_table(resources.files("rlhab.winds").joinpath("regions.json").read_text(encoding="utf-8"), "rlhab/winds/regions.json", None)
    if home is not None:
        user = Path(home) / USER_REGIONS_FILE
        if user.is_file():
            table.update(_read_table(user.read_text(encoding="utf-8"), str(user), Path(home)))
    return table


def get_region(name: str, home: Path | None = None) -> DataRegion:
    """A region by name, or a RegionError listing the known ones."""
    table = regions(home)
    if name not in table:
        raise RegionError(f"region {name!r}: unknown (known: {', '.join(sorted(table))}; add one in $RLHAB_HOME/{USER_REGIONS_FILE})", param="region")
    return table[name]
