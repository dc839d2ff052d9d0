"""Region outlines from a profile: [lat, lon] vertex lists and GeoJSON files, checked, as shapely.

Everything here works in geographic degrees with shapely's (x, y) = (lon, lat) order, the order
GeoJSON uses; a profile's `region.polygon` lists [lat, lon] pairs and is swapped on the way in.
Errors are ValueErrors whose message says what is wrong and what is allowed; the profile turns
them into its one-line refusal.

Bounds, checked before anything large is built: `MAX_VERTICES` over every geometry of a profile
together (outline and no-fly zones, lists and files alike) and `MAX_GEOJSON_BYTES` per file (its
size is checked before it is read). A GeoJSON file is read once, into a *record*: its polygons as
canonical GeoJSON text and that text's sha256. The profile keeps the record, so a run folder holds
the geometry it flew and never needs the file again (`rlhab.profile.sections.Region`).

Longitudes are normalised once, on input, to within 180 degrees of the region's centre (the
frame's own window): -108 and 252 are the same meridian, and a polygon may mix the two forms.
"""

from __future__ import annotations

import hashlib
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import shapely

from rlhab.geometry.frame import latlon_to_xy

MAX_VERTICES = 100_000  # every geometry of a profile together: outline and no-fly zones, lists and files
MAX_GEOJSON_BYTES = 16 * 2**20  # one GeoJSON file (checked before it is read)
_SHAPES = ("Polygon", "MultiPolygon")


def near_lon(lon: np.ndarray, lon0: float | None) -> np.ndarray:
    """Longitudes moved by whole turns into [lon0 - 180, lon0 + 180), the frame's window; those
    already there are returned bit for bit (lon0 None: unchanged)."""
    lon = np.array(lon, dtype=np.float64)
    if lon0 is None:
        return lon
    for _ in range(2):  # lon and lon0 both lie in [-180, 360]: at most two turns apart
        lon = np.where(lon - lon0 >= 180.0, lon - 360.0, lon)
        lon = np.where(lon - lon0 < -180.0, lon + 360.0, lon)
    return lon


def ring_lonlat(vertices: Sequence[Sequence[float]], lon0: float | None = None) -> np.ndarray:
    """(V, 2) [lon, lat] of a ring given as [lat, lon] pairs; a repeated first vertex is dropped."""
    if len(vertices) > MAX_VERTICES:
        raise ValueError(f"has {len(vertices):,} vertices (at most {MAX_VERTICES:,} in all the region's geometry)")
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError("must be a list of [lat, lon] vertices")
    if len(v) > 1 and np.array_equal(v[0], v[-1]):
        v = v[:-1]
    if len(v) < 3 or len(np.unique(v, axis=0)) < 3:
        raise ValueError(f"has {len(np.unique(v, axis=0))} distinct vertices, a polygon needs at least 3")
    if not np.all(np.isfinite(v)) or np.any(np.abs(v[:, 0]) > 90.0) or np.any((v[:, 1] < -180.0) | (v[:, 1] > 360.0)):
        raise ValueError("vertices must be [lat, lon] with -90 <= lat <= 90 and -180 <= lon <= 360 (degrees)")
    return np.stack([near_lon(v[:, 1], lon0), v[:, 0]], axis=-1)


def checked(geom, what: str = "polygon"):
    """`geom` if it is a valid polygon or multipolygon of positive area, else a ValueError saying why."""
    if geom.geom_type not in _SHAPES:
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


def polygon_from_latlon(vertices: Sequence[Sequence[float]], lon0: float | None = None):
    """A shapely Polygon in (lon, lat) degrees from [lat, lon] vertices, checked."""
    return checked(shapely.Polygon(ring_lonlat(vertices, lon0)))


# ---- GeoJSON: bounded reading into a record, and the record back into shapely ---------------------
def _bad(why: str) -> ValueError:
    return ValueError(f"is not valid GeoJSON ({why})")


