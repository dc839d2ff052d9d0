"""Voronoi cells clipped to a polygon (shapely), their centroids, and Lloyd's relaxation, batched.

The domain is any shapely Polygon or MultiPolygon in the region frame (km), holes allowed (the
coverage polygon minus its no-fly zones). Each configuration's cells come from GEOS
(`shapely.voronoi_polygons(..., ordered=True)`, so cell i belongs to generator i) and are
intersected with the domain; every call is one vectorised shapely call over the whole batch.

A Lloyd step moves a generator to its clipped cell's centroid. In a non-convex domain that
centroid can fall outside (a cell wrapping round a corner or a hole); the generator then goes to
the nearest point of the domain instead, taken a hair (`INSET_KM`) inside so that it is strictly
inside. That choice never raises Lloyd's energy sum_i int_{cell_i} |x - p_i|^2: for a fixed cell
the energy at q is the energy at the centroid c plus area * |q - c|^2, and the nearest allowed q
is no farther from c than the generator already was.
"""

from __future__ import annotations

import numpy as np
import shapely

INSET_KM = 1e-4  # projected points land this far inside the domain (10 cm: far above rounding, far below anything that matters)


def as_domain(region):
    """A shapely (Multi)Polygon from a shapely geometry or a (V, 2) array of x, y vertices in km."""
    if isinstance(region, shapely.Geometry):
        geom = region
    else:
        v = np.asarray(region, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"a polygon region must be a shapely Polygon or a (V, 2) array of at least 3 finite vertices, got shape {v.shape}")
        geom = shapely.Polygon(v)
    if geom.geom_type not in ("Polygon", "MultiPolygon") or not shapely.is_valid(geom) or not geom.area > 0:
        raise ValueError(f"a polygon region must be a valid Polygon or MultiPolygon with area ({shapely.is_valid_reason(geom)})")
    return geom


class Domain:
    """A polygon prepared for batched Lloyd: the shape, a slightly inset copy and its scale."""

    def __init__(self, geom):
        self.geom = as_domain(geom)
        shapely.prepare(self.geom)
        inner = self.geom.buffer(-INSET_KM)
        self.inner = inner if inner.area > 0 else self.geom
        shapely.prepare(self.inner)
        minx, miny, maxx, maxy = self.geom.bounds
        self.scale_km = max(maxx - minx, maxy - miny)

    def project(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points moved to the nearest point inside (strictly) where they are not already inside."""
        x, y = np.array(x, dtype=np.float64), np.array(y, dtype=np.float64)
        out = ~shapely.intersects_xy(self.inner, x, y)
        if np.any(out):
            lines = shapely.shortest_line(shapely.points(x[out], y[out]), self.inner)
            end = shapely.get_coordinates(shapely.get_point(lines, 1))
            x[out], y[out] = end[:, 0], end[:, 1]
        return x, y


def _separate(p: np.ndarray, scale_km: float) -> np.ndarray:
    """Coincident generators have no bisector: later duplicates are nudged by 1e-6 of the domain's size."""
    n = p.shape[-2]
    if n < 2:
        return p
    d = np.hypot(p[..., :, None, 0] - p[..., None, :, 0], p[..., :, None, 1] - p[..., None, :, 1])
    dup = np.any((d < 1e-9 * scale_km) & np.tril(np.ones((n, n), dtype=bool), k=-1), axis=-1)
    if not np.any(dup):
        return p
    ang = np.arange(n) * 2.399963229728653  # golden angle: a distinct direction for every index
    nudge = 1e-6 * scale_km * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    return p + np.where(dup[..., None], nudge, 0.0)


def clipped_polygon_cells(points_km: np.ndarray, domain) -> np.ndarray:
    """[B, N] shapely geometries: each generator's Voronoi cell intersected with the domain (maybe empty).

    `points_km` is [B, N, 2] (or [N, 2]) of distinct generators.
    """
    dom = domain if isinstance(domain, Domain) else Domain(domain)
    p = np.asarray(points_km, dtype=np.float64)
    single = p.ndim == 2
    b = p[None] if single else p
    B, N, _ = b.shape
    if N == 1:
        cells = np.full((B, 1), dom.geom, dtype=object)
    else:
        diagrams = shapely.voronoi_polygons(shapely.multipoints(b), extend_to=dom.geom, ordered=True)
        parts, index = shapely.get_parts(diagrams, return_index=True)
        if len(parts) != B * N or np.any(np.bincount(index, minlength=B) != N):
            raise ValueError("Voronoi diagram lost a generator (coincident points?)")
        cells = shapely.intersection(parts, dom.geom).reshape(B, N)
    return cells[0] if single else cells


def polygon_centroids(points_km: np.ndarray, domain) -> tuple[np.ndarray, np.ndarray]:
    """(area_km2 [B, N], centroid_km [B, N, 2]) of the clipped cells; centroid NaN for an empty cell."""
    cells = clipped_polygon_cells(points_km, domain)
    area = shapely.area(cells)
    c = shapely.centroid(cells)
    centroid = np.stack([shapely.get_x(c), shapely.get_y(c)], axis=-1)
    return area, np.where(area[..., None] > 0, centroid, np.nan)


def polygon_lloyd(points_km: np.ndarray, domain, iterations: int) -> np.ndarray:
    """Lloyd's relaxation in a polygon: (N, 2) or (B, N, 2) in, the same shape out, every point inside."""
    dom = domain if isinstance(domain, Domain) else Domain(domain)
    shape = np.shape(points_km)
    if len(shape) < 2 or shape[-1] != 2 or not np.all(np.isfinite(points_km)):
        raise ValueError(f"points_km must be finite with shape (N, 2) or (B, N, 2), got {shape}")
    p = np.array(points_km, dtype=np.float64).reshape(-1, shape[-2], 2)
    p = _separate(p, dom.scale_km)
    x, y = dom.project(p[..., 0], p[..., 1])
    p = np.stack([x, y], axis=-1)
    for _ in range(int(iterations)):
        _, centroid = polygon_centroids(p, dom)
        c = np.where(np.isfinite(centroid), centroid, p)
        cx, cy = dom.project(c[..., 0], c[..., 1])
        p = _separate(np.stack([cx, cy], axis=-1), dom.scale_km)
    return p.reshape(shape)


def polygon_cell_outlines(points_km: np.ndarray, domain) -> list[list[np.ndarray]]:
    """Per generator, the (K, 2) exterior ring of every part of its clipped cell: for plots."""
    dom = domain if isinstance(domain, Domain) else Domain(domain)
    p = _separate(np.asarray(points_km, dtype=np.float64), dom.scale_km)
    out = []
    for cell in clipped_polygon_cells(p, dom):
        polys = [g for g in shapely.get_parts(cell) if g.geom_type == "Polygon" and not g.is_empty]
        out.append([np.asarray(g.exterior.coords) for g in polys])
    return out
