"""Replay decoding in a helper process, so the update's core never waits on it.

Each update rebuilds its batch's observations and states from the replay rows (`venv.decode`),
about a quarter of an update's time. A second thread cannot take that work off the update: both
need the GIL for their many small numpy and torch calls. A forked helper process can. It holds a
copy-on-write image of the environment taken at the fork, decodes the rows the trainer sends it
(sampled in the trainer, from the trainer's generator) into one of two slots of a shared memory
map made before the fork, and says which; the trainer reads the arrays in place (no copy: the
slot is written again only two batches later, after the update that read it is done).
`decode` is a pure function of the rows and of constants fixed before the fork, so the arrays are
bit-identical to decoding in the trainer: the mode changes speed only.

Fork is used because the helper needs the environment as it is (its wind fields, observers and
lazily built team sizes) without pickling hundreds of MB. Where fork is not safe (no fork on the
platform, or inside a Ray worker, whose gRPC threads must not be forked) `default_mode` answers
"thread".
"""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np

from rlhab.errors import RlhabError

Decode = Callable[[dict[str, np.ndarray]], tuple[np.ndarray, ...]]
MODES = ("none", "thread", "process")


def default_mode() -> str:
    """"process" where a fork is safe here, else "thread" (see the module's docstring)."""
    if "fork" not in mp.get_all_start_methods():
        return "thread"
    ray = sys.modules.get("ray")
    if ray is not None and getattr(ray, "is_initialized", lambda: False)():
        return "thread"
    return "process"


def _serve(conn, theirs, decode: Decode, slots: list[memoryview]) -> None:
    """The helper's loop: (slot, rows) in; the arrays written into the slot, ('ok', layout) out.

    It ends when the trainer says so or is gone (its end of the pipe, inherited by the fork, is
    closed here so that its death reads as end-of-file), with os._exit: nothing the fork copied
    (buffered output, other threads' locks) is flushed or touched on the way out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the trainer's to handle; it stops us
    theirs.close()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the trainer is gone
            break
        if msg is None:
            break
        if msg[0] == "load":  # new state for the work (`AheadTargets.load`); no reply
            decode.load(msg[1])
            continue
        slot, rows = msg
        try:
            reply = ("ok", _write(decode(rows), slots[slot]))
        except Exception as err:  # noqa: BLE001 - reported to the trainer, which raises it
            reply = ("error", f"{type(err).__name__}: {err}")
        try:
            conn.send(reply)
        except OSError:
            break
    os._exit(0)


def _layout(arrays) -> list[tuple[tuple[int, ...], str, int]]:
    """(shape, dtype, byte offset) of each array packed one after another, 64-byte aligned."""
    out, offset = [], 0
    for a in arrays:
        out.append((tuple(a.shape), np.asarray(a).dtype.str, offset))
        offset += -(-np.asarray(a).nbytes // 64) * 64
    return out


def _views(buf: memoryview, layout) -> tuple[np.ndarray, ...]:
    return tuple(np.frombuffer(buf, dtype=np.dtype(d), count=int(np.prod(shape)), offset=o).reshape(shape) for shape, d, o in layout)


def _write(arrays, buf: memoryview):
    layout = _layout(arrays)
    if layout and layout[-1][2] + np.asarray(arrays[-1]).nbytes > len(buf):
        raise ValueError(f"decoded arrays of {layout[-1][2] + np.asarray(arrays[-1]).nbytes} bytes exceed the slot's {len(buf)}")
    for a, v in zip(arrays, _views(buf, layout)):
        v[...] = a
    return layout


class DecodeProcess:
    """One forked helper that runs `decode(rows)`: `submit(rows)`, later `result()`; one at a time.

    `probe` is one batch's decoded arrays (the trainer decodes its first batch itself): the slots
    are sized from it.
    """

    def __init__(self, decode: Decode, probe: tuple[np.ndarray, ...]):
        layout = _layout(probe)
        size = max(64, layout[-1][2] + probe[-1].nbytes)
        self._map = mmap.mmap(-1, 2 * size)  # anonymous and shared: the forked child writes, we read
        self._slots = [memoryview(self._map)[k * size : (k + 1) * size] for k in range(2)]
        ctx = mp.get_context("fork")
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_serve, args=(child, self._conn, decode, self._slots), name="rlhab-decode", daemon=True)
        try:
            self._proc.start()
        except OSError:
            self._conn.close()
            raise
        finally:
            child.close()
        self._pending: int | None = None
        self._next_slot = 0

    def submit(self, rows: dict[str, np.ndarray]) -> None:
        """Decode `rows` into the slot the batch before the last one used. A result never fetched
        (its updates were interrupted) is fetched and dropped first."""
        if self._pending is not None:
            self.result()
        try:
            self._conn.send((self._next_slot, rows))
        except (BrokenPipeError, OSError):
            raise self._gone() from None
        self._pending, self._next_slot = self._next_slot, 1 - self._next_slot

    def load(self, payload) -> None:
        """Hand the helper's work new state (`decode.load(payload)` there), after the jobs already sent."""
        try:
            self._conn.send(("load", payload))
        except (BrokenPipeError, OSError):
            raise self._gone() from None

    def result(self) -> tuple[np.ndarray, ...]:
        """The submitted batch's arrays: views of its slot (no copy), valid until the submit after next."""
        if self._pending is None:
            raise RuntimeError("DecodeProcess: nothing submitted")
        slot, self._pending = self._pending, None
        try:
            kind, layout = self._conn.recv()
        except (EOFError, OSError):
            raise self._gone() from None
        if kind == "error":
            raise RlhabError(f"replay decoding failed in the helper process: {layout}")
        return _views(self._slots[slot], layout)

    def _gone(self) -> RlhabError:
        return RlhabError(f"the replay decoding process ended unexpectedly (exit code {self._proc.exitcode})")

    def close(self) -> None:
        """Stop the helper (idempotent)."""
        if self._proc is None:
            return
        try:
            if self._pending is not None:
                self.result()
            self._conn.send(None)
        except (RlhabError, OSError, EOFError):
            pass
        self._conn.close()
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._proc = None
        self._slots = []
        # the map itself is released with the last view of it (arrays a caller may still hold)