def _geometries(raw: Any) -> list[dict]:
    """The Polygon/MultiPolygon objects of a geometry, a Feature, a FeatureCollection or a
    GeometryCollection, without recursion (collections inside collections are refused)."""
    if not isinstance(raw, dict) or "type" not in raw:
        raise _bad("expected an object with a type")
    kind = raw["type"]
    if kind in ("FeatureCollection", "GeometryCollection"):
        items = raw.get("features" if kind == "FeatureCollection" else "geometries") or []
        if not isinstance(items, list) or not items:
            raise ValueError(f"is a {kind} without {'features' if kind == 'FeatureCollection' else 'geometries'}")
        items = [i.get("geometry") if isinstance(i, dict) and i.get("type") == "Feature" else i for i in items]
    elif kind == "Feature":
        items = [raw.get("geometry")]
    else:
        items = [raw]
    for item in items:
        what = item.get("type") if isinstance(item, dict) else type(item).__name__
        if what not in _SHAPES:
            raise ValueError(f"holds a {str(what)[:40]}, expected a Polygon or MultiPolygon")
    return items


def _rings(kind: str, coords: Any, budget: int) -> list[list[np.ndarray]]:
    """[[exterior, *holes] per polygon] as (V, 2) [lon, lat] arrays, counting vertices against `budget`."""
    polys = coords if kind == "MultiPolygon" else [coords]
    if not isinstance(polys, list) or not all(isinstance(p, list) and p and all(isinstance(r, list) for r in p) for p in polys):
        raise _bad(f"its {kind} coordinates must be lists of rings of [lon, lat] positions")
    n = sum(len(r) for p in polys for r in p)
    if n > budget:
        raise ValueError(f"has more than {MAX_VERTICES:,} vertices (at most {MAX_VERTICES:,} in all the region's geometry)")
    out = []
    for p in polys:
        rings = []
        for r in p:
            try:
                a = np.asarray(r)
            except (ValueError, TypeError, RecursionError):
                a = None
            if a is None or a.dtype.kind not in "iuf" or a.ndim != 2 or a.shape[1] not in (2, 3) or len(a) < 3:
                raise _bad(f"its {kind} rings must each be a list of 4 or more [lon, lat] positions")
            a = a[:, :2].astype(np.float64)
            if not np.all(np.isfinite(a)) or np.any(np.abs(a[:, 1]) > 90.0) or np.any((a[:, 0] < -180.0) | (a[:, 0] > 360.0)):
                raise _bad("coordinates must be [lon, lat] with -180 <= lon <= 360 and -90 <= lat <= 90")
            rings.append(a)
        out.append(rings)
    return out


def canonical_geojson(raw: Any, budget: int = MAX_VERTICES) -> str:
    """The polygons of a parsed GeoJSON object as compact canonical text: one geometry as it is,
    several (a collection's) as a GeometryCollection; the numbers as read (repr round-trips)."""
    parts = []
    for g in _geometries(raw):
        polys = _rings(g["type"], g.get("coordinates"), budget)
        budget -= sum(len(r) for p in polys for r in p)
        coords = [[r.tolist() for r in p] for p in polys]
        parts.append({"type": g["type"], "coordinates": coords if g["type"] == "MultiPolygon" else coords[0]})
    body = parts[0] if len(parts) == 1 else {"type": "GeometryCollection", "geometries": parts}
    return json.dumps(body, separators=(",", ":"))


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@lru_cache(maxsize=8)
def _read_record(path: str, mtime_ns: int, size: int) -> tuple[str, str]:
    if size > MAX_GEOJSON_BYTES:
        raise ValueError(f"is {size:,} bytes; a GeoJSON file may have at most {MAX_GEOJSON_BYTES:,}")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read(MAX_GEOJSON_BYTES + 1)
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"cannot be read ({err.__class__.__name__})") from None
    if len(text) > MAX_GEOJSON_BYTES:
        raise ValueError(f"has more than {MAX_GEOJSON_BYTES:,} bytes (at most that for a GeoJSON file)")
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as err:
        raise _bad(f"not JSON: {err.msg} at line {err.lineno}") from None
    except RecursionError:
        raise _bad("nested too deeply; a GeoJSON polygon nests 4 levels of lists") from None
    del text
    body = canonical_geojson(raw)
    return body, sha256_text(body)


