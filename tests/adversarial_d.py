"""An adversarial pass over issue 24's region and planner classes: 2 (geometry by content), 5 (plans),
6 (no room), 7 (vertex and file bounds), 9a/9b (deep GeoJSON, a full disk), 10c (type errors), 12.

Run by hand or from .ci/run (pytest does not collect it): ``python tests/adversarial_d.py``. Each
attempt runs the real `rlhab` executable (beside sys.executable) in a fresh RLHAB_HOME with a time
limit, and records the child's peak memory (wait4's ru_maxrss). An attempt is "refused cleanly"
when it exits 2 with one ``error:`` line and its own check holds (no run folder left behind, ...),
"held" when a valid command exits 0 and its check holds, a "traceback" on any other exit or a
Python traceback, a "hang" past the limit, "over memory" past MEMORY_LIMIT_MB. It prints one line
per attempt, the counts and the worst refused case's peak memory, and exits 1 on anything but
refused cleanly or held.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(tempfile.mkdtemp(prefix="rlhab-adv-d-"))
HOME = ROOT / "home"
RLHAB = str(Path(sys.executable).with_name("rlhab"))
TIMEOUT_S = float(os.environ.get("ADV_TIMEOUT_S", "240"))
MEMORY_LIMIT_MB = 2048
COUNTS = {"attempts": 0, "refused cleanly": 0, "held": 0, "tracebacks": 0, "hangs": 0, "over memory": 0, "wrong": 0}
WORST: list = [0.0, ""]  # peak MB of the worst refused case, its label
TINY = ["-n", "2", "--set", "episode.steps=60", "--set", "agents=3"]
CENTRE = ["--set", "region.center_lat=34", "--set", "region.center_lon=-106"]
POLY = ["--set", "region.shape=polygon", *CENTRE]


def run(argv: list[str], cwd: Path) -> tuple[int | None, str, float]:
    """(exit status or None on a hang, output, peak MB) of `rlhab ARGV` in `cwd`."""
    env = {**os.environ, "RLHAB_HOME": str(HOME), "OMP_NUM_THREADS": "1", "COLUMNS": "200"}
    with tempfile.TemporaryFile() as out:
        proc = subprocess.Popen([RLHAB, *map(str, argv)], cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                proc.kill()
                _, status, usage = os.wait4(proc.pid, 0)
                proc.returncode = None
                out.seek(0)
                return None, out.read().decode("utf-8", "replace"), usage.ru_maxrss / 1024
            time.sleep(0.05)
        out.seek(0)
        return os.waitstatus_to_exitcode(status), out.read().decode("utf-8", "replace"), usage.ru_maxrss / 1024


def attempt(label: str, argv: list[str], check=lambda out: True, expect: str = "refuse", cwd: Path | None = None) -> None:
    COUNTS["attempts"] += 1
    code, out, peak_mb = run(argv, cwd or ROOT)
    errors = [ln for ln in out.splitlines() if ln.startswith("error:")]
    try:
        checked = check(out)
    except Exception as err:  # a check that cannot run counts against the attempt
        checked, out = False, out + f" [check raised {err!r}]"
    if code is None:
        outcome = "hangs"
    elif "Traceback" in out or code not in (0, 2):
        outcome = "tracebacks"
    elif peak_mb > MEMORY_LIMIT_MB:
        outcome = "over memory"
    elif expect == "refuse" and code == 2 and len(errors) == 1 and checked:
        outcome = "refused cleanly"
        if peak_mb > WORST[0]:
            WORST[:] = [peak_mb, label]
    elif expect == "ok" and code == 0 and checked:
        outcome = "held"
    else:
        outcome = "wrong"
    COUNTS[outcome] += 1
    last = (errors or [ln for ln in out.strip().splitlines() if ln.strip()][-1:] or [""])[-1]
    print(f"{outcome:16s} {peak_mb:7.0f} MB  {label}: {' '.join(last.split())[:170]}", flush=True)


def fresh() -> Path:
    """A run folder no attempt has used: one attempt's leftovers never decide another's outcome."""
    return ROOT / f"run-{COUNTS['attempts']}"


def absent(path: Path):
    return lambda out: not path.exists()


def polygon_file(path: Path, coords, kind: str = "Polygon") -> Path:
    path.write_text(json.dumps({"type": kind, "coordinates": coords}))
    return path


def ring(n: int, lon0: float, lat0: float, r_deg: float) -> list:
    import numpy as np

    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = np.stack([lon0 + r_deg * np.cos(t), lat0 + r_deg * np.sin(t)], axis=-1).round(9).tolist()
    return pts + [pts[0]]


def geometry_by_content() -> None:
    """Defect 2: an edited file, a relative path reported from elsewhere, a tampered record."""
    work, elsewhere = ROOT / "work", ROOT / "elsewhere"
    work.mkdir()
    elsewhere.mkdir()
    sq = [[-107.0, 33.0], [-105.0, 33.0], [-105.0, 35.0], [-107.0, 35.0], [-107.0, 33.0]]
    polygon_file(work / "r.geojson", [sq])
    geo = [*POLY, "--set", "region.geojson=r.geojson"]
    attempt("greedy run A with a relative GeoJSON path", ["baseline", *TINY, *geo, "--out", "A"], expect="ok", cwd=work)
    polygon_file(work / "r.geojson", [[[-107.0, 33.0], [-104.0, 33.0], [-104.0, 35.0], [-107.0, 35.0], [-107.0, 33.0]]])
    attempt("lookahead run B after editing the file", ["baseline", *TINY, *geo, "--controller", "lookahead", "--out", "B"], expect="ok", cwd=work)
    attempt("report A B from another folder: refused from pairing, one line",
            ["report", "--compare", "baseline", "--runs", work / "A", work / "B", "--out", ROOT / "rep1", "--bootstrap", "200"],
            lambda out: "the region's geometry differs" in " ".join(out.split()) and "area covered" in out, expect="ok", cwd=elsewhere)  # fmt: skip
    (work / "r.geojson").unlink()
    attempt("report A from another folder, the file deleted",
            ["report", "--compare", "baseline", "--runs", work / "A", "--out", ROOT / "rep2", "--bootstrap", "200"], expect="ok", cwd=elsewhere)
    text = (work / "A" / "profile.yaml").read_text()
    (ROOT / "tampered.yaml").write_text(text.replace("-105.0", "-104.5", 1))
    attempt("a run's profile.yaml with a tampered geometry", ["profile", "show", ROOT / "tampered.yaml"],
            lambda out: "does not match its sha256" in out, cwd=elsewhere)
    attempt("a run's profile.yaml reused as --profile, the file gone", ["profile", "show", work / "A" / "profile.yaml"], expect="ok", cwd=elsewhere)


def plans() -> None:
    """Defect 5: plan steps and array sizes."""
    for setting in (["plan_step_s=0.01"], ["plan_step_s=1e-300"], ["horizon_h=48", "plan_step_s=1"], ["plan_step_s=0"],
                    ["plan_step_s=-5"], ["plan_step_s=nan"], ["plan_step_s=inf"], ["horizon_h=1e308"], ["horizon_h=48", "plan_step_s=59"],
                    ["altitudes=64", "segments=4"], ["altitudes=17", "segments=3"]):  # fmt: skip
        out = fresh()
        sets = [a for s in setting for a in ("--set", f"baseline.lookahead.{s}")]
        attempt(f"lookahead {' '.join(setting)}", ["baseline", *TINY, "--controller", "lookahead", *sets, "--out", out], absent(out))
    attempt("lookahead horizon_h=48 plan_step_s=60 (the largest allowed)",
            ["profile", "show", "--set", "baseline.lookahead.horizon_h=48", "--set", "baseline.lookahead.plan_step_s=60"], expect="ok")
    attempt("lookahead team, 64 agents, 4 episodes",
            ["baseline", "-n", "4", "--set", "episode.steps=60", "--set", "agents=64", "--controller", "lookahead",
             "--set", "baseline.lookahead.objective=team", "--out", ROOT / "team64"], expect="ok")  # fmt: skip


def no_room() -> None:
    """Defect 6: regions with (almost) no room, refused before any run folder exists."""
    d = 1.0 / 111.195
    for width in (1e-8, 1e-9):
        west = [[30, -110], [40, -110], [40, -106 - width], [30, -106 - width]]
        east = [[30, -106], [40, -106], [40, -100], [30, -100]]
        out = fresh()
        attempt(f"circle, zones leaving a {width:g} deg strip", ["baseline", *TINY, *CENTRE, "--set", f"region.no_fly={json.dumps([west, east])}", "--out", out], absent(out))
    big = [[-110, 30], [-100, 30], [-100, 40], [-110, 40], [-110, 30]]
    for km in (2, 10):  # 2 km: 4.7e-5 of the disc's draws are free, refused; 10 km: 1.4e-3, flown
        r = km / 2 * d
        hole = [[-106 - r, 34 - r], [-106 + r, 34 - r], [-106 + r, 34 + r], [-106 - r, 34 + r], [-106 - r, 34 - r]]
        zone = polygon_file(ROOT / f"hole{km}.geojson", [big, hole])
        out = ROOT / f"hole-run-{km}"
        attempt(f"circle, a zone leaving a {km} km hole", ["baseline", *TINY, *CENTRE, "--set", f"region.no_fly={zone}", "--out", out],
                absent(out) if km == 2 else lambda o: out.exists(), expect="refuse" if km == 2 else "ok")
    for size in (1e-9, 1e-6, 1e-3 / 2):
        tri = [[34, -106], [34, -106 + size], [34 + size, -106]]
        out = fresh()
        attempt(f"a polygon {size:g} deg across", ["baseline", *TINY, *POLY, "--set", f"region.polygon={json.dumps(tri)}", "--out", out], absent(out))
    out = fresh()
    square = [[33, -107], [33, -105], [35, -105], [35, -107]]
    attempt("a polygon and a zone covering it", ["baseline", *TINY, *POLY, "--set", f"region.polygon={json.dumps(square)}",
                                                 "--set", f"region.no_fly={json.dumps([[[32, -108], [32, -104], [36, -104], [36, -108]]])}", "--out", out], absent(out))  # fmt: skip
    out = fresh()
    attempt("a circle and a zone covering it", ["baseline", *TINY, *CENTRE, "--set", f"region.no_fly={json.dumps([[[30, -110], [40, -110], [40, -100], [30, -100]]])}", "--out", out], absent(out))


def vertex_bounds() -> None:
    """Defect 7: one vertex bound over every source, a file-size cap checked before reading."""
    sparse = ROOT / "sparse.geojson"
    with open(sparse, "wb") as fh:
        fh.truncate(300 * 2**20)  # a 300 MB file, no disk used
    real = ROOT / "17mb.geojson"
    with open(real, "w") as fh:
        fh.write('{"type": "Polygon", "coordinates": [[' + ",".join(["[-106.0, 34.0]"] * 1_200_000) + "]]}")
    over = polygon_file(ROOT / "over.geojson", [ring(100_001, -106.0, 34.0, 1.0)])
    half = polygon_file(ROOT / "half.geojson", [ring(60_000, -106.0, 34.0, 1.0)])
    halfz = polygon_file(ROOT / "halfz.geojson", [ring(60_000, -106.0, 34.0, 0.2)])
    for label, key, path in (("a 300 MB sparse GeoJSON outline", "geojson", sparse), ("a 17 MB GeoJSON outline", "geojson", real),
                             ("a 100,001-vertex GeoJSON outline", "geojson", over), ("a 300 MB sparse no-fly file", "no_fly", sparse),
                             ("a 100,001-vertex no-fly file", "no_fly", over)):  # fmt: skip
        shape = POLY if key == "geojson" else CENTRE
        attempt(label, ["profile", "show", *shape, "--set", f"region.{key}={path}"])
    attempt("60,000 + 60,000 vertices, outline and zone", ["profile", "show", *POLY, "--set", f"region.geojson={half}", "--set", f"region.no_fly={halfz}"],
            lambda out: "together" in out)
    attempt("a 60,000-vertex outline alone", ["profile", "show", *POLY, "--set", f"region.geojson={half}"], expect="ok")


def nesting_and_words() -> None:
    """Defects 9a, 10c and 12."""
    cases = {
        "deep.geojson": '{"type":"Polygon","coordinates":' + "[" * 200_000 + "]" * 200_000 + "}",
        "deepfc.geojson": '{"type":"FeatureCollection","features":[' * 5000 + "]}" * 5000,
        "deeppos.geojson": '{"type":"Polygon","coordinates":[[' + "[" * 70 + "1" + "]" * 70 + "]]}",
        "deepprops.geojson": '{"type":"Feature","properties":' + "[" * 200_000 + "]" * 200_000 + ',"geometry":null}',
    }
    for name, text in cases.items():
        (ROOT / name).write_text(text)
        attempt(f"GeoJSON {name}", ["profile", "show", *POLY, "--set", f"region.geojson={ROOT / name}"])
    for key, value in (("region.no_fly", "7"), ("region.polygon", "7"), ("region", "7"), ("region.geojson", "7"), ("region.no_fly", "true"),
                       ("episode.altitude_km", "x"), ("qmix.hidden_sizes", "7"), ("baseline.lookahead", "7"), ("region.no_fly", "[7]"),
                       ("region.no_fly", "{a: 1}")):  # fmt: skip
        attempt(f"--set {key}={value}", ["profile", "show", "--set", f"{key}={value}"], lambda out: "tuple[" not in out and "dict[" not in out)
    mixed = [[33, -107], [33, 255], [35, -105], [35, 253]]
    attempt("a polygon mixing -105 and 255", ["profile", "show", *POLY, "--set", f"region.polygon={json.dumps(mixed)}"], expect="ok")
    attempt("a polygon mixing forms, flown", ["baseline", *TINY, *POLY, "--set", f"region.polygon={json.dumps(mixed)}", "--out", ROOT / "mixed"], expect="ok")


def full_disk() -> None:
    """Defect 9b, in-process (a fake full file system cannot reach a child): the embedded winds'
    build fails as HDF5 does, statvfs reports 0 bytes free."""
    from types import SimpleNamespace

    import xarray as xr
    from typer.testing import CliRunner

    from rlhab.cli.main import app
    from rlhab.winds import layout

    COUNTS["attempts"] += 1
    real_to_netcdf, real_statvfs = xr.Dataset.to_netcdf, layout.os.statvfs

    def to_netcdf(self, path, *a, **kw):
        raise RuntimeError("NetCDF: HDF error")

    xr.Dataset.to_netcdf = to_netcdf
    layout.os.statvfs = lambda p: SimpleNamespace(f_bavail=0, f_frsize=4096)
    os.environ["RLHAB_HOME"] = str(ROOT / "full-home")
    try:
        r = CliRunner().invoke(app, ["baseline", *TINY, "--out", ROOT / "full-run"])
    finally:
        xr.Dataset.to_netcdf, layout.os.statvfs = real_to_netcdf, real_statvfs
    lines = r.stderr.strip().splitlines()
    ok = r.exit_code == 2 and len(lines) == 1 and "the disk is full" in lines[0] and "datasets" in lines[0] and not (ROOT / "full-run").exists()
    outcome = "tracebacks" if r.exception is not None and not isinstance(r.exception, SystemExit) else "refused cleanly" if ok else "wrong"
    COUNTS[outcome] += 1
    print(f"{outcome:16s}       -     embedded winds on a full disk: {(lines or [''])[-1][:170]}", flush=True)


def main() -> int:
    try:
        for part in (geometry_by_content, plans, no_room, vertex_bounds, nesting_and_words, full_disk):
            part()
    finally:
        shutil.rmtree(ROOT, ignore_errors=True)
    print(f"adversarial pass d (issue 24: 2, 5, 6, 7, 9a, 9b, 10c, 12): {COUNTS['attempts']} attempts, "
          f"{COUNTS['refused cleanly']} refused cleanly, {COUNTS['held']} held, {COUNTS['tracebacks']} tracebacks, "
          f"{COUNTS['hangs']} hangs, {COUNTS['over memory']} over memory, {COUNTS['wrong']} wrong; "
          f"worst refused case: {WORST[0]:.0f} MB peak ({WORST[1]})")  # fmt: skip
    return 0 if COUNTS["attempts"] == COUNTS["refused cleanly"] + COUNTS["held"] else 1


if __name__ == "__main__":
    sys.exit(main())
