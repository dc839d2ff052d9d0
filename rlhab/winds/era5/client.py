"""Downloading one part through the real `cdsapi` client: cached by request hash, resumable.

Each part is cached under ``$RLHAB_HOME/cache/era5/<hash of its request>.nc`` with a sidecar
``.json`` (request, sha256). It arrives in a temporary file, is unzipped if the CDS zipped it,
checked (opens, has its variables, times and levels, no NaN) and only then renamed, so a re-run
reuses every valid part and an interrupted fetch resumes where it stopped; a part's CDS job id
waits in ``<hash>.job`` meanwhile, so a re-run picks a queued job up instead of queueing the
request again.
"""

from __future__ import annotations

import json
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import Callable

from rlhab.store import Store, atomic_path, atomic_write_json, atomic_write_text, sha256_file, utc_now
from rlhab.winds.era5.credentials import Redactor, rc_path
from rlhab.winds.era5.errors import CdsCredentialsError, CdsError, CdsRefusedError
from rlhab.winds.era5.merge import BadDelivery, check_part, open_nc, tidy
from rlhab.winds.era5.request import CACHE_PARTS, DATASET, LIMITS_FILE, Era5Part


def make_client(url: str, key: str, *, progress: bool, retries: int, retry_wait_s: float, log: Callable[[str], None]):
    """The real cdsapi client, with its messages routed to `log` (redacted) and debug dropped.

    The client's debug messages print the key, so they are discarded, never logged. Its
    `retrieve` only submits (wait_until_complete=False): `_job` records the job id first.
    """
    import cdsapi

    redact = Redactor(key)

    def relay(*args, **_kwargs) -> None:
        if not args:
            return
        msg = str(args[0])
        if len(args) > 1:
            try:
                msg = msg % args[1:]
            except (TypeError, ValueError):
                msg = " ".join(str(a) for a in args)
        log(redact(msg))

    with warnings.catch_warnings(record=True) as caught:  # start-up warnings become log lines
        warnings.simplefilter("always")
        client = cdsapi.Client(
            url=url,
            key=key,
            quiet=True,
            progress=progress,
            retry_max=retries + 1,
            sleep_max=retry_wait_s,
            delete=False,
            wait_until_complete=False,
            info_callback=relay,
            warning_callback=relay,
            error_callback=relay,
            debug_callback=lambda *a, **k: None,
        )
    for w in caught:
        relay(f"cdsapi: {w.message}")
    return client


def era5_cache_dir(store: Store) -> Path:
    return store.root.joinpath(*CACHE_PARTS)


def remember_max_fields(store: Store, name: str, limit: int) -> None:
    """Record that requests of `limit` fields worked for dataset `name` (read by `learned_max_fields`),
    so that a rerun, into the store or to --out FILE, asks for the same parts and finds them cached."""
    path = era5_cache_dir(store) / LIMITS_FILE
    try:
        known = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        known = {}
    known = known if isinstance(known, dict) else {}
    if known.get(name) != limit:
        atomic_write_json(path, {**known, name: int(limit)})


def unzip_delivery(path: Path) -> None:
    """Replace a zipped delivery by one netCDF file merging its members (in place)."""
    import xarray as xr

    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".unzip-") as tmp:
        try:
            with zipfile.ZipFile(path) as zf:
                members = [m for m in zf.namelist() if m.endswith(".nc")]
                if not members:
                    raise BadDelivery("a zip without netCDF files")
                files = []
                for i, m in enumerate(sorted(members)):
                    target = Path(tmp) / f"{i}.nc"  # never a member's own name: no path games
                    with zf.open(m) as src, open(target, "wb") as dst:
                        while block := src.read(1 << 20):
                            dst.write(block)
                    files.append(target)
        except (zipfile.BadZipFile, OSError, EOFError) as err:
            raise BadDelivery(f"a damaged zip ({type(err).__name__})") from None
        try:
            merged = xr.merge([tidy(open_nc(f)) for f in files], compat="override", join="exact", combine_attrs="drop_conflicts")
        except Exception as err:  # xarray/netCDF raise many types for damaged or inconsistent files
            raise BadDelivery(f"zip members that do not open or merge ({type(err).__name__})") from None
        merged.to_netcdf(path, engine="netcdf4")


def _sidecar(path: Path) -> Path:
    return path.with_suffix(".json")


def cached_part(cache: Path, part: Era5Part) -> Path | None:
    """The cached file of `part` if it is complete (sidecar agrees on request and sha256)."""
    path = cache / f"{part.key()}.nc"
    side = _sidecar(path)
    if not (path.is_file() and side.is_file()):
        return None
    try:
        info = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(info, dict) or info.get("request") != part.request() or info.get("sha256") != sha256_file(path):
        return None
    return path


