"""An adversarial pass over issue 10's classes 5, 6, 7 (fetch), 9, 10 (fetch/winds) and 11, through the CLI.

Run by hand or from .ci/run (pytest does not collect it): ``python tests/adversarial_b.py``.
Each attempt is a command a hostile or careless user could type; it prints one line per attempt
and the counts: attempts, held (exit 0 where that is right), refused cleanly (exit 2, one
``error:`` line, no secret in the output), and failures (a traceback, a leaked secret, or exit 0
where a refusal was due).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from typer.testing import CliRunner

ROOT = Path(tempfile.mkdtemp(prefix="rlhab-adv-b-"))
os.environ["RLHAB_HOME"] = str(ROOT / "home")
os.environ["HOME"] = str(ROOT / "userhome")
os.environ.pop("CDSAPI_RC", None)

from cds_stub import CdsStub  # noqa: E402
from igra2_helpers import write_month  # noqa: E402
from tiny import tiny_set_args  # noqa: E402
from rlhab.cli.main import app  # noqa: E402

runner = CliRunner()
counts = {"attempts": 0, "held": 0, "refused cleanly": 0, "tracebacks": 0, "leaked a secret": 0, "wrongly accepted": 0}
SECRETS: list[str] = []


def attempt(label: str, args: list[str], expect: str = "refuse") -> None:
    """Run `rlhab ARGS`; expect 'refuse' (exit 2, one error line) or 'ok' (exit 0)."""
    counts["attempts"] += 1
    result = runner.invoke(app, args)
    out = result.output
    if result.exception is not None and not isinstance(result.exception, SystemExit) or "Traceback" in out:
        outcome = "tracebacks"
    elif any(s in out for s in SECRETS):
        outcome = "leaked a secret"
    elif result.exit_code == 2 and sum(ln.startswith("error: ") for ln in result.stderr.splitlines()) == 1:
        outcome = "refused cleanly" if expect == "refuse" else "wrongly accepted"
    elif result.exit_code == 0:
        outcome = "held" if expect == "ok" else "wrongly accepted"
    else:
        outcome = "tracebacks"
    counts[outcome] += 1
    last = (result.stderr.strip().splitlines() or [out.strip().splitlines()[-1] if out.strip() else ""])[-1]
    print(f"{outcome:16s} {label}: {last[:150]}", flush=True)


def dry(*args: str) -> list[str]:
    return ["fetch-era5", "--month", "7", "--dry-run", *args]


# ---- class 7 (fetch): sizes and ranges, before anything is built --------------------------------------
for hours in ("0-10000000000", "-5-3", "0-23/0", "0-23/-1", "25", "a-b", "", "0-" + "9" * 5000, ",".join(["3"] * 10000) + ",99"):
    attempt(f"--hours {hours[:30]}", dry("--hours", hours))
attempt("--hours 0-23/99999999999 (hour 0 only)", dry("--hours", "0-23/99999999999"), expect="ok")
for area in ("45,-125,25,400", "45,-500,25,-95", "45,-125,25,-95,1", "nan,-125,25,-95", "45,inf,25,-95", "45,100,25,300",
             "25,-125,45,-95", "45,-125,25,-125", "1e308,-125,25,-95", "x,y,z,w", "45,-125.1,44.9,-125"):
    attempt(f"--area {area}", dry("--area", area))
for levels in ("", "150", "150,abc", "0,20", "99999,20", ",".join(str(i) for i in range(1, 1001)) + ",x"):
    attempt(f"--levels {levels[:30]}", dry("--levels", levels))
for year in ("1900", "99999999999999999999", "abc", "-1"):
    attempt(f"--year {year}", dry("--year", year))
attempt("--year 2023,, (empty items are ignored)", dry("--year", "2023,,"), expect="ok")
for band in ("25,15", "nan,25", "0,inf", "1"):
    attempt(f"--band-km {band}", dry("--band-km", band))
for mf in ("0", "-1", "1", "10"):
    attempt(f"--max-fields {mf}", dry("--max-fields", mf))
attempt("--variables u,v,q", dry("--variables", "u,v,q"))
attempt("--month 13", ["fetch-era5", "--month", "13", "--dry-run"])
attempt("--name ../x", dry("--name", "../x"))
attempt("a sane dry run", dry(), expect="ok")
attempt("longitudes in 0-360", dry("--area", "45,235,25,265"), expect="ok")

# ---- classes 9, 10, 11 against the stand-in CDS ----------------------------------------------------------
with CdsStub() as stub:
    small = ["fetch-era5", "--month", "7", "--area", "37,-109,33,-104", "--hours", "0-23/6", "--retries", "1", "--retry-wait-s", "0.01"]
    SECRETS += [stub.key, "pw-4431-secret"]
    os.environ["CDSAPI_KEY"] = stub.key
    for url in ("notaurl", "file:///etc/passwd", "ftp://h/api", "http://", "http://[::1", "javascript:alert(1)", " "):
        os.environ["CDSAPI_URL"] = url
        attempt(f"CDSAPI_URL={url!r}", small)
    rc = ROOT / "userhome" / ".cdsapirc"
    rc.parent.mkdir(parents=True, exist_ok=True)
    os.environ.pop("CDSAPI_URL")
    os.environ.pop("CDSAPI_KEY")
    for url in ("notaurl", f"http://user:{stub.key}@127.0.0.1:9/api", "http://u:pw-4431-secret@127.0.0.1:9/api", "http://u:pw@4431-secret@127.0.0.1:9/api"):
        rc.write_text(f"url: {url}\nkey: {stub.key}\n")
        attempt(f".cdsapirc url {url.replace(stub.key, 'KEY')}", small)
    rc.write_text("url: x\n")
    attempt(".cdsapirc without a key", small)
    rc.write_text(f"url: {stub.url.replace('http://', 'http://u:pw-4431-secret@')}\nkey: wrong-key-xyz\n")
    SECRETS.append("wrong-key-xyz")
    attempt(".cdsapirc with a wrong key and userinfo", small)
    rc.write_text(f"url: {stub.url.replace('http://', 'http://u:pw-4431-secret@')}\nkey: {stub.key}\n")
    stub.max_fields = 900
    attempt("a CDS limit of 900 fields (adapts)", small + ["--name", "adapt"], expect="ok")
    attempt("the same dataset again (starts from what worked)", small + ["--name", "adapt"], expect="ok")
    stub.max_fields = 10  # one day of one variable at 00Z and 12Z is 7 levels x 2 hours = 14 fields
    attempt("a CDS limit below one day of one variable", [*small[:-6], "--hours", "0-23/12", "--retries", "1", "--retry-wait-s", "0.01", "--name", "tiny"])
    stub.max_fields = None
    stub.truncate_next = 99
    attempt("every delivery truncated", small + ["--name", "trunc"])
    stub.truncate_next = 0
    rc.unlink()

# ---- class 6 and 10: sondes, perturbation, store datasets ----------------------------------------------
sondes = ROOT / "sondes"
paths = write_month(sondes, 2023, 7)
good = paths[1].read_bytes()
bad = bytearray(good)
bad[len(bad) // 2 : len(bad) // 2 + 200] = bytes(b ^ 0x5A for b in bad[len(bad) // 2 : len(bad) // 2 + 200])
paths[1].write_bytes(bytes(bad))
attempt("one zip with a broken deflate stream", ["build-synthetic-winds", "--month", "7", "--sondes", str(sondes)], expect="ok")
paths[2].write_bytes(good[:100])
attempt("and one truncated zip", ["build-synthetic-winds", "--month", "7", "--sondes", str(sondes), "--name", "s2"], expect="ok")
(sondes / "junk.zip").write_bytes(os.urandom(3000))
attempt("and one random-bytes zip", ["build-synthetic-winds", "--month", "7", "--sondes", str(sondes), "--name", "s3"], expect="ok")
empty = ROOT / "nosondes"
empty.mkdir()
for p in paths[:3]:
    (empty / p.name).write_bytes(b"PK\x03\x04garbage")
attempt("only broken zips", ["build-synthetic-winds", "--month", "7", "--sondes", str(empty)])
for url in ("file:///etc", "ftp://x/y", "notaurl", "http://"):
    attempt(f"--igra2-url {url}", ["build-synthetic-winds", "--month", "7", "--download", "--igra2-url", url])

import xarray as xr  # noqa: E402

from rlhab.store import Store  # noqa: E402
from rlhab.winds.sources import resolve_wind_path  # noqa: E402

store = Store.default()
src = resolve_wind_path("embedded:sw-us-july", store)
ds = xr.open_dataset(src).load()
for var in ("u", "z"):
    d2 = ds.copy(deep=True)
    d2[var][1, 2, 3, 4] = np.nan
    d2.to_netcdf(ROOT / f"nan-{var}.nc")
    attempt(f"--perturb --from a file with a NaN in {var}", ["build-synthetic-winds", "--perturb", "--from", str(ROOT / f"nan-{var}.nc")])
(ROOT / "trunc.nc").write_bytes(src.read_bytes()[:5000])
attempt("--perturb --from a truncated file", ["build-synthetic-winds", "--perturb", "--from", str(ROOT / "trunc.nc")])
attempt("--perturb --from a missing store dataset", ["build-synthetic-winds", "--perturb", "--from", "store:nope"])

base = ["baseline", "--episodes", "1", "--set", "episode.steps=10", "--set", "agents=2"]
for ext in ("nc", "json"):
    shutil.copy(store.datasets_dir / f"embedded-sw-us-july.{ext}", store.datasets_dir / f"swapped.{ext}")
shutil.copy(store.datasets_dir / "embedded-sw-us-july-truth.nc", store.datasets_dir / "swapped.nc")
attempt("a swapped store dataset", base + ["--set", "winds.forecast=store:swapped"])
for text in ("{broken", "[]", '{"name": "swapped"}', '{"sha256": 5}'):
    (store.datasets_dir / "swapped.json").write_text(text)
    attempt(f"a store manifest {text}", base + ["--set", "winds.forecast=store:swapped"])
emb = store.dataset_path("embedded-sw-us-july")
raw = bytearray(emb.read_bytes())
raw[len(raw) // 3] ^= 0xFF
emb.write_bytes(bytes(raw))
attempt("a tampered embedded default (rebuilt)", base, expect="ok")

# ---- class 5: damaged files rlhab wrote ------------------------------------------------------------------
train_dir = ROOT / "train"
attempt("a tiny training", ["train", "--out", str(train_dir), *tiny_set_args()], expect="ok")
base_dir = ROOT / "base"
attempt("a tiny baseline", ["baseline", "--out", str(base_dir), "--episodes", "2", *tiny_set_args()], expect="ok")
pristine = ROOT / "train-pristine"
shutil.copytree(train_dir, pristine)


def fresh_train() -> Path:
    shutil.rmtree(train_dir)
    shutil.copytree(pristine, train_dir)
    return train_dir


def resume() -> list[str]:
    return ["train", "--resume", str(train_dir), "--steps", "400"]


def evaluate(ck: str = "best") -> list[str]:
    """An evaluation into a folder of its own (a damaged checkpoint is another command's, whose
    folder the ownership check would refuse)."""
    EV_DIRS.append(ROOT / f"ev{len(EV_DIRS)}")
    return ["evaluate", "--run", str(train_dir), "--checkpoint", ck, "--episodes", "1", "--out", str(EV_DIRS[-1])]


EV_DIRS: list[Path] = []


def damage_checkpoint(name: str, change) -> None:
    path = fresh_train() / "checkpoints" / f"{name}.pt"
    if callable(change):
        sd = torch.load(path, weights_only=True)
        change(sd)
        torch.save(sd, path)
    else:
        path.write_bytes(change)


changes = {
    "no spec": lambda sd: sd.pop("spec"),
    "no learner": lambda sd: sd.pop("learner"),
    "no mixer": lambda sd: sd["learner"].pop("mixer"),
    "no optimizer": lambda sd: sd["learner"].pop("optimizer"),
    "other hidden sizes": lambda sd: sd["config"].update(hidden_sizes=[5, 5]),
    "a weight of another shape": lambda sd: sd["learner"]["agent"].update({next(iter(sd["learner"]["agent"])): torch.zeros(2, 2)}),
    "n_agents changed in spec": lambda sd: sd["spec"].update(n_agents=9),
    "spec not a dict": lambda sd: sd.update(spec=[1, 2]),
    "config garbage": lambda sd: sd.update(config={"hidden_sizes": "abc"}),
    "no counters": lambda sd: sd.pop("counters"),
    "no rng": lambda sd: sd.pop("rng"),
    "replay size past capacity": lambda sd: sd.get("replay", {}).update(size=10**9),
    "replay without fields": lambda sd: sd.get("replay", {}).pop("fields", None),
    "env without episodes": lambda sd: sd["env"].pop("episode"),
    "env x_km of another shape": lambda sd: sd["env"].update(x_km=torch.zeros(1)),
    "format foreign": lambda sd: sd.update(format="other"),
}
NOT_READ_BY_EVALUATE = ("replay size past capacity", "replay without fields", "env without episodes", "env x_km of another shape")
for what, change in changes.items():
    for name, cmd in (("last", resume), ("best", evaluate)):
        damage_checkpoint(name, change)
        ok = name == "best" and what in NOT_READ_BY_EVALUATE  # a policy needs neither replay nor in-flight episodes
        attempt(f"{name}.pt: {what}", cmd() if name == "last" else cmd("best"), expect="ok" if ok else "refuse")
for what, data in (("truncated", None), ("empty", b""), ("random bytes", os.urandom(5000)), ("a pickle", b"\x80\x04\x95")):
    for name, cmd in (("last", resume), ("best", evaluate)):
        path = fresh_train() / "checkpoints" / f"{name}.pt"
        damage_checkpoint(name, path.read_bytes()[:2000] if data is None else data)
        attempt(f"{name}.pt: {what}", cmd() if name == "last" else cmd("best"))

for what, text in (("not JSON", "{oops"), ("a list", "[]"), ("kind unknown", '{"kind": "x"}'), ("seed a string", '{"kind": "train", "seed": "s"}'),
                   ("schema 99", '{"kind": "train", "schema": 99}'), ("binary", "\x00\xff\xfe"), ("winds a number", '{"kind": "train", "winds": 1}'),
                   ("no config", '{"kind": "train"}')):
    (fresh_train() / "run.json").write_text(text, encoding="latin-1")
    attempt(f"run.json {what} (resume)", resume())
    attempt(f"run.json {what} (evaluate reads only profile.yaml and the checkpoint)", evaluate(), expect="ok")
    attempt(f"run.json {what} (report)", ["report", "--compare", "baseline", "--runs", str(train_dir), "--out", str(ROOT / "rep")])
for what, text in (("garbage", "\x00\x01\x02"), ("bad env_steps", "env_steps,x\nabc,1\n"), ("binary", "\xff\xfe\xfd"), ("no header", ""),
                   ("huge field", "env_steps\n" + "9" * 200000 + "\n")):
    (fresh_train() / "metrics.csv").write_text(text, encoding="latin-1")
    attempt(f"metrics.csv {what} (resume)", resume(), expect="ok" if what == "no header" else "refuse")

nc = base_dir / "trajectories.nc"
nc_bytes = nc.read_bytes()
for what, data in (("truncated", nc_bytes[: len(nc_bytes) // 3]), ("empty", b""), ("random", os.urandom(4000))):
    nc.write_bytes(data)
    result_out = ROOT / "rep-traj"
    attempt(f"trajectories.nc {what} (report leaves its figures out)", ["report", "--compare", "baseline", "--runs", str(base_dir), "--out", str(result_out), "--bootstrap", "100"], expect="ok")
nc.write_bytes(nc_bytes)
for what, text in (("a list of numbers", "[1, 2]"), ("not JSON", "{"), ("binary", "\xff\x00")):
    (base_dir / "episodes.json").write_text(text, encoding="latin-1")
    attempt(f"episodes.json {what} (report)", ["report", "--compare", "baseline", "--runs", str(base_dir), "--out", str(ROOT / "rep2")])

# a half-done baseline: its .partial batches damaged in every way, then resumed
from tiny import TINY  # noqa: E402
from rlhab.controllers.greedy import VoronoiController  # noqa: E402
from rlhab.profile import load_profile  # noqa: E402
from rlhab.rollout import rollout  # noqa: E402
from rlhab.winds import load_winds  # noqa: E402

prof = load_profile("six_agents.yaml", TINY)
winds = load_winds(prof, store)
part_dir = ROOT / "partial-run"
args = ["baseline", "--out", str(part_dir), "--episodes", "4", "--batch-size", "2", *tiny_set_args()]
attempt("a baseline to damage", args, expect="ok")
for what in ("truncated", "random bytes", "empty", "another seed's batch", "key.json lost, other seed", "key.json garbage"):
    (part_dir / "run.json").unlink(missing_ok=True)
    partial = part_dir / ".partial"
    shutil.rmtree(partial, ignore_errors=True)
    # leave two finished batches behind, as an interrupted run does
    seed = 1 if "seed" in what else prof.seed
    rollout(prof, winds, VoronoiController(prof), seed, range(4), 2, checkpoint_dir=partial)
    batch = sorted(partial.glob("batch-*.npz"))[0]
    if what == "truncated":
        batch.write_bytes(batch.read_bytes()[:500])
    elif what == "random bytes":
        batch.write_bytes(os.urandom(2000))
    elif what == "empty":
        batch.write_bytes(b"")
    elif what == "key.json lost, other seed":
        (partial / "key.json").unlink()
    elif what == "key.json garbage":
        (partial / "key.json").write_text("{x")
    expect = "refuse" if what in ("another seed's batch", "key.json garbage") else "ok"
    attempt(f".partial: {what}", args, expect=expect)

print()
for k, v in counts.items():
    print(f"{k}: {v}")
shutil.rmtree(ROOT, ignore_errors=True)
sys.exit(1 if counts["tracebacks"] or counts["leaked a secret"] or counts["wrongly accepted"] else 0)
