"""Dense wind fields on a regular (time, lat, lon, altitude) grid, with batched linear lookups.

`WindField.from_levels` resamples every column of pressure-level winds from its own
geopotential heights (z / g0) onto a regular altitude grid, so a lookup is plain multilinear
interpolation in time, altitude, latitude and longitude over a dense array:

    uv[t, lat, lon, alt]  complex64, u + i v in m/s

Storing u and v as one complex number halves the gathers on the hot path. Points past the
data's edge take the edge values (never wrapped) and are reported as `outside`.

Pure arrays: reading files and the ERA5 layout are `rlhab.winds.layout`'s business.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from rlhab.errors import WindDataError
from rlhab.winds.atmosphere import G0_MPS2

if TYPE_CHECKING:
    from rlhab.profile import Profile

UNIX_EPOCH = np.datetime64("1970-01-01T00:00:00", "ns")


def _regular(axis: np.ndarray, name: str, source: str) -> tuple[float, float]:
    if len(axis) < 2:
        raise WindDataError(f"wind file {source}: needs at least 2 {name} values, has {len(axis)}")
    d = np.diff(axis)
    if not np.allclose(d, d[0], rtol=1e-4, atol=1e-6):
        raise WindDataError(f"wind file {source}: {name} axis is not evenly spaced")
    return float(axis[0]), float(d[0])


@dataclass(frozen=True)
class WindField:
    """Dense winds on a regular (time, lat, lon, altitude) grid; `at` and `column` look them up.

    Times are seconds since 1970-01-01T00:00 UTC, so forecast and truth share one clock. All lookups are batched: any array
    shape in, the same shape out (columns add a trailing altitude axis).
    """

    source: str
    time_s: np.ndarray  # [T] ascending, float64
    lat0: float
    dlat: float
    nlat: int
    lon0: float
    dlon: float
    nlon: int
    alt_km: np.ndarray  # [K] regular ascending grid
    uv: np.ndarray  # [T, NY, NX, K] complex64
    attrs: dict = field(default_factory=dict)

    # ---- construction ---------------------------------------------------------------------
    @classmethod
    def from_levels(cls, source: str, time, lat, lon, u, v, z, alt_grid_km: np.ndarray, attrs: dict | None = None) -> "WindField":
        """Resample pressure-level winds onto `alt_grid_km` column by column.

        u, v, z [T, L, NY, NX] (m/s, m/s, m^2/s^2) with pressure decreasing along L; `time`
        (datetime64), `lat` and `lon` ascending: the canonical layout (`layout.canonicalize`).
        """
        grid = np.asarray(alt_grid_km, dtype=np.float64)
        if grid.ndim != 1 or len(grid) < 2:
            raise ValueError("alt_grid_km must be a 1-d grid of at least 2 altitudes")
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        z = np.asarray(z, dtype=np.float64)
        for name, arr in (("u", u), ("v", v), ("z", z)):
            bad = ~np.isfinite(arr)
            if bad.any():
                raise WindDataError(f"wind file {source}: variable {name} has {int(bad.sum())} NaN or missing values")
        h_km = z / G0_MPS2 / 1000.0  # [T, L, NY, NX] geopotential height of each level, per column
        if np.any(np.diff(h_km, axis=1) <= 0):
            raise WindDataError(f"wind file {source}: geopotential does not increase with decreasing pressure")
        lo, hi = h_km[:, 0].max(), h_km[:, -1].min()
        if lo > grid[0] + 1e-6 or hi < grid[-1] - 1e-6:
            raise WindDataError(
                f"wind file {source}: levels span {lo:.1f}-{hi:.1f} km in some columns; "
                f"the flight band needs {grid[0]:.1f}-{grid[-1]:.1f} km covered "
                "(request pressure levels from 150 hPa up to 20 hPa)"
            )
        # per column: index of the level just below each grid altitude, then linear weights
        T_, nl, NY_, NX_ = h_km.shape
        cols = T_ * NY_ * NX_

        def by_column(a: np.ndarray) -> np.ndarray:  # [T, L, NY, NX] -> [columns, L]
            return np.ascontiguousarray(a.transpose(0, 2, 3, 1)).reshape(cols, nl)

        hc = by_column(h_km)
        below = np.clip((hc[:, :, None] <= grid[None, None, :]).sum(axis=1) - 1, 0, nl - 2)  # [columns, K]
        flat = below + (np.arange(cols) * nl)[:, None]
        h0, h1 = hc.ravel()[flat], hc.ravel()[flat + 1]
        w = np.clip((grid[None, :] - h0) / (h1 - h0), 0.0, 1.0).astype(np.float32)

        def resample(a: np.ndarray) -> np.ndarray:
            ac = by_column(a).ravel()
            a0 = ac[flat]
            return a0 + w * (ac[flat + 1] - a0)

        K = len(grid)
        uv = (resample(u) + 1j * resample(v)).astype(np.complex64).reshape(T_, NY_, NX_, K)  # [T, NY, NX, K]
        times = np.asarray(time)
        if not np.issubdtype(times.dtype, np.datetime64):
            raise WindDataError(f"wind file {source}: time axis is not decoded as dates")
        time_s = (times.astype("datetime64[ns]") - UNIX_EPOCH) / np.timedelta64(1, "s")
        lat = np.asarray(lat, dtype=np.float64)
        lon = np.asarray(lon, dtype=np.float64)
        lat0, dlat = _regular(lat, "latitude", source)
        lon0, dlon = _regular(lon, "longitude", source)
        if len(time_s) < 2:
            raise WindDataError(f"wind file {source}: needs at least 2 times, has {len(time_s)}")
        return cls(
            source=source,
            time_s=time_s.astype(np.float64),
            lat0=lat0,
            dlat=dlat,
            nlat=len(lat),
            lon0=lon0,
            dlon=dlon,
            nlon=len(lon),
            alt_km=grid,
            uv=uv,
            attrs=dict(attrs or {}),
        )

    # ---- properties -----------------------------------------------------------------------
    @property
    def lat_max(self) -> float:
        return self.lat0 + self.dlat * (self.nlat - 1)

    @property
    def lon_max(self) -> float:
        return self.lon0 + self.dlon * (self.nlon - 1)

    @property
    def span_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def synthetic(self) -> bool:
        return str(self.attrs.get("synthetic", "")).lower() in ("1", "true", "yes")

    def check_holds(self, profile: "Profile") -> None:
        """Raise WindDataError unless an episode of `profile` fits in time and its circle in area."""
        need_s = profile.episode_duration_s()
        if self.span_s < need_s:
            raise WindDataError(
                f"wind file {self.source}: covers {self.span_s / 3600:.1f} h, an episode needs "
                f"{need_s / 3600:.1f} h (episode.steps x episode.dt_s)"
            )
        south, north, west, east = profile.region.latlon_bounds()
        if not (self.lat0 <= south and north <= self.lat_max and self.lon0 <= west and east <= self.lon_max):
            raise WindDataError(
                f"wind file {self.source}: area lat {self.lat0:.2f}..{self.lat_max:.2f}, "
                f"lon {self.lon0:.2f}..{self.lon_max:.2f} does not hold {profile.region.describe()}"
            )

    # ---- lookups --------------------------------------------------------------------------
    def _time_index(self, t_s: np.ndarray, shape: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Index/fraction on the time axis, computed on t_s as given (often [E, 1]) then broadcast."""
        ts = self.time_s
        t_s = np.asarray(t_s, dtype=np.float64)
        i0 = np.clip(np.searchsorted(ts, t_s, side="right") - 1, 0, len(ts) - 2)
        w = (t_s - ts[i0]) / (ts[i0 + 1] - ts[i0])
        outside = (w < 0) | (w > 1)
        w = np.clip(w, 0.0, 1.0).astype(np.float32)
        return (np.broadcast_to(i0, shape).reshape(-1), np.broadcast_to(w, shape).reshape(-1),
                np.broadcast_to(outside, shape))

    @staticmethod
    def _axis_index(x: np.ndarray, x0: float, dx: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = (np.asarray(x, dtype=np.float64).reshape(-1) - x0) / dx
        outside = (f < 0) | (f > n - 1)
        np.clip(f, 0.0, n - 1, out=f)
        i0 = np.minimum(f.astype(np.int64), n - 2)
        return i0, (f - i0).astype(np.float32), outside

    def _horizontal(self, t_s, lat, lon, shape):
        it, wt, ot = self._time_index(t_s, shape)
        iy, wy, oy = self._axis_index(lat, self.lat0, self.dlat, self.nlat)
        lon = np.asarray(lon, dtype=np.float64)
        if self.lon0 < -180.0 + 1e-9 or lon.min() < -180.0 or lon.max() >= 180.0:
            lon = (lon + 180.0) % 360.0 - 180.0
        ix, wx, ox = self._axis_index(lon, self.lon0, self.dlon, self.nlon)
        return (it, wt), (iy, wy), (ix, wx), ot | (oy | ox).reshape(shape)

    def at(self, t_s, alt_km, lat, lon) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_mps, v_mps, outside) at points; linear in time, altitude, latitude, longitude.

        `t_s` broadcasts against the others (e.g. shape [E, 1] against [E, A]). `outside`
        flags points past the data's edge in time, latitude or longitude; those take the edge
        values. (Altitudes are clipped to the grid, which spans the flight band.)
        """
        shape = np.broadcast_shapes(np.shape(alt_km), np.shape(lat), np.shape(lon), np.shape(t_s))
        alt_km, lat, lon = (np.broadcast_to(a, shape) for a in (alt_km, lat, lon))
        (it, wt), (iy, wy), (ix, wx), out = self._horizontal(t_s, lat, lon, shape)
        ik, wk, _ = self._axis_index(alt_km, float(self.alt_km[0]), self._dalt_km, len(self.alt_km))
        T, NY, NX, K = self.uv.shape
        base = ((it * NY + iy) * NX + ix) * K + ik
        # the 16 corners (t, y, x, k), k fastest, and their weights: one gather, one weighted sum
        w = _corner_weights((wt, wy, wx, wk))
        pairs = self._flat_pairs.take(base[:, None] + self._offsets_at, axis=0)  # [P, 16, 2]
        uv = weighted_sum(w, pairs)  # [P, 2]
        return uv[:, 0].reshape(shape), uv[:, 1].reshape(shape), out

    def column(self, t_s, lat, lon, cache: "ColumnCache | None" = None) -> tuple[np.ndarray, np.ndarray]:
        """(uv [..., K] complex64, outside [...]): the whole wind column at each point.

        With a `ColumnCache`, the 8 corner columns of each point are gathered again only when
        the point changed cell or time interval (a balloon stays in one 3-hourly, 0.5-degree
        cell for hundreds of steps); the result is identical to the uncached lookup.
        """
        shape = np.broadcast_shapes(np.shape(lat), np.shape(lon), np.shape(t_s))
        lat, lon = np.broadcast_to(lat, shape), np.broadcast_to(lon, shape)
        (it, wt), (iy, wy), (ix, wx), out = self._horizontal(t_s, lat, lon, shape)
        T, NY, NX, K = self.uv.shape
        base = (it * NY + iy) * NX + ix
        w = _corner_weights((wt, wy, wx))
        if cache is None:
            rows = self._flat_rows.take(base[:, None] + self._offsets_column, axis=0)  # [P, 8, 2K]: u, v interleaved
        else:
            rows = cache.rows_for(self, base)
        col = weighted_sum(w, rows)  # [P, 2K]
        return col.view(np.complex64).reshape(*shape, K), out

    @property
    def _dalt_km(self) -> float:
        return float(self.alt_km[1] - self.alt_km[0])

    @cached_property
    def _offsets_at(self) -> np.ndarray:
        """Flat offsets of a point's 16 corners from its base index (computed once per field)."""
        T, NY, NX, K = self.uv.shape
        return (np.array([0, NY * NX * K])[:, None, None, None] + np.array([0, NX * K])[None, :, None, None]
                + np.array([0, K])[None, None, :, None] + np.array([0, 1])[None, None, None, :]).reshape(-1)

    @cached_property
    def _offsets_column(self) -> np.ndarray:
        T, NY, NX, K = self.uv.shape
        return (np.array([0, NY * NX])[:, None, None] + np.array([0, NX])[None, :, None] + np.array([0, 1])[None, None, :]).reshape(-1)

    @property
    def _flat_pairs(self) -> np.ndarray:
        """uv as float32 pairs [T*NY*NX*K, 2] (a view, no copy)."""
        return self.uv.reshape(-1).view(np.float32).reshape(-1, 2)

    @property
    def _flat_rows(self) -> np.ndarray:
        """uv as float32 rows [T*NY*NX, 2K]: one wind column per row (a view, no copy)."""
        T, NY, NX, K = self.uv.shape
        return self.uv.reshape(T * NY * NX, K).view(np.float32)


