"""Smooth random wind fields: truth = forecast + correlated error (as Google's BLE does).

A Gaussian random field with covariance

    C(dx, dy, dz, dt) = sigma^2 exp(-(dx^2 + dy^2) / 2 L^2 - dz^2 / 2 Lz^2 - dt^2 / 2 tau^2)

is drawn by random Fourier features: M plane waves with wave vectors from the covariance's
spectrum (Gaussian, std 1/L per axis), uniform phases and amplitude sigma sqrt(2 / M). Each wave
is separable in (t, z, y, x), so the field on a whole grid costs M outer products. Every draw
comes from the generator seeded with `seed`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rlhab.errors import RlhabError
from rlhab.geometry.frame import KM_PER_DEG
from rlhab.store import Store, validate_name
from rlhab.winds.atmosphere import altitude_km
from rlhab.winds.build import TruthResult
from rlhab.winds.layout import canonicalize, default_band_km, field_from_dataset, to_cds, write_dataset

if TYPE_CHECKING:
    import xarray as xr


@dataclass(frozen=True)
class PerturbationSpec:
    """Amplitude and correlation scales of the forecast error added to make a truth field."""

    amplitude_mps: float = 2.5  # rms per wind component
    length_km: float = 300.0  # horizontal correlation length L
    vertical_km: float = 1.5  # vertical correlation length Lz
    time_h: float = 12.0  # correlation time tau
    modes: int = 96  # plane waves per component
    seed: int = 20230701

    def as_dict(self) -> dict:
        return asdict(self)

    def check(self) -> "PerturbationSpec":
        for label, value in (("amplitude_mps", self.amplitude_mps), ("length_km", self.length_km), ("vertical_km", self.vertical_km), ("time_h", self.time_h)):
            if not value > 0:
                raise RlhabError(f"{label} {value:g}: must be positive", param=label)
        if self.seed < 0:
            raise RlhabError(f"seed {self.seed}: must be 0 or more", param="seed")
        return self


def perturbation_spec(**kwargs) -> PerturbationSpec:
    """A PerturbationSpec with the given fields changed (None leaves the default)."""
    return replace(PerturbationSpec(), **{k: v for k, v in kwargs.items() if v is not None})


def random_field(
    rng: np.random.Generator,
    t_h: np.ndarray,
    z_km: np.ndarray,
    y_km: np.ndarray,
    x_km: np.ndarray,
    sigma: float,
    length_km: float,
    vertical_km: float,
    time_h: float,
    modes: int,
) -> np.ndarray:
    """Field of shape [T, Z, Y, X] (float64), stationary, zero mean, std ~sigma."""
    kx = rng.normal(0.0, 1.0 / length_km, modes)
    ky = rng.normal(0.0, 1.0 / length_km, modes)
    kz = rng.normal(0.0, 1.0 / vertical_km, modes)
    om = rng.normal(0.0, 1.0 / time_h, modes)
    phase = rng.uniform(0.0, 2.0 * np.pi, modes)
    amp = sigma * np.sqrt(2.0 / modes) * np.exp(1j * phase)
    et = np.exp(1j * np.outer(om, t_h))  # [M, T]
    ez = np.exp(1j * np.outer(kz, z_km))  # [M, Z]
    ey = np.exp(1j * np.outer(ky, y_km))  # [M, Y]
    ex = np.exp(1j * np.outer(kx, x_km))  # [M, X]
    field = np.einsum("m,mt,mz,my,mx->tzyx", amp, et, ez, ey, ex, optimize=True)
    return field.real


def perturbation_uv(
    spec: PerturbationSpec, t_h: np.ndarray, z_km: np.ndarray, y_km: np.ndarray, x_km: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(du, dv) [T, Z, Y, X] for the given axes; u and v drawn independently."""
    rng = np.random.default_rng(spec.seed)
    args = (spec.amplitude_mps, spec.length_km, spec.vertical_km, spec.time_h, spec.modes)
    du = random_field(rng, t_h, z_km, y_km, x_km, *args)
    dv = random_field(rng, t_h, z_km, y_km, x_km, *args)
    return du, dv


def perturb_dataset(ds: "xr.Dataset", spec: PerturbationSpec) -> "xr.Dataset":
    """A copy of an ERA5-layout dataset with correlated noise added to u and v.

    Noise is evaluated at the levels' standard-atmosphere heights and the dataset's own
    latitude/longitude/time axes, so it follows the data whatever its sort order.
    """
    canon = canonicalize(ds, "perturb input")
    lat = canon["latitude"].values
    lon = canon["longitude"].values
    lat_c = float(lat.mean())
    y_km = (lat - lat_c) * KM_PER_DEG
    x_km = (lon - float(lon.mean())) * KM_PER_DEG * np.cos(np.deg2rad(lat_c))
    t = canon["time"].values
    t_h = (t - t[0]) / np.timedelta64(1, "h")
    z_km = altitude_km(canon["pressure_level"].values.astype(np.float64) * 100.0)
    du, dv = perturbation_uv(spec, t_h, z_km, y_km, x_km)
    out = canon.copy()
    out["u"] = canon["u"] + du.astype(np.float32)
    out["v"] = canon["v"] + dv.astype(np.float32)
    for var in ("u", "v"):
        out[var] = out[var].astype(np.float32)
        out[var].attrs = dict(canon[var].attrs)
    return out


def perturbed_truth(
    ds: "xr.Dataset",
    source: str,
    store: Store,
    spec: PerturbationSpec,
    *,
    name: str | None = None,
    out: Path | str | None = None,
    band_km: tuple[float, float] | None = None,
) -> TruthResult:
    """Write truth = `ds` (loaded from `source`) + correlated perturbations, in the ERA5 layout.

    The input is checked as a wind field first, so a damaged one is named, not the output.
    """
    band = band_km or default_band_km()
    field_from_dataset(ds, np.array(band, dtype=np.float64), source)
    canon = perturb_dataset(ds, spec.check())
    base = source.split(":", 1)[1] if source.startswith(("store:", "embedded:")) else Path(source).stem
    ds_name = validate_name(name or f"{base}-perturbed")
    out_ds = to_cds(canon)
    out_ds.attrs = {
        **{k: v for k, v in ds.attrs.items() if k not in ("title", "synthetic")},
        "title": f"Truth winds: {source} + correlated perturbations",
        "synthetic": 1,
        "truth_of": source,
        "rlhab_perturbation": json.dumps(spec.as_dict(), sort_keys=True),
    }
    manifest = {"source": "perturbed", "synthetic": True, "truth_of": source, "perturbation": spec.as_dict()}
    if source.startswith("store:") and store.has_dataset(source[6:]):
        manifest["truth_of_sha256"] = store.read_manifest(source[6:]).get("sha256")
    out_path = Path(out).expanduser() if out else None
    written = write_dataset(out_ds, store, ds_name, manifest, band_km=band, out=out_path)
    return TruthResult(ds_name, written, out is None, out_ds.sizes["valid_time"], out_ds.sizes["pressure_level"], {}, {})
