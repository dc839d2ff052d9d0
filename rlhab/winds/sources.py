"""Where a profile's winds come from: ``embedded:NAME``, ``store:NAME`` or a netCDF path.

`load_winds` opens both of a profile's fields, resamples the forecast onto the observation
levels (a wind column is then one contiguous row) and the truth onto a fine grid
(``winds.truth_grid_km``), and checks that each holds an episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rlhab.errors import StoreError, WindDataError
from rlhab.profile import Profile
from rlhab.store import Store, sha256_file
from rlhab.winds.build import TruthResult
from rlhab.winds.build.embedded import ensure_embedded
from rlhab.winds.build.perturb import PerturbationSpec, perturbed_truth
from rlhab.winds.field import WindField
from rlhab.winds.inputs import echo
from rlhab.winds.layout import field_from_dataset

if TYPE_CHECKING:
    import xarray as xr


def resolve_wind_path(spec: str, store: Store) -> Path:
    """The netCDF file behind a `winds.*` value, generating the embedded default if needed."""
    if spec.startswith("embedded:"):
        return ensure_embedded(spec.removeprefix("embedded:"), store)
    if spec.startswith("store:"):
        name = spec.removeprefix("store:")
        if not store.has_dataset(name):
            known = ", ".join(str(d.get("name")) for d in store.list_datasets() if isinstance(d, dict)) or "none yet"
            raise StoreError(f"wind source {spec}: no dataset {name!r} in the store {store.datasets_dir} (have: {echo(known)})")
        return verified_dataset(store, name, spec)
    return Path(spec).expanduser()


def verified_dataset(store: Store, name: str, spec: str) -> Path:
    """The data file of store dataset `name` once its sha256 agrees with its manifest, else StoreError.

    Hashing costs ~25 ms for the 33 MB embedded file (about 1.5 GB/s), small beside reading and
    resampling it, so every load checks: a swapped or damaged file is refused, never used.
    """
    data, man_path = store.dataset_path(name), store.manifest_path(name)
    try:
        manifest = store.read_manifest(name)
        got = sha256_file(data)
    except OSError as err:
        raise StoreError(f"wind source {spec}: {data} or its manifest cannot be read ({err.strerror})") from None
    except StoreError:
        raise StoreError(f"wind source {spec}: manifest {man_path} is corrupt or not written by rlhab (not JSON); build or fetch the dataset again") from None
    want = manifest.get("sha256") if isinstance(manifest, dict) else None
    if not isinstance(want, str):
        raise StoreError(f"wind source {spec}: manifest {man_path} is corrupt or not written by rlhab (no sha256); build or fetch the dataset again")
    if got != want:
        raise StoreError(
            f"wind source {spec}: {data} does not match the sha256 in its manifest (replaced or damaged since it was "
            "written); build or fetch the dataset again"
        )
    return data


def open_wind_dataset(path: Path, source: str) -> "xr.Dataset":
    """Open a netCDF file with xarray, turning every failure into a one-line WindDataError."""
    import xarray as xr

    if not path.is_file():
        raise WindDataError(f"wind file {source}: no such file")
    try:
        return xr.open_dataset(path, engine=None, decode_timedelta=False)
    except Exception as err:  # xarray raises many types for unreadable files
        raise WindDataError(f"wind file {source}: not a readable netCDF file ({type(err).__name__})") from None


def load_wind_dataset(spec: str, store: Store) -> "xr.Dataset":
    """The dataset a wind source names, read into memory (the file is closed)."""
    ds = open_wind_dataset(resolve_wind_path(spec, store), spec)
    try:
        return ds.load()
    finally:
        ds.close()


def load_wind_field(spec: str, alt_grid_km: np.ndarray, store: Store) -> WindField:
    return field_from_dataset(load_wind_dataset(spec, store), alt_grid_km, spec)


def observation_levels_km(profile: Profile) -> np.ndarray:
    """`observation.levels` altitudes evenly spanning the band, ends included."""
    lo, hi = profile.episode.altitude_km
    return np.linspace(lo, hi, profile.observation.levels)


def truth_grid_km(profile: Profile) -> np.ndarray:
    lo, hi = profile.episode.altitude_km
    n = max(2, int(round((hi - lo) / profile.winds.truth_grid_km)) + 1)
    return np.linspace(lo, hi, n)


@dataclass(frozen=True)
class WindPair:
    """The pair every run uses: `forecast` is what controllers see, `truth` what moves balloons."""

    forecast: WindField
    truth: WindField


def load_winds(profile: Profile, store: Store | None = None) -> WindPair:
    """Load and check both fields of a profile; the forecast on the observation levels."""
    store = store or Store.default()
    forecast = load_wind_field(profile.winds.forecast, observation_levels_km(profile), store)
    truth = load_wind_field(profile.winds.truth, truth_grid_km(profile), store)
    forecast.check_holds(profile)
    truth.check_holds(profile)
    return WindPair(forecast=forecast, truth=truth)


def build_perturbed_truth(
    source: str,
    *,
    store: Store | None = None,
    perturbation: PerturbationSpec | None = None,
    name: str | None = None,
    out: Path | str | None = None,
    band_km: tuple[float, float] | None = None,
) -> TruthResult:
    """Truth = the field a wind source names + correlated perturbations (`build.perturb`)."""
    store = store or Store.default()
    spec = (perturbation or PerturbationSpec()).check()
    return perturbed_truth(load_wind_dataset(source, store), source, store, spec, name=name, out=out, band_km=band_km)
