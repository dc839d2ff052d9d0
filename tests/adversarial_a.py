"""An adversarial pass over every subcommand for issue 10's classes 1, 2, 3, 4, 7, 8 and 10.

Run by hand or from .ci/run (pytest does not collect it): `python tests/adversarial_a.py`. Each
attempt is a command a hostile or careless user might type; it counts as "refused cleanly" when it
exits 2 with one `error:` line, no traceback, and its own check holds (nothing left behind, the old
run's files untouched, the holder's PID named, ...). Commands run in-process through typer's CliRunner against a
fresh RLHAB_HOME; the jobs share one loaded wind pair so the pass takes minutes, not hours.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from typer.testing import CliRunner

ROOT = Path(tempfile.mkdtemp(prefix="rlhab-adversarial-"))
os.environ["RLHAB_HOME"] = str(ROOT / "home")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import rlhab.jobs.baseline as baseline_job
import rlhab.jobs.evaluate as evaluate_job
import rlhab.jobs.qmix_run as qmix_run
import rlhab.store as store_mod
from tiny import tiny_set_args
from rlhab.cli.main import app
from rlhab.profile import load_profile
from rlhab.store import Store
from rlhab.winds import load_winds

COUNTS = {"attempts": 0, "refused cleanly": 0, "tracebacks": 0, "wrong": 0}
FAILURES: list[str] = []
TINY_B = ["--set", "episode.steps=20", "--set", "agents=3", "-n", "2"]


def digests(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def attempt(label: str, argv: list[str], check=lambda out: True, expect_ok: bool = False) -> None:
    """Run one command; classify it."""
    COUNTS["attempts"] += 1
    r = CliRunner().invoke(app, [str(a) for a in argv])
    out = r.output
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        COUNTS["tracebacks"] += 1
        FAILURES.append(f"TRACEBACK {label}: {type(r.exception).__name__}: {str(r.exception)[:200]}")
        return
    errors = [ln for ln in out.splitlines() if ln.startswith("error:")]
    ok = (r.exit_code == 0) if expect_ok else (r.exit_code == 2 and len(errors) == 1 and "Traceback" not in out)
    try:
        ok = ok and check(out)
    except Exception as err:  # a check that could not even run counts against the attempt
        ok = False
        out += f" [check raised {err!r}]"
    if ok:
        COUNTS["refused cleanly"] += 1
    else:
        COUNTS["wrong"] += 1
        FAILURES.append(f"WRONG {label}: exit {r.exit_code}: {' '.join(out.split())[:300]}")


def main() -> None:
    store = Store.default()
    winds = load_winds(load_profile("six_agents.yaml"), store)
    for mod in (qmix_run, evaluate_job, baseline_job):
        mod.load_winds = lambda profile, store=None: winds
    runner = CliRunner()
    trained = ROOT / "trained"
    assert runner.invoke(app, ["train", *tiny_set_args(), "--out", trained, "--threads", "1"]).exit_code == 0
    base = ROOT / "base"
    assert runner.invoke(app, ["baseline", *TINY_B, "--out", base]).exit_code == 0
    req = {"baseline": [*TINY_B], "train": [*tiny_set_args(), "--threads", "1"], "evaluate": ["--run", trained, "-n", "2"],
           "report": ["--compare", "baseline", "--runs", base, "--bootstrap", "100"],
           "sweep": ["--seeds", "0", "--jobs", "baseline", "-n", "1", "--set", "episode.steps=10", "--address", "none"],
           "fetch-era5": ["--month", "7", "--dry-run"], "build-synthetic-winds": ["--from", "embedded:sw-us-july", "--perturb"]}  # fmt: skip
    out_cmds = ["baseline", "train", "evaluate", "report", "sweep"]

    # ---- 3. numbers ---------------------------------------------------------------------------------------
    floats = {"baseline": ["--grid-km"], "evaluate": ["--grid-km"], "report": ["--grid-km"], "fetch-era5": ["--retry-wait-s"],
              "build-synthetic-winds": ["--bin-m", "--margin-km", "--grid-deg", "--sigma-deg", "--amplitude-mps", "--length-km",
                                        "--vertical-km", "--time-h"]}  # fmt: skip
    for cmd, flags in floats.items():
        for flag in flags:
            for v in ("nan", "inf", "-inf"):
                attempt(f"{cmd} {flag} {v}", [cmd, *req[cmd], flag, v], lambda o, f=flag: f in o)
    for cmd in ("baseline", "train", "evaluate", "report", "build-synthetic-winds"):
        for v in ("-1", str(2**63), str(2**70)):
            attempt(f"{cmd} --seed {v}", [cmd, *req[cmd], "--seed", v], lambda o: "--seed" in o)
    sizes = [("baseline", "--episodes", ["0", str(2**70)]), ("baseline", "--batch-size", ["0", "1000000000"]),
             ("baseline", "--grid-km", ["0", "1e-6", "1e9"]), ("evaluate", "--episodes", ["0", str(2**70)]),
             ("evaluate", "--batch-size", ["0", "1000000000"]), ("evaluate", "--grid-km", ["0", "1e-6", "1e9"]),
             ("train", "--threads", ["0", "100000"]), ("train", "--steps", ["0", str(2**70)]),
             ("report", "--bootstrap", ["5", str(10**12)]), ("report", "--episodes-shown", ["0", "1000000000"]),
             ("report", "--grid-km", ["0", "1e-6"]), ("sweep", "--workers", ["0", "1000000000"]),
             ("sweep", "--retries", ["-1", "1000000"]), ("sweep", "--episodes", ["0", str(2**70)]),
             ("sweep", "--steps", ["0", str(2**70)])]  # fmt: skip
    for cmd, flag, values in sizes:
        for v in values:
            attempt(f"{cmd} {flag} {v}", [cmd, *req[cmd], flag, v], lambda o, f=flag: f in o)
    for v in ("0-10000000000", f"0,{2**63}", "-1"):
        attempt(f"sweep --seeds {v}", ["sweep", "--seeds", v, "--address", "none"], lambda o: "--seeds" in o)
    from test_profile_bounds import NUMERIC, _as_written  # every numeric profile key

    for key, (base_t, _lo, hi, _) in sorted(NUMERIC.items()):
        bad = ["nan", "inf", "-inf"] + ([str(int(hi) * 10 + 1) if base_t is int else str(hi * 10 + 1)] if hi else [])
        for v in bad:
            value = _as_written(key, v)
            text = f"[{', '.join(value)}]" if isinstance(value, list) else value
            text = text.replace("nan", ".nan").replace("inf", ".inf")
            attempt(f"--set {key}={text}", ["profile", "show", "--set", f"{key}={text}"], lambda o, k=key: k in o)
            if key.startswith(("dynamics", "reward")) and v in ("nan", "inf"):
                attempt(f"baseline --set {key}={text}", ["baseline", *TINY_B, "--set", f"{key}={text}"], lambda o, k=key: k in o)

    # ---- 7. profiles that exhaust resources -----------------------------------------------------------------
    laughs = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 9))
    files = {"bomb": laughs, "deep-list": "agents: " + "[" * 3000 + "]" * 3000, "deep-map": "agents: " + "{a: " * 3000 + "1" + "}" * 3000,
             "self-alias": "agents: &a [*a]", "huge": "# " + "x" * 2_000_000 + "\n", "long-value": "agents: " + "y" * 500_000 + "\n",
             "binary": "\x00\x01\x02", "long-key": "z" * 300_000 + ": 1\n"}  # fmt: skip
    for name, text in files.items():
        p = ROOT / f"{name}.yaml"
        p.write_text(text)
        for cmd in ("profile show", "baseline", "train", "sweep"):
            argv = [*cmd.split(), str(p)] if cmd == "profile show" else [cmd, "--profile", p, *(["--seeds", "0", "--address", "none"] if cmd == "sweep" else [])]
            attempt(f"{cmd} profile {name}", argv, lambda o: len(o) < 600)
    flow = "[&a0 [x, x, x, x, x, x, x, x, x], " + ", ".join(f"&a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)) + "]"
    for label, value in (("bomb", flow), ("deep", "[" * 3000 + "]" * 3000), ("long", "q" * 1_000_000)):
        attempt(f"--set agents={label}", ["profile", "show", "--set", f"agents={value}"], lambda o: len(o) < 600)
        attempt(f"sweep --grid agents={label}", ["sweep", "--seeds", "0", "--address", "none", "--grid", f"agents={value}"], lambda o: len(o) < 600)

    # ---- 8. a bare name is the bundled profile -----------------------------------------------------------------
    here = ROOT / "cwd"
    here.mkdir()
    (here / "six_agents.yaml").write_text("agents: 2\n")
    os.chdir(here)
    attempt("profile show six_agents.yaml beside a local file", ["profile", "show", "six_agents.yaml"], lambda o: "agents: 6" in o, expect_ok=True)
    attempt("profile show ./six_agents.yaml", ["profile", "show", "./six_agents.yaml"], lambda o: "agents: 2" in o, expect_ok=True)
    attempt("profile show missing", ["profile", "show", "nosuch.yaml"], lambda o: "bundled" in o)
    os.chdir(ROOT)

    # ---- 4. the file system --------------------------------------------------------------------------------------
    blocker = ROOT / "a-file"
    blocker.write_text("x")
    for cmd in out_cmds:
        for label, out in (("inside a file", blocker / "sub"), ("a file", blocker), ("empty", "")):
            before = sorted(p.name for p in ROOT.iterdir())
            attempt(f"{cmd} --out {label}", [cmd, *req[cmd], "--out", out],
                    lambda o, b=before: o.count("--out") >= 1 and sorted(p.name for p in ROOT.iterdir()) == b)  # fmt: skip
    for cmd in ("fetch-era5", "build-synthetic-winds"):
        for label, out in (("inside a file", blocker / "x.nc"), ("empty", ""), ("an existing folder", ROOT)):
            attempt(f"{cmd} --out {label}", [cmd, *req[cmd], "--out", out] + (["--dry-run"] if cmd == "fetch-era5" else []),
                    lambda o: True)  # fmt: skip
    home_file = ROOT / "home-file"
    home_file.write_text("x")
    os.environ["RLHAB_HOME"] = str(home_file)
    for cmd in [*out_cmds, "fetch-era5", "build-synthetic-winds"]:
        attempt(f"{cmd} with RLHAB_HOME a file", [cmd, *req[cmd]], lambda o: "RLHAB_HOME" in o)
    os.environ["RLHAB_HOME"] = str(ROOT / "home")
    real_replace = os.replace
    for cmd in out_cmds:
        out = ROOT / f"full-{cmd}"

        def replace(src, dst, *a, _out=out, **kw):
            if Path(dst).resolve().is_relative_to(_out):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
            return real_replace(src, dst, *a, **kw)

        store_mod.os.replace = replace
        try:
            attempt(f"{cmd} on a full disk", [cmd, *req[cmd], "--out", out],
                    lambda o, _out=out: "No space left on device" in o and not list(_out.rglob("*.part")))  # fmt: skip
        finally:
            store_mod.os.replace = real_replace

    # ---- 1. resume never loses work ----------------------------------------------------------------------------------
    for damage in ("missing", "a folder", "garbage", "empty file"):
        run = ROOT / f"resume-{damage.replace(' ', '-')}"
        shutil.copytree(trained, run)
        last = run / "checkpoints" / "last.pt"
        last.unlink()
        if damage == "a folder":
            last.mkdir()
        elif damage == "garbage":
            last.write_bytes(os.urandom(1000))
        elif damage == "empty file":
            last.write_bytes(b"")
        before = digests(run)
        attempt(f"train --resume with last.pt {damage}", ["train", "--resume", run, "--steps", "480", "--threads", "1"],
                lambda o, r=run, b=before: digests(r) == b)  # fmt: skip
    run = ROOT / "old-run"
    shutil.copytree(trained, run)
    (run / "run.json").unlink()
    before = digests(run)
    attempt("train --out a folder holding an old run's files", ["train", *req["train"], "--out", run], lambda o: digests(run) == before)

    # ---- 2. one writer per folder -----------------------------------------------------------------------------------
    holder = textwrap.dedent("""
        import sys, time
        from rlhab.runs import folder_lock
        with folder_lock(sys.argv[1]):
            print("locked", flush=True)
            time.sleep(600)
    """)
    busy = ROOT / "busy"
    proc = subprocess.Popen([sys.executable, "-c", holder, str(busy)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})  # fmt: skip
    try:
        assert proc.stdout.readline().strip() == "locked"
        for cmd in out_cmds:
            attempt(f"{cmd} into a folder another process writes", [cmd, *req[cmd], "--out", busy], lambda o: f"PID {proc.pid}" in o)
        attempt("train --resume a folder another process writes", ["train", "--resume", busy], lambda o: f"PID {proc.pid}" in o)
    finally:
        proc.kill()
        proc.wait()

    # ---- 10. a failed validation leaves nothing behind ------------------------------------------------------------------
    runs_dir = ROOT / "home" / "runs"
    for argv in (["train", *req["train"], "--device", "bogus"], ["evaluate", *req["evaluate"], "--device", "bogus"],
                 ["train", *req["train"], "--device", "cuda"] if not __import__("torch").cuda.is_available() else ["train", "--device", "x"]):  # fmt: skip
        for with_out in (False, True):
            out = ROOT / "bogus-out"
            before = sorted(runs_dir.rglob("*")) if runs_dir.exists() else []
            attempt(f"{' '.join(map(str, argv[:1] + argv[-2:]))}{' --out' if with_out else ''}", argv + (["--out", out] if with_out else []),
                    lambda o, b=before, _o=out: not _o.exists() and (sorted(runs_dir.rglob("*")) if runs_dir.exists() else []) == b)  # fmt: skip

    print(f"adversarial pass (classes 1, 2, 3, 4, 7, 8, 10): {COUNTS['attempts']} attempts, {COUNTS['refused cleanly']} "
          f"refused cleanly (or, where valid, run as asked), {COUNTS['tracebacks']} tracebacks, {COUNTS['wrong']} wrong")  # fmt: skip
    for line in FAILURES:
        print(" ", line)
    shutil.rmtree(ROOT, ignore_errors=True)
    sys.exit(1 if FAILURES else 0)


if __name__ == "__main__":
    main()
