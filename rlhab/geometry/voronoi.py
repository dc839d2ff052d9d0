"""Voronoi cells clipped exactly to a disc, their centroids, and Lloyd's relaxation, batched.

The disc has radius R and is centred at the origin (the region frame). Cell i of generators p is
the intersection of the half-planes ``x . n_ij <= b_ij`` (n_ij = p_j - p_i, b_ij = (|p_j|^2 -
|p_i|^2) / 2) with the disc. Its area and first moments come from Green's theorem as a sum of
"fans" from the origin over the cell's boundary, which is exact for polygon-with-arcs regions:

    straight piece a -> b (on a bisector):  area (a x b) / 2,      moment (a + b) / 3 * area
    arc phi1 -> phi2 (on the circle):       area R^2 (phi2 - phi1) / 2,
                                            moment R^3 / 3 (sin phi2 - sin phi1, cos phi1 - cos phi2)

Straight pieces: each bisector line is clipped, as a 1-d parameter interval, by the cell's other
half-planes and by the disc. Arc pieces: the circle is cut at every point where a bisector
crosses it; an elementary arc belongs to the cell when its midpoint satisfies every half-plane.
Everything is array code over a leading batch axis, so Lloyd runs for many episodes at once and
each episode's numbers do not depend on what else is in the batch.
"""

from __future__ import annotations

import numpy as np

from rlhab.geometry.polygon_cells import polygon_lloyd

_TWO_PI = 2.0 * np.pi


def _prepare(points_km: np.ndarray, radius_km: float) -> np.ndarray:
    """Generators as float64 [B, N, 2], projected into the disc and pulled apart where they coincide.

    A generator outside the circle is moved radially onto it (so every balloon keeps a non-empty
    cell); coincident generators have no bisector, so later duplicates are nudged by 1e-6 R in
    an index-dependent direction (deterministic, and far below any distance that matters).
    """
    p = np.array(points_km, dtype=np.float64)
    if p.ndim < 2 or p.shape[-1] != 2:
        raise ValueError(f"points_km must have shape (N, 2) or (B, N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points_km must be finite")
    r = np.hypot(p[..., 0], p[..., 1])
    scale = np.where(r > radius_km, radius_km / np.maximum(r, 1e-300), 1.0)
    p = p * scale[..., None]
    n = p.shape[-2]
    if n > 1:
        d = np.hypot(p[..., :, None, 0] - p[..., None, :, 0], p[..., :, None, 1] - p[..., None, :, 1])
        earlier = np.tril(np.ones((n, n), dtype=bool), k=-1)  # j < i
        dup = np.any((d < 1e-9 * radius_km) & earlier, axis=-1)  # [..., N]
        if np.any(dup):
            k = np.arange(n)
            ang = k * 2.399963229728653  # golden angle: distinct directions for every index
            nudge = 1e-6 * radius_km * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
            p = p + np.where(dup[..., None], nudge, 0.0)
    return p


