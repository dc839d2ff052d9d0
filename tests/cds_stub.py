"""A stand-in for the new Climate Data Store API on 127.0.0.1, spoken to by the real cdsapi client.

It serves the endpoints cdsapi 0.7 (through ecmwf-datastores-client) calls for a retrieve:

    GET  /api/catalogue/v1/messages                          (client start-up)
    GET  /api/retrieve/v1/processes/<dataset>                (the process)
    POST /api/retrieve/v1/processes/<dataset>/execution      (submit: 201 + a monitor link)
    GET  /api/retrieve/v1/jobs/<id>                          (status; then the results link)
    GET  /api/retrieve/v1/jobs/<id>/results                  (the asset: href, file:size, type)
    HEAD/GET /download/<id>.nc|.zip                          (the file; Range requests honoured)

The retrieve endpoints want the ``PRIVATE-TOKEN`` header to equal `key` (else 401). Each job
gets a small netCDF file in the new CDS layout (valid_time, pressure_level, latitude descending,
longitude, number, expver) for exactly the request's area, days, hours, levels and variables,
with winds given by formulas a test can check by hand (`expected_uv`).

Faults a test can ask for: `max_fields` (the per-request field limit: bigger requests get the
CDS's 403 "cost limits exceeded" and are counted in `refused`; change it at any time), `fail_next(kind, status, times)` (5xx replies on an endpoint), `truncate_next`
(deliveries whose file is cut short, sizes consistent), `drop_next` (the connection closes
half-way through the body; Content-Length says the whole), `zip_deliveries` (a zip of two
netCDF files, as the CDS sometimes sends even when unarchived was asked).

Run it by hand for a walk-through: ``python tests/cds_stub.py --port 8765``.
"""

from __future__ import annotations

import io
import json
import re
import tempfile
import threading
import uuid
import zipfile
from http.server import BaseHTTPRequestHandler
from pathlib import Path

import numpy as np
import pytest

from loopback_helpers import LoopbackServer, send_file

DATASET = "reanalysis-era5-pressure-levels"
SHORT = {"u_component_of_wind": "u", "v_component_of_wind": "v", "geopotential": "z", "temperature": "t"}


def level_height_km(p_hpa) -> np.ndarray:
    """Heights of the stub's pressure levels: standard atmosphere + 250 m (a warm July column)."""
    from rlhab.winds.atmosphere import altitude_km

    return altitude_km(np.asarray(p_hpa, dtype=np.float64) * 100.0) + 0.25


def expected_uv(t_h, p_hpa, lat, lon) -> tuple[np.ndarray, np.ndarray]:
    """The stub's winds (m/s): July-like westerlies below ~18.6 km, easterlies above.

    u = 9 tanh((18.6 - h) / 1.6) + 0.1 (lat - 35),  v = 2 sin(2 pi (h - 15) / 5 + 2 pi t_h / 96) + 0.05 (lon + 106.6)
    with h the level's height in km and t_h hours since the month began.
    """
    h = level_height_km(p_hpa)
    u = 9.0 * np.tanh((18.6 - h) / 1.6) + 0.1 * (np.asarray(lat) - 35.0)
    v = 2.0 * np.sin(2 * np.pi * (h - 15.0) / 5.0 + 2 * np.pi * np.asarray(t_h) / 96.0) + 0.05 * (np.asarray(lon) + 106.6)
    return u, v


def request_fields(req: dict) -> int:
    return len(req["variable"]) * len(req["pressure_level"]) * len(req["day"]) * len(req["time"])