def _http_error(err, part_label: str, retries: int, redact: Redactor) -> CdsError:
    resp = getattr(err, "response", None)
    status = getattr(resp, "status_code", None)
    says = ""
    if resp is not None:
        try:
            body = resp.json()
            says = ": ".join(str(body[k]) for k in ("title", "detail") if isinstance(body, dict) and body.get(k))
        except ValueError:
            says = ""
        says = says or str(getattr(resp, "reason", "") or "")
    says = redact(" ".join(says.split()))
    low = says.lower()
    if status == 401:
        return CdsCredentialsError(
            f"the Climate Data Store rejected the API key (HTTP 401{': ' + says if says else ''}); check 'key:' in "
            f"{rc_path()} or CDSAPI_KEY: it must be the personal access token from your CDS profile page"
        )
    if status in (400, 403, 413) and ("cost" in low or "too large" in low):
        return CdsRefusedError(f"the Climate Data Store refused {part_label} as too large (HTTP {status}: {says})")
    if status == 403 and "licen" in low:
        return CdsError(
            f"the Climate Data Store wants the dataset licence accepted (HTTP 403: {says}); accept the terms of use "
            f"on the {DATASET} page (Download tab) while logged in, then run again"
        )
    if status is not None and status >= 500:
        return CdsError(
            f"the Climate Data Store answered HTTP {status} for {part_label} after {retries + 1} tries ({says}); "
            "finished parts are kept: run the same command again later to resume"
        )
    return CdsError(f"the Climate Data Store refused {part_label} (HTTP {status}: {says})")


def _job(client, part: Era5Part, job_file: Path, label: str, log: Callable[[str], None]):
    """The CDS job of a part: the one an interrupted run left queued, or a new submission.

    A month's parts can wait hours in the CDS queue; remembering the job id (in ``<key>.job``)
    lets a re-run pick a submitted job up instead of queueing the request again.
    """
    import requests

    if job_file.is_file():
        job_id = job_file.read_text(encoding="utf-8").strip()
        try:
            remote = client.client.get_remote(job_id)  # the datastores client inside cdsapi's
            log(f"{label}: picking up CDS job {job_id} from an earlier run")
            return remote
        except requests.HTTPError as err:
            if getattr(err.response, "status_code", None) not in (404, 410):
                raise
            job_file.unlink(missing_ok=True)  # expired or deleted on the server: submit again
    remote = client.retrieve(DATASET, part.request())  # submitted, not waited on (wait_until_complete=False)
    atomic_write_text(job_file, remote.request_id)
    return remote


def fetch_part(
    client, part: Era5Part, cache: Path, *, attempts: int, retries: int, redact: Redactor, log: Callable[[str], None], label: str
) -> tuple[Path, bool]:
    """(cached file, whether it was downloaded now) for one part; reuses a valid cached copy."""
    import requests
    from ecmwf.datastores.processing import DownloadError, LinkError, ProcessingFailedError

    found = cached_part(cache, part)
    if found is not None:
        return found, False
    final = cache / f"{part.key()}.nc"
    job_file = final.with_suffix(".job")
    problem = ""
    for attempt in range(1, attempts + 1):
        try:
            with atomic_path(final, suffix=".download") as tmp:
                _job(client, part, job_file, label, log).download(str(tmp))
                if zipfile.is_zipfile(tmp):
                    log(f"{label}: unpacking a zipped delivery")
                    unzip_delivery(tmp)
                check_part(tmp, part)
            atomic_write_json(
                _sidecar(final),
                {"request": part.request(), "sha256": sha256_file(final), "bytes": final.stat().st_size, "downloaded": utc_now(), "dataset": DATASET},
            )
            job_file.unlink(missing_ok=True)
            return final, True
        except (BadDelivery, DownloadError, AssertionError) as err:  # multiurl asserts on a size mismatch
            job_file.unlink(missing_ok=True)  # that job's result is bad: the next attempt asks anew
            problem = redact(str(err).splitlines()[0] if str(err) else type(err).__name__)
            log(f"{label}: bad delivery ({problem}); attempt {attempt}/{attempts}")
        except requests.HTTPError as err:
            raise _http_error(err, label, retries, redact) from None
        except ProcessingFailedError as err:
            job_file.unlink(missing_ok=True)
            raise CdsError(f"the Climate Data Store job for {label} failed: {redact(' '.join(str(err).split()))}") from None
        except LinkError:
            raise CdsError(f"the Climate Data Store sent a reply without the links a job needs, for {label}") from None
        except (requests.ConnectionError, requests.Timeout, requests.exceptions.ChunkedEncodingError) as err:
            raise CdsError(
                f"cannot reach the Climate Data Store at {client.url} ({type(err).__name__}) after {retries + 1} tries; "
                "finished parts are kept: run again to resume"
            ) from None
    raise CdsError(f"{label}: the Climate Data Store's deliveries were unusable {attempts} times ({problem}); run again to retry")