def clipped_cells(points_km: np.ndarray, radius_km: float) -> tuple[np.ndarray, np.ndarray]:
    """(area_km2 [B, N], centroid_km [B, N, 2]) of each generator's Voronoi cell within the disc.

    `points_km` is [B, N, 2] or [N, 2] and is used as given (see `lloyd_relaxation` for the
    projection of outside points). A cell that misses the disc has area 0 and centroid NaN.
    """
    p = np.asarray(points_km, dtype=np.float64)
    single = p.ndim == 2
    if single:
        p = p[None]
    if p.shape[0] == 1:
        # a batch of one would turn the reductions below into contiguous (pairwise-summed) ones and
        # change the last bits; two copies keep them strided, so results never depend on batch size
        area, centroid = clipped_cells(np.concatenate([p, p]), radius_km)
        return (area[0], centroid[0]) if single else (area[:1], centroid[:1])
    B, N, _ = p.shape
    R = float(radius_km)
    # Layout: generator axes first, batch LAST, so every elementwise op and every reduction over
    # a generator axis runs along long contiguous batch rows (numpy is slow on short inner axes).
    eye = np.eye(N, dtype=bool)[:, :, None]  # [i, j, 1]
    px, py = np.ascontiguousarray(p[..., 0].T), np.ascontiguousarray(p[..., 1].T)  # [N, B]

    nx = px[None, :, :] - px[:, None, :]  # [i, j, B]: n_ij = p_j - p_i
    ny = py[None, :, :] - py[:, None, :]
    sq = px * px + py * py
    b = 0.5 * (sq[None, :, :] - sq[:, None, :])
    nn = np.where(eye, 1.0, nx * nx + ny * ny)

    # ---- straight pieces: bisector line L_ij clipped by half-planes k and by the disc -------------
    x0x, x0y = nx * (b / nn), ny * (b / nn)  # foot of the line nearest the origin
    norm = np.sqrt(nn)
    dx, dy = -ny / norm, nx / norm  # unit direction, the cell on its left
    nxk, nyk = nx[:, None, :, :], ny[:, None, :, :]  # [i, 1, k, B]
    a_k = dx[:, :, None, :] * nxk + dy[:, :, None, :] * nyk  # [i, j, k, B]: t * a_k <= c_k
    c_k = b[:, None, :, :] - (x0x[:, :, None, :] * nxk + x0y[:, :, None, :] * nyk)
    e2 = np.eye(N, dtype=bool)
    use = ~(e2[:, None, :] | e2[None, :, :])[..., None]  # [i, j, k, 1]: k is neither i nor j
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = c_k / a_k
    upper = np.where(use & (a_k > 0), ratio, np.inf).min(axis=2)
    lower = np.where(use & (a_k < 0), ratio, -np.inf).max(axis=2)
    blocked = np.any(use & (a_k == 0) & (c_k < 0), axis=2)  # a parallel half-plane excludes the line
    h2 = R * R - (x0x * x0x + x0y * x0y)
    h = np.sqrt(np.maximum(h2, 0.0))
    t0 = np.maximum(lower, -h)
    t1 = np.minimum(upper, h)
    edge = (t1 > t0) & (h2 > 0) & ~blocked & ~eye
    t0 = np.where(edge, t0, 0.0)
    t1 = np.where(edge, t1, 0.0)
    ax, ay = x0x + t0 * dx, x0y + t0 * dy
    bx, by = x0x + t1 * dx, x0y + t1 * dy
    seg_area = np.where(edge, 0.5 * (ax * by - ay * bx), 0.0)
    seg_mx = ((ax + bx) / 3.0 * seg_area).sum(axis=1)  # [i, B]
    seg_my = ((ay + by) / 3.0 * seg_area).sum(axis=1)

    # ---- arc pieces: the circle cut where bisectors cross it ------------------------------------
    alpha = np.arctan2(ny, nx)  # [i, j, B]
    c = b / (R * norm)
    cuts = (np.abs(c) < 1.0) & ~eye
    half = np.arccos(np.clip(c, -1.0, 1.0))
    ends = np.concatenate([np.where(cuts, alpha - half, 0.0), np.where(cuts, alpha + half, 0.0)], axis=1) % _TWO_PI
    bounds = np.concatenate([np.zeros((N, 1, B)), ends, np.full((N, 1, B), _TWO_PI)], axis=1)
    bounds.sort(axis=1)
    lo, hi = bounds[:, :-1], bounds[:, 1:]  # [i, M, B]
    mid = 0.5 * (lo + hi)
    # midpoint R e^{i mid} inside half-plane j: R (cos, sin) . n_ij <= b_ij, for every j != i
    cm, sm = R * np.cos(mid), R * np.sin(mid)
    dot = cm[:, :, None, :] * nx[:, None, :, :] + sm[:, :, None, :] * ny[:, None, :, :]  # [i, M, j, B]
    inside = np.all((dot <= b[:, None, :, :]) | eye[:, None, :, :], axis=2)  # [i, M, B]
    arc_area = np.where(inside, 0.5 * R * R * (hi - lo), 0.0)
    k3 = R**3 / 3.0
    arc_mx = np.where(inside, k3 * (np.sin(hi) - np.sin(lo)), 0.0)
    arc_my = np.where(inside, k3 * (np.cos(lo) - np.cos(hi)), 0.0)

    area = (seg_area.sum(axis=1) + arc_area.sum(axis=1)).T  # [B, N]
    moment = np.stack([(seg_mx + arc_mx.sum(axis=1)).T, (seg_my + arc_my.sum(axis=1)).T], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        centroid = np.where(area[..., None] > 0, moment / area[..., None], np.nan)
    if single:
        return area[0], centroid[0]
    return area, centroid


def lloyd_relaxation(points_km: np.ndarray, region, iterations: int = 20) -> np.ndarray:
    """Generators after `iterations` Lloyd steps in `region`; (N, 2) or a batch (B, N, 2) in,
    the same shape out, every point inside; generator i stays generator i.

    `region` is a radius in km (a float: the disc at the origin, cells clipped exactly, arcs
    included; points outside start from their radial projection onto the circle), or a polygon
    in km: a shapely Polygon/MultiPolygon (holes allowed) or a (V, 2) array of x, y vertices,
    partitioned by `rlhab.geometry.polygon_cells` (points outside start from the nearest point
    inside; a centroid outside a non-convex region is replaced by the nearest interior point).
    A `rlhab.regions.Region` is taken by its `lloyd_domain`.
    """
    if iterations < 0:
        raise ValueError("iterations must be >= 0")
    region = getattr(region, "lloyd_domain", region)
    if not isinstance(region, (int, float, np.integer, np.floating)):
        return polygon_lloyd(points_km, region, iterations)
    radius_km = float(region)
    shape = np.shape(points_km)
    p = _prepare(points_km, radius_km)
    batch = p.reshape(-1, shape[-2], 2)
    for _ in range(int(iterations)):
        _, centroid = clipped_cells(batch, radius_km)
        batch = np.where(np.isfinite(centroid), centroid, batch)
    return batch.reshape(shape)


def cell_polygons(points_km: np.ndarray, radius_km: float, arc_step_deg: float = 1.0) -> list[np.ndarray]:
    """Outline (K, 2) of each generator's clipped cell, arcs sampled every `arc_step_deg`: for plots.

    Cells clipped to a disc are convex, so their outline is their boundary points (bisector
    endpoints and arc samples) sorted by angle around the centroid.
    """
    p = _prepare(points_km, radius_km)
    if p.ndim != 2:
        raise ValueError("cell_polygons takes one configuration (N, 2)")
    _, centroid = clipped_cells(p, radius_km)
    phi = np.deg2rad(np.arange(0.0, 360.0, arc_step_deg))
    circle = radius_km * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    out = []
    for i in range(len(p)):
        others = np.delete(p, i, axis=0)
        n = others - p[i]
        b = 0.5 * ((others**2).sum(-1) - (p[i] ** 2).sum())
        on_arc = circle[np.all(circle @ n.T <= b + 1e-9, axis=1)]
        pts = [on_arc]
        for j in range(len(n)):  # corners: bisector j meets the circle or another bisector
            nj = n[j]
            x0 = nj * b[j] / (nj @ nj)
            d = np.array([-nj[1], nj[0]]) / np.linalg.norm(nj)
            h2 = radius_km**2 - x0 @ x0
            if h2 <= 0:
                continue
            ts = [-np.sqrt(h2), np.sqrt(h2)]
            for k in range(len(n)):
                if k != j and abs(d @ n[k]) > 1e-12:
                    ts.append((b[k] - x0 @ n[k]) / (d @ n[k]))
            cand = x0 + np.array(ts)[:, None] * d
            ok = np.all(cand @ n.T <= b + 1e-6 * radius_km, axis=1) & (np.hypot(cand[:, 0], cand[:, 1]) <= radius_km * (1 + 1e-9))
            pts.append(cand[ok])
        ring = np.concatenate(pts, axis=0)
        ang = np.arctan2(ring[:, 1] - centroid[i, 1], ring[:, 0] - centroid[i, 0])
        out.append(ring[np.argsort(ang)])
    return out
