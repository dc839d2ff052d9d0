"""The coverage region in the frame: a circle (exactly as before) or a polygon, and its no-fly zones.

Every method is batched numpy over arrays of any shape (positions in km east/north of the frame
centre); polygons answer through shapely 2's array functions (`shapely.intersects_xy`,
`shapely.distance`), never a Python loop over balloons.

- `inside(x, y)`: in the region (its no-fly zones included: they are part of the area to cover).
- `no_fly_inside(x, y)`: in a no-fly zone (zone boundaries are not inside).
- `sample(rng, n)`: n points uniform over the region minus the no-fly zones. For a circle without
  zones these are the simulator's draws since 0.1.0: r = R sqrt(U), theta ~ U(0, 2 pi),
  (x, y) = (r sin theta, r cos theta), so circle episodes are bit-identical.
- `size_km`: the length observations and separations are normalised by: R for a circle, the
  radius of the disc of equal area sqrt(area / pi) for a polygon.
- `dispersion_target_km(n)`: the reward's separation scale: R / sqrt(n) for a circle,
  sqrt(area / (pi n)) for a polygon -- the same formula, R^2 = area / pi: the spacing of n
  balloons spread evenly over the region.
- `target_km`: the interior point observations point balloons at: the centre of a circle, the
  pole of inaccessibility (the point farthest from the edges) of a polygon minus its zones.
- `boundary_distance_km(x, y)`: signed distance to the region's edge, positive inside.
- `lloyd_domain`: what `rlhab.geometry.voronoi.lloyd_relaxation` partitions: the radius of a
  circle without zones (the exact arc code), else the shapely region minus the zones.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
import shapely.ops

from rlhab.geometry.polygon_cells import Domain, polygon_cell_outlines
from rlhab.geometry.voronoi import cell_polygons

MIN_FREE_AREA_KM2 = 1.0  # a region (outside its no-fly zones) smaller than this is refused when built
MIN_ACCEPTANCE = 1e-3  # the start sampler must keep at least this share of its draws (refused when built)
_MAX_ROUNDS = 100_000  # rejection rounds; at MIN_ACCEPTANCE a point is still unplaced after them with odds e**-100
_MAX_DRAW = 2**20  # points one rejection round of a polygon draws at most (16 MiB of x, y)


def check_room(free_area_km2: float, acceptance: float, has_zones: bool) -> None:
    """Refuse a region with (almost) no room, before anything samples it: too little free area, or a
    start sampler that would keep too few of its draws (which only fails, or runs out of memory, later)."""
    where = " outside its no-fly zones" if has_zones else ""
    if not free_area_km2 >= MIN_FREE_AREA_KM2:
        raise ValueError(f"the region has {free_area_km2:.3g} km2 of area{where}; at least {MIN_FREE_AREA_KM2:g} km2 is needed")
    if not acceptance >= MIN_ACCEPTANCE:
        raise ValueError(
            f"the region's free area ({free_area_km2:,.3g} km2{where}) is {acceptance:.2g} of the area starts are drawn from; "
            f"at least {MIN_ACCEPTANCE:g} is needed (a larger free area, or smaller no-fly zones)"
        )


class Region:
    """What every region answers; `CircleRegion` and `PolygonRegion` implement it."""

    shape: str
    lat0: float
    lon0: float
    size_km: float
    area_km2: float
    target_km: tuple[float, float]
    no_fly: object | None  # shapely (Multi)Polygon of the zones in km, or None

    @property
    def has_no_fly(self) -> bool:
        return self.no_fly is not None

    def no_fly_inside(self, x_km, y_km) -> np.ndarray:
        if self.no_fly is None:
            return np.zeros(np.shape(x_km), dtype=bool)
        return shapely.contains_xy(self.no_fly, x_km, y_km)

    def relative_km(self, x_km, y_km):
        """Positions relative to `target_km` (the circle's are its own positions, unchanged)."""
        tx, ty = self.target_km
        return x_km - tx, y_km - ty

    def no_fly_outlines_km(self) -> list[np.ndarray]:
        """(K, 2) rings of the zones' exteriors, for maps."""
        return [] if self.no_fly is None else [np.asarray(g.exterior.coords) for g in shapely.get_parts(self.no_fly)]

    def _free_points(self, draw, rng, n: int):
        """Points from draw(rng, k) -> (x, y), redrawing those in a no-fly zone (a fixed order of draws)."""
        x, y = draw(rng, n)
        bad = shapely.intersects_xy(self.no_fly, x, y)
        for _ in range(_MAX_ROUNDS):
            if not bad.any():
                return x, y
            x[bad], y[bad] = draw(rng, int(bad.sum()))
            bad = shapely.intersects_xy(self.no_fly, x, y)
        raise ValueError("the region has (almost) no area outside its no-fly zones")  # beyond check_room's odds


class CircleRegion(Region):
    """The disc of radius R around the frame centre: every answer as rlhab computed it before regions."""

    shape = "circle"

    def __init__(self, radius_km: float, lat0: float = 0.0, lon0: float = 0.0, no_fly=None):
        self.radius_km = float(radius_km)
        self.lat0, self.lon0 = float(lat0), float(lon0)
        self.size_km = self.radius_km
        self.area_km2 = math.pi * self.radius_km**2
        self.target_km = (0.0, 0.0)
        self.no_fly = no_fly
        self.bounds_km = (-self.radius_km, -self.radius_km, self.radius_km, self.radius_km)
        self._free = None
        if no_fly is not None:
            free = self.geometry.difference(no_fly)
            check_room(float(free.area), float(free.area) / self.area_km2, True)  # the disc's draws, redrawn in a zone
            self._free = Domain(free)

    @property
    def geometry(self):
        """The circle as a 720-gon (for drawing and partitioning around no-fly zones)."""
        return shapely.Point(0.0, 0.0).buffer(self.radius_km, quad_segs=180)

    @property
    def lloyd_domain(self):
        return self.radius_km if self._free is None else self._free

    def relative_km(self, x_km, y_km):
        return x_km, y_km

    def measure(self, x_km, y_km) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the target [...], inside [...]): what the reward needs, in one pass."""
        d = np.hypot(x_km, y_km)
        return d, d <= self.radius_km

    def inside(self, x_km, y_km) -> np.ndarray:
        return np.hypot(x_km, y_km) <= self.radius_km

    def home_ratio(self, distance_km, x_km, y_km) -> np.ndarray:
        """The observation's distance feature before clipping: distance to the centre / R."""
        return distance_km / self.radius_km

    def boundary_distance_km(self, x_km, y_km) -> np.ndarray:
        return self.radius_km - np.hypot(x_km, y_km)

    def dispersion_target_km(self, n: int) -> float:
        return self.radius_km / math.sqrt(n)

    def _draw(self, rng, n: int):
        r = self.radius_km * np.sqrt(rng.random(n))  # uniform over the disc's area
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        return r * np.sin(theta), r * np.cos(theta)

    def sample(self, rng, n: int):
        return self._draw(rng, n) if self.no_fly is None else self._free_points(self._draw, rng, n)

    def grid(self, grid_km: float):
        """(cell centres x [n], y [n], in_region [n, n]): ceil(2R / grid) cells a side, centred."""
        n = max(1, math.ceil(2.0 * self.radius_km / grid_km - 1e-9))
        centres = (np.arange(n) - (n - 1) / 2.0) * grid_km
        in_circle = np.hypot(centres[None, :], centres[:, None]) <= self.radius_km
        return centres, centres.copy(), in_circle

    def outlines_km(self) -> list[np.ndarray]:
        phi = np.linspace(0.0, 2.0 * np.pi, 361)
        return [self.radius_km * np.stack([np.cos(phi), np.sin(phi)], axis=-1)]

    def cell_outlines(self, points_km) -> list[list[np.ndarray]]:
        if self._free is None:
            return [[ring] for ring in cell_polygons(points_km, self.radius_km)]
        return polygon_cell_outlines(points_km, self._free)


