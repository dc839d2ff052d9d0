"""One writer per folder: an exclusive lock held for the life of a run, report or sweep; and the
checks an output folder gets before any work.

    <folder>/.lock    the holder's PID while it runs; removed when it ends

The lock is `fcntl.flock` on that file, so the kernel releases it when the holder dies (kill -9
included): a `.lock` left behind by a killed run never blocks the run that resumes it. A second
writer is refused at once with one line naming the holder's PID.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path
from typing import Iterator

from rlhab.errors import StoreError
from rlhab.store import check_path, make_dir

LOCK_FILE = ".lock"


@contextlib.contextmanager
def folder_lock(folder: Path, param: str | None = None) -> Iterator[Path]:
    """Create `folder` if need be and hold its lock for the block; StoreError if another holds it.

    `param` names the argument the folder came from, for the error line (e.g. "out")."""
    folder = Path(folder)
    make_dir(folder, param)
    path = folder / LOCK_FILE
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise StoreError(f"{path}: cannot create the folder's lock file ({err.strerror})", param=param) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = _read_pid(fd)
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise StoreError(f"{path}: cannot lock the folder ({err.strerror})", param=param) from None
            raise StoreError(
                f"{folder}: in use by another rlhab process (PID {holder}); wait for it to end or choose another folder",
                param=param,
            ) from None
        # the holder before us may have removed the file between our open and our lock: retry on the new one
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield path
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)  # releases the lock, after the file is gone


def check_out_dir(out: Path | str | None, param: str = "out_dir") -> Path | None:
    """An output folder as given (None: the caller picks one), checked before any work: not empty,
    not a file, not under a file."""
    if out is None:
        return None
    if str(out) == "":
        raise StoreError(f"{param} '': an empty path is not a folder (use . for this one)", param=param)
    out = check_path(Path(out).expanduser(), param, param)
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                raise StoreError(f"{param} {out}: {'exists' if p == out else f'{p} exists'} and is not a folder", param=param)
            break
    return out


def _read_pid(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return text if text.isdigit() else "unknown"