class Decoding:
    """A trainer's replay decoding in one of `MODES`: "none" (in line), "thread" (a second thread
    decodes batch k + 1 while update k runs; the GIL limits it) or "process" (`DecodeProcess`).
    `each(chunks)` yields (rows, decoded) in order; every mode yields the same numbers.

    `helper` is what the helper process runs instead of `decode`: its arrays begin with decode's
    and may add more (`rlhab.marl.targets.AheadTargets`); it has `forked()`, and `refresh()`,
    whose non-None answers reach the helper's copy as `load(payload)` before the next batch."""

    def __init__(self, decode: Decode, mode: str, helper=None):
        if mode not in MODES:
            raise RlhabError(f"overlap {mode!r}: not allowed (allowed: {', '.join(MODES)})")
        self.decode, self.mode, self.helper = decode, mode, helper
        self._pool: ThreadPoolExecutor | None = None
        self._helper: DecodeProcess | None = None

    def each(self, chunks: list[dict[str, np.ndarray]]) -> Iterator[tuple[dict, tuple[np.ndarray, ...]]]:
        if self.mode == "none":
            for rows in chunks:
                yield rows, self.decode(rows)
            return
        first = 0
        work = self.helper or self.decode
        if self.mode == "process" and self._helper is None:  # the first batch sizes the helper's slots
            decoded = work(chunks[0])
            try:
                self._helper = DecodeProcess(work, decoded)
            except OSError:  # no fork or shared memory to be had (process or memory limits): same numbers
                self.mode = "thread"
            else:
                if self.helper is not None:
                    self.helper.forked()
            first = 1
            yield chunks[0], decoded
        if first == len(chunks):
            return
        if self.mode == "thread" and self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="rlhab-decode")
        submit = self._submit if self.mode == "process" else lambda rows: self._pool.submit(self.decode, rows)
        ahead = submit(chunks[first])
        for k in range(first, len(chunks)):
            decoded = self._helper.result() if self.mode == "process" else ahead.result()
            if k + 1 < len(chunks):
                ahead = submit(chunks[k + 1])
            yield chunks[k], decoded

    def _submit(self, rows: dict[str, np.ndarray]) -> None:
        payload = self.helper.refresh() if self.helper is not None else None
        if payload is not None:
            self._helper.load(payload)
        self._helper.submit(rows)

    def close(self) -> None:
        """Stop the helper process or thread; a later `each` starts a new one."""
        if self._helper is not None:
            self._helper.close()
            self._helper = None
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
