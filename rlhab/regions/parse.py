"""Region outlines from a profile: [lat, lon] vertex lists and GeoJSON files, checked, as shapely.

Everything here works in geographic degrees with shapely's (x, y) = (lon, lat) order, the order
GeoJSON uses; a profile's `region.polygon` lists [lat, lon] pairs and is swapped on the way in.
Errors are ValueErrors whose message says what is wrong and what is allowed; the profile turns
them into its one-line refusal.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import shapely
from shapely.geometry import shape as geojson_shape

from rlhab.geometry.frame import latlon_to_xy

MAX_VERTICES = 100_000


def ring_lonlat(vertices: Sequence[Sequence[float]]) -> np.ndarray:
    """(V, 2) [lon, lat] of a ring given as [lat, lon] pairs; a repeated first vertex is dropped."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError("must be a list of [lat, lon] vertices")
    if len(v) > 1 and np.array_equal(v[0], v[-1]):
        v = v[:-1]
    if len(v) < 3 or len(np.unique(v, axis=0)) < 3:
        raise ValueError(f"has {len(np.unique(v, axis=0))} distinct vertices, a polygon needs at least 3")
    if len(v) > MAX_VERTICES:
        raise ValueError(f"has {len(v)} vertices (at most {MAX_VERTICES})")
    if not np.all(np.isfinite(v)) or np.any(np.abs(v[:, 0]) > 90.0) or np.any((v[:, 1] < -180.0) | (v[:, 1] > 360.0)):
        raise ValueError("vertices must be [lat, lon] with -90 <= lat <= 90 and -180 <= lon <= 360 (degrees)")
    return v[:, ::-1].copy()


def checked(geom, what: str = "polygon"):
    """`geom` if it is a valid polygon or multipolygon of positive area, else a ValueError saying why."""
    if geom.geom_type not in ("Polygon", "MultiPolygon"):
        raise ValueError(f"is a {geom.geom_type}, expected a Polygon or MultiPolygon")
    if not shapely.is_valid(geom):
        reason = shapely.is_valid_reason(geom)
        kind, _, where = reason.partition("[")
        lonlat = where.rstrip("]").split()
        near = f" near lat {float(lonlat[1]):.4f}, lon {float(lonlat[0]):.4f}" if len(lonlat) == 2 else ""
        text = "self-intersecting" if "intersection" in kind.lower() else kind.strip().lower()
        raise ValueError(f"is not a valid {what}: {text}{near} (edges may only meet at shared vertices)")
    if not geom.area > 0:
        raise ValueError(f"{what} has no area")
    return geom


def polygon_from_latlon(vertices: Sequence[Sequence[float]]):
    """A shapely Polygon in (lon, lat) degrees from [lat, lon] vertices, checked."""
    return checked(shapely.Polygon(ring_lonlat(vertices)))


@lru_cache(maxsize=32)
def _read_geojson(path: str, mtime_ns: int):
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"cannot be read ({err.__class__.__name__})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"is not valid GeoJSON (not JSON: {err.msg} at line {err.lineno})") from None
    return checked(_polygons(raw), "GeoJSON polygon")


def _polygons(raw: Any):
    """The (multi)polygon of a GeoJSON object: a geometry, a Feature or a FeatureCollection of them."""
    if not isinstance(raw, dict) or "type" not in raw:
        raise ValueError("is not valid GeoJSON (expected an object with a type)")
    kind = raw["type"]
    if kind == "FeatureCollection":
        parts = [_polygons(f) for f in raw.get("features") or []]
        if not parts:
            raise ValueError("is a FeatureCollection without features")
        return shapely.union_all(parts)
    if kind == "Feature":
        return _polygons(raw.get("geometry"))
    if kind not in ("Polygon", "MultiPolygon"):
        raise ValueError(f"holds a {kind}, expected a Polygon or MultiPolygon")
    try:
        geom = geojson_shape(raw)
    except (ValueError, TypeError, AttributeError, IndexError, shapely.errors.GEOSException):
        raise ValueError(f"is not valid GeoJSON (its {kind} coordinates cannot be read)") from None
    coords = shapely.get_coordinates(geom)
    if not np.all(np.isfinite(coords)) or np.any(np.abs(coords[:, 1]) > 90.0):
        raise ValueError("is not valid GeoJSON (coordinates must be [lon, lat] with -90 <= lat <= 90)")
    return geom


def read_geojson(path: str):
    """The Polygon or MultiPolygon (holes allowed) in a GeoJSON file, in (lon, lat) degrees."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise ValueError("no such file (expected a GeoJSON Polygon or MultiPolygon; relative paths are taken from the working directory)")
    return _read_geojson(str(p.resolve()), p.stat().st_mtime_ns)


def no_fly_lonlat(no_fly):
    """The no-fly zones as one (multi)polygon in (lon, lat) degrees, or None when there are none."""
    if no_fly is None:
        return None
    if isinstance(no_fly, str):
        return read_geojson(no_fly)
    zones = []
    for k, ring in enumerate(no_fly):
        try:
            zones.append(polygon_from_latlon(ring))
        except ValueError as err:
            raise ValueError(f"zone {k}: {err}") from None
    return shapely.union_all(zones) if zones else None


def outline_lonlat(section):
    """The coverage polygon of a profile's region section (shape: polygon) in (lon, lat) degrees."""
    return polygon_from_latlon(section.polygon) if section.polygon is not None else read_geojson(section.geojson)


def max_extent_km(geom, lat0: float, lon0: float) -> float:
    """The largest distance of a vertex from the frame centre, in frame km (a size check)."""
    c = shapely.get_coordinates(geom)
    x, y = latlon_to_xy(c[:, 1], c[:, 0], lat0, lon0)
    return float(math.sqrt(float(np.max(x * x + y * y))))
