"""The whole fetch: every part of every year of a plan, merged, checked and written."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rlhab.errors import RlhabError
from rlhab.store import Store
from rlhab.winds.atmosphere import G0_MPS2
from rlhab.winds.era5.client import era5_cache_dir, fetch_part, make_client
from rlhab.winds.era5.credentials import Redactor, cds_credentials
from rlhab.winds.era5.merge import describe_merged, merge_parts
from rlhab.winds.era5.request import Era5Plan
from rlhab.winds.layout import write_dataset


@dataclass(frozen=True)
class Era5Result:
    year: int
    name: str
    path: Path
    in_store: bool
    parts_downloaded: int
    parts_reused: int
    times: int
    levels_span_km: tuple[float, float]


def fetch_era5(
    plan: Era5Plan,
    store: Store | None = None,
    *,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    retries: int = 20,
    retry_wait_s: float = 30.0,
    attempts: int = 3,
) -> list[Era5Result]:
    """Download, check, cache, merge and register every year of `plan`.

    The parts of a year are merged into one dataset in the CDS layout and written by
    `layout.write_dataset` with a manifest of the requests; several years give one dataset
    each (a time axis with an 11-month gap would be interpolated across).
    """
    if retries < 0:
        raise RlhabError(f"retries {retries}: must not be negative")
    if retry_wait_s < 0:
        raise RlhabError(f"retry_wait_s {retry_wait_s:g}: must not be negative")
    if attempts < 1:
        raise RlhabError(f"attempts {attempts}: must be at least 1")
    store = store or Store.default()
    say = log or (lambda msg: None)
    url, key = cds_credentials()
    redact = Redactor(key)
    client = make_client(url, key, progress=progress, retries=retries, retry_wait_s=retry_wait_s, log=say)
    cache = era5_cache_dir(store)
    cache.mkdir(parents=True, exist_ok=True)
    n_total = len(plan.parts)
    results, k = [], 0
    for output in plan.outputs:
        files, downloaded = [], 0
        for part in output.parts:
            k += 1
            label = f"part {k}/{n_total} ({part.label()})"
            path, fresh = fetch_part(
                client, part, cache, attempts=attempts, max_fields=plan.max_fields, retries=retries, redact=redact, log=say, label=label
            )
            say(f"{label}: {'downloaded' if fresh else 'already here'}, {path.stat().st_size / 1e6:.1f} MB")
            files.append(path)
            downloaded += fresh
        merged = merge_parts(files)
        manifest = describe_merged(merged, plan, output, files, url)
        path = write_dataset(merged, store, output.name, manifest, band_km=plan.band_km, out=output.out)
        z_km = merged["z"].values / G0_MPS2 / 1000.0
        results.append(
            Era5Result(
                output.year, output.name, path, output.out is None, downloaded, len(output.parts) - downloaded,
                merged.sizes["valid_time"], (float(z_km.min()), float(z_km.max())),
            )
        )
    return results
