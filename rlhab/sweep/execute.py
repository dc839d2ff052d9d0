"""Running trials: one trial in a process, and the two executors (in-process, and Ray tasks).

A trial counts its start in its attempts file, runs its job with one torch thread (and, in a Ray
worker, one BLAS/OpenMP thread, set in the worker's environment before numpy loads), and reports
done or failed. A user error (RlhabError) is the trial's failure, reported once; a worker that
dies (killed, out of memory, node lost) is Ray's to retry, and the retry resumes the run folder.
Ray is imported only here, inside `execute_ray`, so rlhab works without it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator

from rlhab.errors import RlhabError
from rlhab.store import Store, make_dir
from rlhab.sweep.jobs import Task, run_job
from rlhab.sweep.state import mark_attempt

ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
# a head that accepts the connection but does not answer as Ray's GCS: give up joining it after this
JOIN_TIMEOUT_ENV = {"RAY_gcs_rpc_server_reconnect_timeout_s": "20", "RAY_gcs_server_request_timeout_seconds": "20"}
# Ray's unix sockets live under <temp>/session_<date>_<time>_<pid>/sockets/ and a socket path may
# not exceed ~107 bytes: a store deeper than this keeps Ray's temp folder in the system's instead
_RAY_TEMP_MAX_CHARS = 40

Outcome = dict[str, Any]  # {"status": "done" | "failed", "error": one line or None, "wall_s"}


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def run_trial(task: Task, train_outcome: Outcome | None = None) -> Outcome:
    """Run one trial here; `train_outcome` (an evaluate trial's train trial) gates it."""
    mark_attempt(Path(task.attempts_file))
    if train_outcome is not None and train_outcome["status"] != "done":
        return {"status": "failed", "error": "its train trial failed", "wall_s": 0.0}
    t0 = time.perf_counter()
    try:
        with one_torch_thread():
            run_job(task)
    except RlhabError as err:
        return {"status": "failed", "error": _one_line(str(err)), "wall_s": time.perf_counter() - t0}
    return {"status": "done", "error": None, "wall_s": time.perf_counter() - t0}


def _one_line(text: str) -> str:
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    return lines[0] if lines else "failed"


def execute_inline(tasks: list[Task], started: Callable[[Task], None], ended: Callable[[Task, Outcome], None]) -> None:
    """One trial after another in this process (tasks are ordered so a train precedes its evaluate)."""
    outcomes: dict[str, Outcome] = {}
    for task in tasks:
        started(task)
        try:
            outcome = run_trial(task, outcomes.get(task.after) if task.after else None)
        except Exception as err:  # a bug: recorded like any failure, the rest goes on
            outcome = {"status": "failed", "error": _one_line(f"{type(err).__name__}: {err}"), "wall_s": 0.0}
        outcomes[task.id] = outcome
        ended(task, outcome)


def ray_available() -> bool:
    """Whether Ray can be imported (without importing it: it must first see `_start_ray`'s settings)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def _ray_dir(store: Store, name: str, max_chars: int | None = None) -> Path:
    """A folder for Ray's files: in the store where Ray can use its path, else in the system's temp
    folder. Ray encodes these paths as ASCII (a non-ASCII one raised UnicodeEncodeError inside it)."""
    folder = store.root.resolve() / name
    if not str(folder).isascii() or (max_chars is not None and len(str(folder)) > max_chars):
        temp = Path(tempfile.gettempdir()).resolve()
        if not str(temp).isascii():
            raise RlhabError(f"the store {store.root} and the temp folder {temp} have non-ASCII paths, which Ray cannot use; "
                             "set TMPDIR to an ASCII path or run with --address none")  # fmt: skip
        folder = temp / f"rlhab-{name}-{os.getuid()}"
    make_dir(folder)
    return folder


@contextlib.contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables for what starts inside the block (Ray's processes inherit them)."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def _start_ray(address: str | None, workers: int, store: Store) -> None:
    """Join the cluster at `address`, or start a private local instance on 127.0.0.1."""
    common = {"runtime_env": {"env_vars": ONE_THREAD_ENV}, "logging_level": logging.WARNING, "log_to_driver": False}
    if address is not None:
        with _environ({"RAY_USAGE_STATS_ENABLED": "0", **JOIN_TIMEOUT_ENV}):
            import ray

            try:
                ray.init(address=address, **common)
            except Exception as err:  # Ray raises ConnectionError, RuntimeError, ValueError, ... for a head it cannot join
                raise RlhabError(f"address {address}: Ray could not join the cluster there ({_one_line(f'{type(err).__name__}: {err}')[:200]})",
                                 param="address") from None  # fmt: skip
        return
    spill = _ray_dir(store, "ray-spill")
    # Ray resolves 127.0.0.1 to the machine's outward address, and its servers then listen on every
    # interface, unless told this is a one-machine instance. It reads that setting when it is first
    # imported, so a process that imported ray earlier (a user's program, a test) would keep the
    # outward address: the constant is set as well (ray 2.x reads it at each lookup). The tests
    # check every listening socket of the instance's processes.
    with _environ({"RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}):
        import ray

        with _one_machine():
            ray.init(address="local", num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                     _temp_dir=str(_ray_dir(store, "ray", _RAY_TEMP_MAX_CHARS)), object_spilling_directory=str(spill), **common)  # fmt: skip


@contextlib.contextmanager
def _one_machine() -> Iterator[None]:
    """Ray's one-machine setting for the block, even where ray was imported before (then restored,
    so a later join of a real cluster from this process resolves its outward address again)."""
    try:
        from ray._private import ray_constants
    except ImportError:
        yield
        return
    before = getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if before is not None:
            ray_constants.ENABLE_RAY_CLUSTER = before


def execute_ray(tasks: list[Task], address: str | None, workers: int, retries: int, store: Store,
                ended: Callable[[Task, Outcome], None], poll: Callable[[], None]) -> None:  # fmt: skip
    """Every trial as a Ray task (one CPU each); an evaluate task takes its train task's result as
    an argument, so Ray runs it after. `poll` is called about once a second while tasks run (a
    trial's start shows in its attempts file, written by the worker)."""
    _start_ray(address, workers, store)  # first: it imports ray under the settings above
    import ray

    try:
        remote = ray.remote(run_trial).options(num_cpus=1, max_retries=retries, retry_exceptions=False)
        refs: dict[str, Any] = {}
        for task in sorted(tasks, key=lambda t: t.after is not None):  # trains and baselines first
            refs[task.id] = remote.remote(task, refs.get(task.after)) if task.after in refs else remote.remote(task)
        by_id = {t.id: t for t in tasks}
        by_ref = {ref: by_id[tid] for tid, ref in refs.items()}
        pending = list(by_ref)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for ref in ready:
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as err:
                    outcome = {"status": "failed", "error": _ray_error(err), "wall_s": 0.0}
                ended(by_ref[ref], outcome)
            poll()
    finally:
        ray.shutdown()


def _ray_error(err: Exception) -> str:
    import ray

    if isinstance(err, ray.exceptions.RayTaskError):
        cause = err.cause if getattr(err, "cause", None) is not None else err
        if isinstance(cause, ray.exceptions.RayError) and cause is not err:
            return _ray_error(cause)  # e.g. an evaluate whose train task died
        return _one_line(f"{type(cause).__name__}: {cause}")
    return _one_line(f"{type(err).__name__}: {err}")