class ColumnCache:
    """The corner columns last gathered for each point of a batch (see `WindField.column`).

    Mutable on purpose and owned by one consumer (an `Observer`); it never changes results,
    only how often rows are gathered again.
    """

    def __init__(self) -> None:
        self._field_id: int | None = None
        self._base: np.ndarray | None = None
        self._rows: np.ndarray | None = None

    def rows_for(self, field: "WindField", base: np.ndarray) -> np.ndarray:
        if self._field_id != id(field) or self._base is None or self._base.shape != base.shape:
            self._field_id = id(field)
            self._base = base.copy()
            self._rows = field._flat_rows.take(base[:, None] + field._offsets_column, axis=0)
            return self._rows
        stale = np.flatnonzero(self._base != base)
        if stale.size:
            self._rows[stale] = field._flat_rows.take(base[stale, None] + field._offsets_column, axis=0)
            self._base[stale] = base[stale]
        return self._rows


def weighted_sum(w: np.ndarray, values: np.ndarray) -> np.ndarray:
    """sum_c w[p, c] * values[p, c, :] over corners c, added in the order c = 0, 1, ... with each
    product rounded: the same bits on every CPU. (A matmul here would go to the BLAS, whose
    kernels, chosen per CPU, sum and fuse in their own order: trajectories then differed in the
    last float32 bits between AVX2 and AVX-512 machines.)"""
    out = w[:, 0, None] * values[:, 0]
    for c in range(1, w.shape[1]):
        out += w[:, c, None] * values[:, c]
    return out


def _corner_weights(fracs: tuple[np.ndarray, ...]) -> np.ndarray:
    """Multilinear weights [P, 2^n] (float32) of a cell's corners, the last axis varying fastest.

    Built as an outer product of the first half of the axes' weights with the second half's,
    written column by column: a few small multiplications instead of broadcasting temporaries.
    """

    def products(axes):
        terms = [None]
        for f in axes:
            g = 1.0 - f
            terms = [g if t is None else t * g for t in terms] + [f if t is None else t * f for t in terms]
            # reorder so the newest axis varies fastest
            n = len(terms) // 2
            terms = [terms[k // 2 + (k % 2) * n] for k in range(2 * n)]
        return terms

    half = len(fracs) // 2
    left, right = products(fracs[:half]), products(fracs[half:])
    out = np.empty((fracs[0].shape[0], len(left) * len(right)), dtype=np.float32)
    for a, ta in enumerate(left):
        for b, tb in enumerate(right):
            np.multiply(ta, tb, out=out[:, a * len(right) + b])
    return out