def era5_netcdf(req: dict, variables: list[str] | None = None) -> bytes:
    """The netCDF bytes the stub delivers for a request (optionally only some short names)."""
    import xarray as xr

    from rlhab.winds.atmosphere import G0_MPS2, temperature_k

    n, w, s, e = (float(x) for x in req["area"])
    lat = np.round(np.arange(n, s - 1e-9, -0.25), 4)
    lon = np.round(np.arange(w, e + 1e-9, 0.25), 4)
    year, month = int(req["year"][0]), int(req["month"][0])
    times = np.array(
        [np.datetime64(f"{year:04d}-{month:02d}-{int(d):02d}T{t}", "ns") for d in req["day"] for t in req["time"]]
    )
    p = np.array([float(x) for x in req["pressure_level"]])
    t_h = ((times - np.datetime64(f"{year:04d}-{month:02d}-01T00:00", "ns")) / np.timedelta64(1, "h"))[:, None, None, None]
    pp, la, lo = p[None, :, None, None], lat[None, None, :, None], lon[None, None, None, :]
    shape = (len(times), len(p), len(lat), len(lon))
    u, v = expected_uv(t_h, pp, la, lo)
    h = np.broadcast_to(level_height_km(pp), shape)
    values = {"u": u, "v": v, "z": h * 1000.0 * G0_MPS2, "t": temperature_k(h)}
    short = [SHORT[x] for x in req["variable"]]
    if variables is not None:
        short = [x for x in short if x in variables]
    dims = ("valid_time", "pressure_level", "latitude", "longitude")
    ds = xr.Dataset(
        {k: (dims, np.broadcast_to(values[k], shape).astype(np.float32)) for k in short},
        coords={
            "valid_time": times,
            "pressure_level": ("pressure_level", p, {"units": "hPa"}),
            "latitude": ("latitude", lat, {"units": "degrees_north"}),
            "longitude": ("longitude", lon, {"units": "degrees_east"}),
            "number": 0,
            "expver": ("valid_time", np.array(["0001"] * len(times))),
        },
        attrs={"GRIB_centre": "ecmf", "institution": "European Centre for Medium-Range Weather Forecasts (stand-in)"},
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "data.nc"
        ds.to_netcdf(path, engine="netcdf4")
        return path.read_bytes()


class CdsStub(LoopbackServer):
    """The stand-in server. `start()` binds 127.0.0.1 on a free port; `stop()` shuts it down."""

    def __init__(self, key: str = "stub-token-7f3a9c", max_fields: int | None = None, port: int = 0):
        super().__init__(port)
        self.key = key
        self.max_fields = max_fields
        self.zip_deliveries = False
        self.truncate_next = 0
        self.drop_next = 0
        self._fail: dict[str, list[int | None]] = {}
        self.jobs: dict[str, dict] = {}
        self.executions: list[dict] = []  # every accepted request body, in order
        self.refused: list[int] = []  # the fields of every request refused for the cost limit, in order
        self.hits: list[tuple[str, str, str]] = []  # (method, path, Range header)
        self._lock = threading.Lock()

    # ---- control ---------------------------------------------------------------------------
    def fail_next(self, kind: str, status: int = 503, times: int = 1, after: int = 0) -> None:
        """Of the next hits of `kind` (process, execution, job, results, download), let `after`
        through, then answer `times` of them with `status`."""
        with self._lock:
            self._fail.setdefault(kind, []).extend([None] * after + [status] * times)

    def clear_faults(self) -> None:
        with self._lock:
            self._fail.clear()
            self.truncate_next = self.drop_next = 0

    @property
    def url(self) -> str:
        return f"{self.base}/api"

    def handler(self) -> type[BaseHTTPRequestHandler]:
        stub = self

        class Handler(_Handler):
            server_stub = stub

        return Handler

    # ---- used by the handler ----------------------------------------------------------------
    def take_fault(self, kind: str) -> int | None:
        with self._lock:
            queue = self._fail.get(kind)
            return queue.pop(0) if queue else None

    def new_job(self, request: dict) -> str:
        jid = uuid.uuid4().hex
        with self._lock:
            truncate = self.truncate_next > 0
            self.truncate_next -= truncate
            self.executions.append(request)
        if self.zip_deliveries:
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w") as zf:
                zf.writestr("data_stream-oper_stepType-instant.nc", era5_netcdf(request, ["u", "v"]))
                zf.writestr("data_stream-oper_stepType-instant-2.nc", era5_netcdf(request, ["z", "t"]))
            body, ext, mime = buf.getvalue(), "zip", "application/zip"
        else:
            body, ext, mime = era5_netcdf(request), "nc", "application/netcdf"
        if truncate:
            body = body[: len(body) // 2]
        with self._lock:
            self.jobs[jid] = {"request": request, "body": body, "file": f"{jid}.{ext}", "type": mime}
        return jid


class _Handler(BaseHTTPRequestHandler):
    server_stub: CdsStub

    def log_message(self, *args) -> None:  # quiet
        pass

    # ---- helpers ---------------------------------------------------------------------------
    def _json(self, status: int, obj) -> None:
        body = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _base(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def _authorised(self) -> bool:
        if self.headers.get("PRIVATE-TOKEN") == self.server_stub.key:
            return True
        self._json(401, {"type": "unauthorized", "title": "Authentication failed", "detail": "Invalid or missing API token", "status": 401})
        return False

    def _fault(self, kind: str) -> bool:
        status = self.server_stub.take_fault(kind)
        if status is None:
            return False
        self._json(status, {"title": "Service temporarily unavailable", "detail": "stand-in fault", "status": status})
        return True

    def _job_json(self, jid: str, status: str) -> dict:
        api = f"{self._base()}/api/retrieve/v1"
        return {
            "processID": DATASET,
            "type": "process",
            "jobID": jid,
            "status": status,
            "created": "2024-10-01T00:00:00.000000",
            "updated": "2024-10-01T00:00:01.000000",
            "metadata": {"request": {"ids": self.server_stub.jobs[jid]["request"]}},
            "links": [
                {"href": f"{api}/jobs/{jid}", "rel": "self" if status != "accepted" else "monitor", "type": "application/json"},
                {"href": f"{api}/jobs/{jid}/results", "rel": "results"},
            ],
        }

    # ---- verbs -----------------------------------------------------------------------------
    def do_HEAD(self) -> None:
        self._file(head=True)

    def do_GET(self) -> None:
        stub = self.server_stub
        path = self.path.split("?")[0]
        stub.hits.append(("GET", path, self.headers.get("Range", "")))
        if path == "/api/catalogue/v1/messages":
            return self._json(200, {"messages": []})
        if path.startswith("/download/"):
            return self._file(head=False)
        if not path.startswith("/api/retrieve/v1/") or not self._authorised():
            return None if path.startswith("/api/retrieve/v1/") else self._json(404, {"title": "not found"})
        m = re.fullmatch(r"/api/retrieve/v1/processes/([\w-]+)", path)
        if m:
            if self._fault("process"):
                return None
            if m.group(1) != DATASET:
                return self._json(404, {"title": "Process not found", "detail": m.group(1)})
            return self._json(200, {"id": DATASET, "title": "ERA5 hourly data on pressure levels (stand-in)", "links": []})
        m = re.fullmatch(r"/api/retrieve/v1/jobs/(\w+)(/results)?", path)
        if m and m.group(1) in stub.jobs:
            jid = m.group(1)
            if m.group(2):
                if self._fault("results"):
                    return None
                job = stub.jobs[jid]
                return self._json(200, {"asset": {"value": {"type": job["type"], "href": f"{self._base()}/download/{job['file']}", "file:size": len(job["body"])}}})
            if self._fault("job"):
                return None
            return self._json(200, self._job_json(jid, "successful"))
        return self._json(404, {"title": "not found", "detail": path})

    def do_POST(self) -> None:
        stub = self.server_stub
        path = self.path.split("?")[0]
        stub.hits.append(("POST", path, ""))
        body = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))) or b"{}")
        m = re.fullmatch(r"/api/retrieve/v1/processes/([\w-]+)/execution", path)
        if not m:
            return self._json(404, {"title": "not found"})
        if not self._authorised() or self._fault("execution"):
            return None
        request = body.get("inputs", {})
        if stub.max_fields is not None and request_fields(request) > stub.max_fields:
            with stub._lock:
                stub.refused.append(request_fields(request))
            return self._json(403, {"type": "cost limits exceeded", "title": "cost limits exceeded", "detail": "Your request is too large, please reduce your selection.", "status": 403})
        jid = stub.new_job(request)
        self._json(201, self._job_json(jid, "accepted"))

    def _file(self, head: bool) -> None:
        stub = self.server_stub
        name = self.path.split("?")[0].removeprefix("/download/")
        job = next((j for j in stub.jobs.values() if j["file"] == name), None)
        if job is None:
            return self._json(404, {"title": "not found"})
        if not head and self._fault("download"):
            return None
        with stub._lock:
            drop = not head and stub.drop_next > 0
            stub.drop_next -= drop
        send_file(self, job["body"], job["type"], head=head, drop=drop)



@pytest.fixture()
def cds(tmp_path, monkeypatch):
    """A running stand-in CDS; the client finds it through CDSAPI_URL / CDSAPI_KEY only."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # no real ~/.cdsapirc can leak in
    monkeypatch.delenv("CDSAPI_RC", raising=False)
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "rlhab"))
    with CdsStub() as stub:
        monkeypatch.setenv("CDSAPI_URL", stub.url)
        monkeypatch.setenv("CDSAPI_KEY", stub.key)
        yield stub


if __name__ == "__main__":
    import argparse
    import time

    ap = argparse.ArgumentParser(description="stand-in Climate Data Store on 127.0.0.1")
    ap.add_argument("--port", type=int, default=8765)
    ap.add_argument("--key", default="stub-token-7f3a9c")
    ap.add_argument("--max-fields", type=int, default=6000)
    args = ap.parse_args()
    stub = CdsStub(key=args.key, max_fields=args.max_fields, port=args.port).start()
    print(f"CDSAPI_URL={stub.url} CDSAPI_KEY={args.key}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        stub.stop()
