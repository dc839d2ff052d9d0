"""An adversarial pass over issue 24's run-folder and sweep defects (1, 3, 4, 8, 9c, 10a/10b, 11).

Run it as `python tests/adversarial_c.py` (pytest does not collect it). Each attempt is one `rlhab`
command in its own process, as a careless or hostile user would type it, with a time limit: it is
"refused cleanly" when it exits 2 with one `error:` line and its own check holds (the other run's
files untouched, no folder left behind), "held" when a valid command exits 0 and its check holds,
a "traceback" on any traceback or other exit, a "hang" past the limit, else "wrong". The peak
memory of each process is read from wait4; the worst refused case's is printed. Exits non-zero on
any traceback, hang or wrong outcome. Only 127.0.0.1 is ever contacted.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from loopback_helpers import UnansweredPort, closed_port  # noqa: E402
from tiny import tiny_set_args  # noqa: E402

RLHAB = str(Path(sys.executable).with_name("rlhab"))
ROOT = Path(tempfile.mkdtemp(prefix="rlhab-adv-c-"))
HOME = ROOT / "home"
LIMIT_S = 120
COUNTS = {"attempts": 0, "held": 0, "refused cleanly": 0, "tracebacks": 0, "hangs": 0, "wrong": 0}
FAILURES: list[str] = []
WORST = {"mib": 0.0, "label": ""}
T = ["-n", "2", "--set", "episode.steps=20", "--set", "agents=3"]


def digests(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def attempt(label: str, argv: list, check=lambda out: True, expect_ok: bool = False, env: dict | None = None) -> None:
    """Run `rlhab ARGV` in its own process (own session, killed past LIMIT_S); classify it."""
    COUNTS["attempts"] += 1
    full_env = {**os.environ, "RLHAB_HOME": str(HOME), "OMP_NUM_THREADS": "1", "COLUMNS": "200"}
    full_env.pop("RAY_ADDRESS", None)
    full_env.update(env or {})
    out_f, err_f = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    proc = subprocess.Popen([RLHAB, *map(str, argv)], env=full_env, stdout=out_f, stderr=err_f, start_new_session=True)
    deadline, status, usage = time.monotonic() + LIMIT_S, None, None
    while status is None and time.monotonic() < deadline:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        status = status if pid else None
        time.sleep(0.05) if status is None else None
    if status is None:
        os.killpg(proc.pid, signal.SIGKILL)
        os.wait4(proc.pid, 0)
        COUNTS["hangs"] += 1
        FAILURES.append(f"HANG {label}: still running after {LIMIT_S} s")
        print(f"hang             {label}", flush=True)
        return
    code = os.waitstatus_to_exitcode(status)
    out_f.seek(0), err_f.seek(0)
    stdout, stderr = out_f.read().decode(errors="replace"), err_f.read().decode(errors="replace")
    mib = usage.ru_maxrss / 1024
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    try:
        holds = check(stdout + stderr)
    except Exception as err:  # a check that cannot run counts against the attempt
        holds, stderr = False, stderr + f" [check raised {err!r}]"
    if "Traceback" in stdout + stderr or code not in (0, 1, 2):
        outcome = "tracebacks"
    elif expect_ok:
        outcome = "held" if code == 0 and holds else "wrong"
    else:
        outcome = "refused cleanly" if code == 2 and len(errors) == 1 and holds else "wrong"
    COUNTS[outcome] += 1
    if outcome == "refused cleanly" and mib > WORST["mib"]:
        WORST.update(mib=mib, label=label)
    last = (errors or stderr.strip().splitlines() or stdout.strip().splitlines() or [""])[-1]
    if outcome in ("tracebacks", "wrong"):
        FAILURES.append(f"{outcome.upper()} {label}: exit {code}: {' '.join((stdout + stderr).split())[-400:]}")
    print(f"{outcome:16s} {label} ({mib:.0f} MiB): {last[:160]}", flush=True)


def unchanged(folder: Path):
    before = digests(folder)
    return lambda out: digests(folder) == before


def absent(*paths: Path):
    return lambda out: not any(p.exists() for p in paths)


def main() -> None:
    base, train, sweep = ROOT / "R", ROOT / "TR", ROOT / "S"
    sw = ["sweep", *T, "--jobs", "baseline", "--address", "none"]

    # ---- 1. --out never replaces another command's folder ---------------------------------------------------------
    attempt("baseline T --out R", ["baseline", *T, "--out", base], expect_ok=True)
    attempt("baseline T --seed 7 --out R", ["baseline", *T, "--seed", "7", "--out", base], unchanged(base))
    attempt("baseline -n 3 --out R", ["baseline", *T[2:], "-n", "3", "--out", base], unchanged(base))
    attempt("baseline lookahead --out R", ["baseline", *T, "--controller", "lookahead", "--out", base], unchanged(base))
    attempt("baseline T --out R again (the same command)", ["baseline", *T, "--out", base], expect_ok=True)
    attempt("train --out TR", ["train", *tiny_set_args(), "--threads", "1", "--out", train], expect_ok=True)
    attempt("evaluate --run TR --out TR", ["evaluate", "--run", train, "-n", "2", "--out", train], unchanged(train))
    attempt("evaluate --run TR --out R", ["evaluate", "--run", train, "-n", "2", "--out", base], unchanged(base))
    attempt("report --out R", ["report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", base], unchanged(base))
    attempt("report --out TR", ["report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", train], unchanged(train))
    attempt("train --out R", ["train", *tiny_set_args(), "--threads", "1", "--out", base], unchanged(base))
    attempt("train --resume R (a baseline)", ["train", "--resume", base, "--threads", "1"], unchanged(base))
    attempt("sweep --out R", [*sw, "--seeds", "0", "--out", base], unchanged(base))
    attempt("train --resume TR still a training", ["train", "--resume", train, "--steps", "480", "--threads", "1"], expect_ok=True)
    rep = ROOT / "REP"
    attempt("report --out REP", ["report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", rep], expect_ok=True)
    attempt("report --out REP, other resamples", ["report", "--compare", "baseline", "--runs", base, "--bootstrap", "200", "--out", rep],
            unchanged(rep))  # fmt: skip
    attempt("baseline --out REP", ["baseline", *T, "--out", rep], unchanged(rep))

    # ---- 3. the sweep rebuilds its trials and checks its folders ---------------------------------------------------------
    attempt("sweep S seeds 0-1", [*sw, "--seeds", "0-1", "--out", sweep], expect_ok=True)
    attempt("baseline --out S", ["baseline", *T, "--out", sweep], unchanged(sweep))
    attempt("report --out S", ["report", "--compare", "baseline", "--runs", base, "--bootstrap", "100", "--out", sweep], unchanged(sweep))
    gone = sweep / "baseline" / "six_agents-seed1"
    shutil.rmtree(gone)
    attempt("sweep S after rm -r of a trial's run folder", [*sw, "--seeds", "0-1", "--out", sweep],
            lambda out: "1 to run" in out and (gone / "run.json").is_file(), expect_ok=True)  # fmt: skip
    spec_text = (sweep / "sweep.json").read_text()
    edits = {"trials 0": lambda d: d.update(trials=0), "seeds edited": lambda d: d["arguments"].update(seeds=[0, 5]),
             "old format, escaping run": lambda d: (d.pop("format"), d.update(trials=[{"run": "../../escaped-run", "seed": 5}])),
             "not JSON": None}  # fmt: skip
    for what, edit in edits.items():
        if edit is None:
            (sweep / "sweep.json").write_text("{oops")
        else:
            data = json.loads(spec_text)
            edit(data)
            (sweep / "sweep.json").write_text(json.dumps(data))
        attempt(f"sweep.json {what}", [*sw, "--seeds", "0-1", "--out", sweep], absent(ROOT / "escaped-run"))
    (sweep / "sweep.json").write_text(spec_text)
    log = (sweep / "events.jsonl").read_text()
    (sweep / "events.jsonl").write_text(log + json.dumps({"run": "../../escaped-run", "status": "done", "attempts": 1}) + "\n")
    attempt("events.jsonl naming ../../escaped-run", [*sw, "--seeds", "0-1", "--out", sweep], absent(ROOT / "escaped-run"))
    (sweep / "events.jsonl").write_text(log + '{"run": "baseline/six')
    attempt("events.jsonl with a torn last line", [*sw, "--seeds", "0-1", "--out", sweep], lambda out: "nothing to run" in out, expect_ok=True)

    # ---- 4 and 11: bounded sweeps, every grid value checked, before any work --------------------------------------------------
    big = ROOT / "big"
    attempt("seeds 0-9999 x agents 1..64", [*sw, "--seeds", "0-9999", "--grid", "agents=" + ",".join(map(str, range(1, 65))), "--out", big],
            absent(big))  # fmt: skip
    attempt("seeds 0-9999 x 3 jobs", ["sweep", *T, "--address", "none", "--seeds", "0-9999", "--out", big], absent(big))
    for grid in ("bogus.key=1,2", "agents=3,x", "episode.dt_s=60,-1", "region.no_fly=7", "qmix.hidden_sizes=[16],[0]"):
        attempt(f"--grid {grid}", [*sw, "--seeds", "0", "--grid", grid, "--out", big], absent(big))

    # ---- 8. Ray addresses: form first, then a short connection, before the folder --------------------------------------------
    closed = closed_port()
    for address in ("foo", "auto", "ray://127.0.0.1:1", "http://127.0.0.1:8265", "127.0.0.1:0", "127.0.0.1:99999", f"127.0.0.1:{closed}",
                    "[::1", ":6379"):  # fmt: skip
        attempt(f"--address {address}", ["sweep", *T, "--jobs", "baseline", "--seeds", "0", "--address", address, "--out", big], absent(big))
    for address in ("foo", "127.0.0.1:0", f"127.0.0.1:{closed}"):
        attempt(f"RAY_ADDRESS={address}", ["sweep", *T, "--jobs", "baseline", "--seeds", "0", "--out", big], absent(big), env={"RAY_ADDRESS": address})
    with UnansweredPort() as port:
        attempt("--address of a head that never answers", ["sweep", *T, "--jobs", "baseline", "--seeds", "0", "--address", f"127.0.0.1:{port}",
                                                           "--out", big], absent(big))  # fmt: skip

    # ---- 10a/10b: paths the system cannot use -------------------------------------------------------------------------
    long = "/tmp/" + "/".join(["d" * 250] * 17)
    attempt("RLHAB_HOME over 4,096 bytes", ["baseline", *T], lambda out: "RLHAB_HOME" in out and "bytes long" in out, env={"RLHAB_HOME": long})
    link = ROOT / "dangling"
    link.symlink_to(ROOT / "nowhere")
    attempt("RLHAB_HOME a dangling symlink", ["baseline", *T], lambda out: "dangling symbolic link" in out, env={"RLHAB_HOME": str(link)})
    for cmd in (["baseline", *T], ["evaluate", "--run", train, "-n", "2"], ["report", "--compare", "baseline"], [*sw, "--seeds", "0"],
                ["train", *tiny_set_args()]):  # fmt: skip
        attempt(f"{cmd[0]} --out over 4,096 bytes", [*cmd, "--out", long], lambda out: "--out" in out and "bytes long" in out)
        attempt(f"{cmd[0]} --out a 300-byte name", [*cmd, "--out", ROOT / ("n" * 300)], lambda out: "--out" in out and "255" in out)

    # ---- 9c: a non-ASCII store path of 40 characters or fewer with a Ray sweep --------------------------------------------
    try:
        import ray  # noqa: F401

        have_ray = True
    except ImportError:
        have_ray = False
    if have_ray:
        uni = Path(tempfile.mkdtemp(prefix="rlhab-ü-"))
        shutil.copytree(HOME / "datasets", uni / "datasets")
        attempt(f"a Ray sweep with RLHAB_HOME {uni}", ["sweep", *T[:2], "--set", "episode.steps=10", "--set", "agents=2", "--jobs", "baseline",
                                                       "--seeds", "0", "--workers", "1", "--out", uni / "s"],
                lambda out: (uni / "s" / "baseline" / "six_agents-seed0" / "run.json").is_file(), expect_ok=True, env={"RLHAB_HOME": str(uni)})  # fmt: skip
        shutil.rmtree(uni, ignore_errors=True)

    print()
    print(f"adversarial pass (issue 24: defects 1, 3, 4, 8, 9c, 10a/10b, 11): {COUNTS['attempts']} attempts, {COUNTS['held']} held, "
          f"{COUNTS['refused cleanly']} refused cleanly, {COUNTS['tracebacks']} tracebacks, {COUNTS['hangs']} hangs, {COUNTS['wrong']} wrong; "
          f"peak memory of the worst refused case {WORST['mib']:.0f} MiB ({WORST['label']})")  # fmt: skip
    for line in FAILURES:
        print(" ", line)
    shutil.rmtree(ROOT, ignore_errors=True)
    sys.exit(1 if COUNTS["tracebacks"] or COUNTS["hangs"] or COUNTS["wrong"] else 0)


if __name__ == "__main__":
    main()