class PolygonRegion(Region):
    """A polygon (or multipolygon, holes allowed) in the frame, with optional no-fly zones."""

    shape = "polygon"

    def __init__(self, geometry, lat0: float = 0.0, lon0: float = 0.0, no_fly=None):
        self.geometry = geometry
        self.lat0, self.lon0 = float(lat0), float(lon0)
        self.no_fly = no_fly
        self.area_km2 = float(geometry.area)
        self.size_km = math.sqrt(self.area_km2 / math.pi)
        self.bounds_km = tuple(float(b) for b in geometry.bounds)
        free = geometry if no_fly is None else geometry.difference(no_fly)
        minx, miny, maxx, maxy = free.bounds if not free.is_empty else (0.0, 0.0, 0.0, 0.0)
        box = (maxx - minx) * (maxy - miny)
        check_room(float(free.area), float(free.area) / box if box > 0 else 0.0, no_fly is not None)  # bounding-box draws
        self._free = Domain(free)
        self.lloyd_domain = self._free
        self.free_area_km2 = float(free.area)
        largest = max(shapely.get_parts(free), key=lambda g: g.area)
        pole = shapely.ops.polylabel(largest, tolerance=1e-3 * self.size_km)
        self.target_km = (float(pole.x), float(pole.y))
        self._boundary = geometry.boundary
        shapely.prepare(self.geometry)
        shapely.prepare(self._boundary)
        if no_fly is not None:
            shapely.prepare(no_fly)

    def measure(self, x_km, y_km) -> tuple[np.ndarray, np.ndarray]:
        tx, ty = self.target_km
        return np.hypot(x_km - tx, y_km - ty), self.inside(x_km, y_km)

    def inside(self, x_km, y_km) -> np.ndarray:
        return shapely.intersects_xy(self.geometry, x_km, y_km)

    def boundary_distance_km(self, x_km, y_km) -> np.ndarray:
        x, y = np.asarray(x_km, dtype=np.float64), np.asarray(y_km, dtype=np.float64)
        d = shapely.distance(self._boundary, shapely.points(x, y))
        return np.where(self.inside(x, y), d, -d)

    def home_ratio(self, distance_km, x_km, y_km) -> np.ndarray:
        """The observation's distance feature before clipping: 1 - signed edge distance / size
        (the circle's distance / R: 0 deep inside, 1 on the edge, 2 one size outside)."""
        return 1.0 - self.boundary_distance_km(x_km, y_km) / self.size_km

    def dispersion_target_km(self, n: int) -> float:
        return math.sqrt(self.area_km2 / (math.pi * n))

    def _draw(self, rng, n: int):
        """Uniform over the free area: points uniform over the bounding box, those outside redrawn."""
        minx, miny, maxx, maxy = self._free.geom.bounds
        accept = self.free_area_km2 / max((maxx - minx) * (maxy - miny), 1e-300)
        xs, ys, have = [], [], 0
        for _ in range(_MAX_ROUNDS):
            m = min(max(16, math.ceil(1.3 * (n - have) / accept)), _MAX_DRAW)
            x = minx + (maxx - minx) * rng.random(m)
            y = miny + (maxy - miny) * rng.random(m)
            ok = shapely.intersects_xy(self._free.geom, x, y)
            xs.append(x[ok])
            ys.append(y[ok])
            have += int(ok.sum())
            if have >= n:
                return np.concatenate(xs)[:n], np.concatenate(ys)[:n]
        raise ValueError("the region has (almost) no area outside its no-fly zones")

    def sample(self, rng, n: int):
        return self._draw(rng, n)

    def grid(self, grid_km: float):
        """(cell centres x [nx], y [ny], in_region [ny, nx]): square cells of `grid_km` from the
        bounding box's south-west corner, a cell in the region when its centre is."""
        minx, miny, maxx, maxy = self.bounds_km
        nx = max(1, math.ceil((maxx - minx) / grid_km - 1e-9))
        ny = max(1, math.ceil((maxy - miny) / grid_km - 1e-9))
        gx = minx + (np.arange(nx) + 0.5) * grid_km
        gy = miny + (np.arange(ny) + 0.5) * grid_km
        mask = shapely.intersects_xy(self.geometry, gx[None, :], gy[:, None])
        return gx, gy, mask

    def outlines_km(self) -> list[np.ndarray]:
        rings = []
        for g in shapely.get_parts(self.geometry):
            rings.append(np.asarray(g.exterior.coords))
            rings.extend(np.asarray(r.coords) for r in g.interiors)
        return rings

    def cell_outlines(self, points_km) -> list[list[np.ndarray]]:
        return polygon_cell_outlines(points_km, self._free)
