"""The whole fetch: every part of every year of a plan, merged, checked and written."""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from rlhab.errors import RlhabError
from rlhab.store import Store
from rlhab.winds.atmosphere import G0_MPS2
from rlhab.winds.era5.client import era5_cache_dir, fetch_part, make_client, remember_max_fields
from rlhab.winds.era5.credentials import Redactor, cds_credentials
from rlhab.winds.era5.merge import describe_merged, merge_parts
from rlhab.winds.era5.errors import CdsError, CdsRefusedError
from rlhab.winds.era5.request import Era5Output, Era5Plan, halve, split_part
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
    `layout.write_dataset` with a manifest of the requests and the fields per request that
    worked (`max_fields`); several years give one dataset each (a time axis with an 11-month
    gap would be interpolated across). Every message, logged or raised, passes the `Redactor`.
    """
    if retries < 0:
        raise RlhabError(f"retries {retries}: must not be negative", param="retries")
    if retry_wait_s < 0:
        raise RlhabError(f"retry_wait_s {retry_wait_s:g}: must not be negative", param="retry_wait_s")
    if attempts < 1:
        raise RlhabError(f"attempts {attempts}: must be at least 1")
    store = store or Store.default()
    url, key = cds_credentials()
    redact = Redactor(key, url)
    say = (lambda msg: log(redact(msg))) if log else (lambda msg: None)
    try:
        client = make_client(url, key, progress=progress, retries=retries, retry_wait_s=retry_wait_s, log=say)
        cache = era5_cache_dir(store)
        cache.mkdir(parents=True, exist_ok=True)
        fetch = functools.partial(fetch_part, client, cache=cache, attempts=attempts, retries=retries, redact=redact, log=say)
        return [_fetch_output(output, plan, fetch, store, redact(url), say) for output in plan.outputs]
    except CdsError as err:  # the one place every fetch error passes: no key or user:password@ gets out
        raise type(err)(redact(str(err))) from None


def _fetch_output(output: Era5Output, plan: Era5Plan, fetch, store: Store, url: str, say: Callable[[str], None]) -> Era5Result:
    """One year: its parts (halving any the CDS refuses as too large), merged and written."""
    limit, refused_at = output.max_fields, None
    queue, files, parts, downloaded = list(output.parts), [], [], 0
    while queue:
        part = queue.pop(0)
        label = f"part {len(parts) + 1}/{len(parts) + 1 + len(queue)} ({part.label()})"
        try:
            path, fresh = fetch(part, label=label)
        except CdsRefusedError as err:
            halves = halve(part)
            if halves is None:
                raise CdsRefusedError(
                    f"{err}, even as one day of one variable ({part.fields} fields); ask for fewer hours or pressure levels"
                ) from None
            refused_at = min(part.fields, refused_at or part.fields)
            limit = min(limit, max(h.fields for h in halves))
            # what is still queued is split to the new limit too, so it is not refused in turn
            queue = [*halves, *(q for p in queue for q in split_part(p, limit))]
            say(f"{label}: refused as too large at {part.fields} fields; asking in parts of at most {limit} fields")
            continue
        say(f"{label}: {'downloaded' if fresh else 'already here'}, {path.stat().st_size / 1e6:.1f} MB")
        files.append(path)
        parts.append(part)
        downloaded += fresh
    if refused_at is not None:
        say(f"{output.name}: the CDS took requests of {limit} fields, refused {refused_at}; the next fetch of it starts from {limit}")
    merged = merge_parts(files)
    used = replace(output, parts=tuple(parts), max_fields=limit)
    manifest = {**describe_merged(merged, plan, used, files, url), "max_fields": limit, "refused_fields": refused_at}
    path = write_dataset(merged, store, output.name, manifest, band_km=plan.band_km, out=output.out)
    remember_max_fields(store, output.name, limit)
    z_km = merged["z"].values / G0_MPS2 / 1000.0
    return Era5Result(
        output.year, output.name, path, output.out is None, downloaded, len(parts) - downloaded,
        merged.sizes["valid_time"], (float(z_km.min()), float(z_km.max())),
    )
