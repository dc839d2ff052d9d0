"""Soundings -> gridded winds (steps 2-5 of `rlhab.winds.build.sondes`), pure arrays.

2. binned by altitude: bins of ``bin_m`` (250 m) centred from band - margin to band + margin;
   a bin with levels takes their mean, an empty bin is interpolated linearly in height between
   the nearest known heights when they are at most ``max_gap_km`` apart, else stays unknown; a
   sounding with no known bin inside the band is skipped and counted;
3. gridded per layer and time on a ``grid_deg`` (0.25 deg) lat/lon grid over the region: each
   cell takes the nearest station that knows that layer at that time (great-circle distance),
   or with ``method="idw"`` the inverse-distance-squared mean of them;
4. a layer no station knows at some time is interpolated in time from that layer's other times,
   and a layer never known at all from the layers above and below;
5. u and v smoothed horizontally by a Gaussian of ``sigma_deg`` (3 deg, i.e. 12 cells; 0: none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from rlhab.errors import RlhabError
from rlhab.geometry.frame import EARTH_RADIUS_KM
from rlhab.winds.areas import DataRegion
from rlhab.winds.build.igra2 import SondeCounts, Sounding
from rlhab.winds.layout import default_band_km

METHODS = ("nearest", "idw")
IDW_FLOOR_KM = 1.0  # distances below this count as this (a cell on top of a station)


@dataclass(frozen=True)
class SondeGridSpec:
    """How soundings become a gridded field (defaults: the single-agent simulator's recipe)."""

    band_km: tuple[float, float] = field(default_factory=default_band_km)
    margin_km: float = 1.0  # bins extend this far beyond the band on both sides
    bin_m: float = 250.0
    grid_deg: float = 0.25
    method: str = "nearest"
    sigma_deg: float = 3.0  # Gaussian smoothing, in degrees of lat/lon; 0 = none
    max_gap_km: float = 3.0  # widest height gap bridged inside one sounding

    def check(self) -> "SondeGridSpec":
        lo, hi = self.band_km
        if not 0.0 <= lo < hi <= 60.0:
            raise RlhabError(f"band_km {lo:g},{hi:g}: need 0 <= min < max <= 60", param="band_km")
        if not 10.0 <= self.bin_m <= 5000.0:
            raise RlhabError(f"bin_m {self.bin_m:g}: must be 10-5000 m", param="bin_m")
        if not 0.0 <= self.margin_km <= 10.0 or lo - self.margin_km < 0:
            raise RlhabError(f"margin_km {self.margin_km:g}: must be 0-10 km and keep the lowest bin above 0 km", param="margin_km")
        if not 0.01 <= self.grid_deg <= 5.0:
            raise RlhabError(f"grid_deg {self.grid_deg:g}: must be 0.01-5 degrees", param="grid_deg")
        if self.method not in METHODS:
            raise RlhabError(f"method {self.method}: unknown (allowed: {', '.join(METHODS)})", param="method")
        if not 0.0 <= self.sigma_deg <= 20.0:
            raise RlhabError(f"sigma_deg {self.sigma_deg:g}: must be 0-20 degrees (0 = no smoothing)", param="sigma_deg")
        if self.max_gap_km <= 0:
            raise RlhabError(f"max_gap_km {self.max_gap_km:g}: must be positive")
        return self

    def altitudes_km(self) -> np.ndarray:
        """Bin centres [K], km: band +- margin in steps of bin_m."""
        step = self.bin_m / 1000.0
        lo, hi = self.band_km[0] - self.margin_km, self.band_km[1] + self.margin_km
        n = int(np.floor((hi - lo) / step + 1e-9)) + 1
        return np.round(lo + step * np.arange(n), 6)


# ---------------------------------------------------------------------------------------------
def bin_sounding(s: Sounding, alt_km: np.ndarray, bin_m: float, max_gap_km: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) [K] of one sounding on the bin centres `alt_km`; NaN where unknown (step 2)."""
    h_km = s.height_m / 1000.0
    step = bin_m / 1000.0
    k = np.rint((h_km - alt_km[0]) / step).astype(np.int64)
    inbin = (k >= 0) & (k < len(alt_km))
    cnt = np.bincount(k[inbin], minlength=len(alt_km))
    out = []
    filled = cnt > 0
    for comp in (s.u_mps, s.v_mps):
        mean = np.bincount(k[inbin], weights=comp[inbin], minlength=len(alt_km)) / np.maximum(cnt, 1)
        # support for the empty bins: the filled bins' means plus raw levels beyond the bins
        xs = np.concatenate([alt_km[filled], h_km[~inbin]])
        ys = np.concatenate([mean[filled], comp[~inbin]])
        order = np.argsort(xs, kind="stable")
        xs, ys = xs[order], ys[order]
        val = np.where(filled, mean, np.nan)
        empty = ~filled
        if len(xs) >= 2 and empty.any():
            j = np.searchsorted(xs, alt_km[empty])
            ok = (j > 0) & (j < len(xs))
            jj = np.clip(j, 1, len(xs) - 1)
            ok &= (xs[jj] - xs[jj - 1]) <= max_gap_km + 1e-9
            interp = np.interp(alt_km[empty], xs, ys)
            val[np.flatnonzero(empty)[ok]] = interp[ok]
        out.append(val)
    return out[0], out[1]


def great_circle_km(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Haversine distance in km; broadcasts."""
    p1, p2 = np.deg2rad(lat1), np.deg2rad(lat2)
    dp, dl = p2 - p1, np.deg2rad(np.asarray(lon2) - np.asarray(lon1))
    a = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_KM * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def grid_axes(region: DataRegion, grid_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(lat ascending [NY], lon ascending [NX]) from the region's south-west corner."""
    ny = int(np.floor((region.north - region.south) / grid_deg + 1e-9)) + 1
    nx = int(np.floor((region.east - region.west) / grid_deg + 1e-9)) + 1
    if ny < 2 or nx < 2:
        raise RlhabError(f"grid_deg {grid_deg:g}: region {region.name} spans fewer than 2 grid cells", param="grid_deg")
    return np.round(region.south + grid_deg * np.arange(ny), 6), np.round(region.west + grid_deg * np.arange(nx), 6)


def _grid_one_time(lat_c, lon_c, sondes_lat, sondes_lon, bu, bv, method):
    """u, v [K, C] on cells (lat_c, lon_c) [C] from S soundings' binned winds bu, bv [S, K].

    Layers that the same stations know share one set of weights, so the work is per pattern of
    availability (usually a handful), not per layer.
    """
    d = great_circle_km(lat_c[:, None], lon_c[:, None], sondes_lat[None, :], sondes_lon[None, :])  # [C, S]
    avail = np.isfinite(bu).T  # [K, S]
    K, C = avail.shape[0], len(lat_c)
    u = np.full((K, C), np.nan)
    v = np.full((K, C), np.nan)
    patterns, which = np.unique(avail, axis=0, return_inverse=True)
    for pi, pattern in enumerate(patterns):
        if not pattern.any():
            continue
        ks = np.flatnonzero(which.reshape(-1) == pi)
        if method == "nearest":
            j = np.argmin(np.where(pattern[None, :], d, np.inf), axis=1)  # [C] nearest knowing station
            u[ks] = bu[j][:, ks].T
            v[ks] = bv[j][:, ks].T
        else:
            w = np.where(pattern[None, :], 1.0 / np.maximum(d, IDW_FLOOR_KM) ** 2, 0.0)  # [C, S]
            w /= w.sum(axis=1, keepdims=True)
            u[ks] = (w @ np.nan_to_num(bu[:, ks])).T
            v[ks] = (w @ np.nan_to_num(bv[:, ks])).T
    return u, v, avail.any(axis=1)


def smooth_horizontal(a: np.ndarray, sigma_cells: float) -> np.ndarray:
    """Gaussian filter (scipy's, mode 'nearest') over the last two axes of a [..., NY, NX] array.

    The 1-d filter is linear, so it is applied as a matrix (the filter of the identity) and
    the whole stack is smoothed by two float32 matrix products (each one 2-d GEMM): the same
    numbers to ~1e-6 m/s in a fraction of the time.
    """
    from scipy.ndimage import gaussian_filter1d

    *lead, ny, nx = a.shape
    gy = gaussian_filter1d(np.eye(ny), sigma_cells, axis=0, mode="nearest").astype(np.float32)  # [NY, NY]
    gx = gaussian_filter1d(np.eye(nx), sigma_cells, axis=0, mode="nearest").astype(np.float32)  # [NX, NX]
    along_x = (np.asarray(a, dtype=np.float32).reshape(-1, nx) @ gx.T).reshape(-1, ny, nx)  # [B, NY, NX]
    along_y = gy @ np.moveaxis(along_x, 1, 0).reshape(ny, -1)  # [NY, B * NX]
    return np.moveaxis(along_y.reshape(ny, -1, nx), 0, 1).reshape(*lead, ny, nx)


def _fill_missing_layers(a: np.ndarray, known: np.ndarray, t_s: np.ndarray, alt_km: np.ndarray) -> tuple[int, int]:
    """Fill a[T, K, ...] where known[T, K] is False: in time per layer, then in height (step 4).

    Returns (layer-times filled in time, layers filled in height). In place.
    """
    T, K = known.shape
    in_time = 0
    layer_ok = known.any(axis=0)
    for k in np.flatnonzero(layer_ok & ~known.all(axis=0)):
        good = np.flatnonzero(known[:, k])
        for t in np.flatnonzero(~known[:, k]):
            j = np.searchsorted(t_s[good], t_s[t])
            if j == 0:
                a[t, k] = a[good[0], k]
            elif j == len(good):
                a[t, k] = a[good[-1], k]
            else:
                t0, t1 = good[j - 1], good[j]
                w = (t_s[t] - t_s[t0]) / (t_s[t1] - t_s[t0])
                a[t, k] = (1 - w) * a[t0, k] + w * a[t1, k]
            in_time += 1
    good_k = np.flatnonzero(layer_ok)
    for k in np.flatnonzero(~layer_ok):
        j = np.searchsorted(alt_km[good_k], alt_km[k])
        if j == 0:
            a[:, k] = a[:, good_k[0]]
        elif j == len(good_k):
            a[:, k] = a[:, good_k[-1]]
        else:
            k0, k1 = good_k[j - 1], good_k[j]
            w = (alt_km[k] - alt_km[k0]) / (alt_km[k1] - alt_km[k0])
            a[:, k] = (1 - w) * a[:, k0] + w * a[:, k1]
    return in_time, int((~layer_ok).sum())


def grid_soundings(
    soundings: Sequence[Sounding], region: DataRegion, spec: SondeGridSpec, counts: SondeCounts
) -> tuple[dict, dict]:
    """Steps 2-5: arrays {time, alt_km, lat, lon, u, v [T, K, NY, NX]} and gridding statistics."""
    alt = spec.altitudes_km()
    in_band = (alt >= spec.band_km[0] - 1e-9) & (alt <= spec.band_km[1] + 1e-9)
    binned = []
    for s in soundings:
        bu, bv = bin_sounding(s, alt, spec.bin_m, spec.max_gap_km)
        if not np.isfinite(bu[in_band]).any():
            counts.skipped_never_reach_band += 1
            continue
        binned.append((s, bu, bv))
    counts.soundings_used = len(binned)
    counts.stations_used = sorted({s.station_id for s, _, _ in binned})
    if not binned:
        return {}, {}
    lat, lon = grid_axes(region, spec.grid_deg)
    lat_c, lon_c = (g.reshape(-1) for g in np.meshgrid(lat, lon, indexing="ij"))
    times = np.array(sorted({s.time for s, _, _ in binned}), dtype="datetime64[s]")
    T, K, NY, NX = len(times), len(alt), len(lat), len(lon)
    u = np.empty((T, K, NY * NX), dtype=np.float32)
    v = np.empty_like(u)
    known = np.zeros((T, K), dtype=bool)
    for ti, t in enumerate(times):
        group = [(s, bu, bv) for s, bu, bv in binned if s.time == t]
        slat = np.array([s.lat for s, _, _ in group])
        slon = np.array([s.lon for s, _, _ in group])
        gu, gv, ok = _grid_one_time(lat_c, lon_c, slat, slon, np.array([g[1] for g in group]), np.array([g[2] for g in group]), spec.method)
        u[ti], v[ti], known[ti] = gu, gv, ok
    t_s = (times - np.datetime64(0, "s")).astype(np.float64)
    filled_in_time, filled_in_height = _fill_missing_layers(u, known, t_s, alt)
    _fill_missing_layers(v, known, t_s, alt)
    u = u.reshape(T, K, NY, NX)
    v = v.reshape(T, K, NY, NX)
    if spec.sigma_deg > 0:
        u = smooth_horizontal(u, spec.sigma_deg / spec.grid_deg)
        v = smooth_horizontal(v, spec.sigma_deg / spec.grid_deg)
    stats = {
        "times": T,
        "layers": K,
        "layer_times_filled_in_time": filled_in_time,
        "layers_filled_in_height": filled_in_height,
        "soundings_per_time_min": int(min(sum(1 for s, _, _ in binned if s.time == t) for t in times)),
    }
    return {"time": times, "alt_km": alt, "lat": lat, "lon": lon, "u": u, "v": v}, stats