def geojson_record(path: str) -> dict[str, str]:
    """{path, sha256, geometry}: a GeoJSON file's polygons as canonical text, bounded and checked
    for form (validity and normalisation come with the region's centre: `recorded_geometry`)."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise ValueError("no such file (expected a GeoJSON Polygon or MultiPolygon; relative paths are taken from the working directory)")
    st = p.stat()
    body, digest = _read_record(str(p.resolve()), st.st_mtime_ns, st.st_size)
    return {"path": path, "sha256": digest, "geometry": body}


@lru_cache(maxsize=8)
def recorded_geometry(text: str, lon0: float | None = None, what: str = "GeoJSON polygon"):
    """The (multi)polygon of a record's canonical text in (lon, lat) degrees, longitudes within
    180 degrees of lon0, checked (several geometries are united, as a FeatureCollection's are)."""
    try:
        raw = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise _bad("the recorded geometry is not JSON") from None
    def near(ring: np.ndarray) -> np.ndarray:
        return np.stack([near_lon(ring[:, 0], lon0), ring[:, 1]], axis=-1)

    shapes = []
    for g in _geometries(raw):
        try:
            polys = [shapely.Polygon(near(p[0]), [near(h) for h in p[1:]]) for p in _rings(g["type"], g.get("coordinates"), MAX_VERTICES)]
            shapes.append(shapely.MultiPolygon(polys) if g["type"] == "MultiPolygon" else polys[0])
        except (ValueError, shapely.errors.GEOSException) as err:
            if str(err).startswith(("is ", "has ")):
                raise
            raise _bad(f"its {g['type']} coordinates cannot be read: a ring needs 4 or more positions, closed") from None
    return checked(shapes[0] if len(shapes) == 1 else shapely.union_all(shapes), what)


def read_geojson(path: str, lon0: float | None = None):
    """The Polygon or MultiPolygon (holes allowed) in a GeoJSON file, in (lon, lat) degrees."""
    return recorded_geometry(geojson_record(path)["geometry"], lon0)


# ---- a profile's region section ---------------------------------------------------------------------
def no_fly_lonlat(no_fly, lon0: float | None = None, record: dict | None = None):
    """The no-fly zones as one (multi)polygon in (lon, lat) degrees, or None when there are none;
    a path's zones come from its `record` when there is one (the file is not read again)."""
    if no_fly is None:
        return None
    if isinstance(no_fly, str):
        return recorded_geometry(record["geometry"], lon0) if record else read_geojson(no_fly, lon0)
    zones, total = [], 0
    for k, ring in enumerate(no_fly):
        total += len(ring)
        if total > MAX_VERTICES:
            raise ValueError(f"zones 0-{k}: more than {MAX_VERTICES:,} vertices (at most {MAX_VERTICES:,} in all the region's geometry)")
        try:
            zones.append(polygon_from_latlon(ring, lon0))
        except ValueError as err:
            raise ValueError(f"zone {k}: {err}") from None
    return shapely.union_all(zones) if zones else None


def _record(section, key: str) -> dict | None:
    rec = getattr(section, f"{key}_file", None)
    return rec.model_dump() if hasattr(rec, "model_dump") else rec


@lru_cache(maxsize=16)
def outline_lonlat(section):
    """The coverage polygon of a profile's region section (shape: polygon) in (lon, lat) degrees;
    parsed once per (frozen, hashable) section: the profile's checks, its wind bounds and
    `rlhab.regions.build_region` share it."""
    lon0 = float(section.center_lon)
    if section.polygon is not None:
        return polygon_from_latlon(section.polygon, lon0)
    rec = _record(section, "geojson")
    return recorded_geometry(rec["geometry"], lon0) if rec else read_geojson(section.geojson, lon0)


@lru_cache(maxsize=16)
def section_no_fly(section):
    """The no-fly zones of a region section in (lon, lat) degrees (None without zones); parsed
    once per section, as `outline_lonlat`."""
    return no_fly_lonlat(section.no_fly, float(section.center_lon), _record(section, "no_fly"))


def vertex_count(geom) -> int:
    return 0 if geom is None else int(shapely.get_num_coordinates(geom))


def max_extent_km(geom, lat0: float, lon0: float) -> float:
    """The largest distance of a vertex from the frame centre, in frame km (a size check)."""
    c = shapely.get_coordinates(geom)
    x, y = latlon_to_xy(c[:, 1], c[:, 0], lat0, lon0)
    return float(math.sqrt(float(np.max(x * x + y * y))))
