"""The dataset store shared by every subcommand.

Layout under ``RLHAB_HOME`` (default: the user's cache directory)::

    datasets/<name>.nc      a wind field in the ERA5 layout
    datasets/<name>.json    its manifest: source, request or recipe, sha256, created, rlhab version
    runs/<kind>/<id>/       baseline, evaluation and training runs

Every write goes to a temporary file in the same folder and is renamed into place, so a reader
never sees half a file; a manifest is written after its data, so a dataset without a manifest
(or whose sha256 disagrees) is never taken as complete. User-given names are validated: they
never become paths outside the store.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import hashlib
import json
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from rlhab.errors import StoreError, shown
from rlhab.version import __version__

def _file_mode() -> int:
    """rw for whoever the umask allows (mkstemp's files start private, 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _file_mode()
_DISK_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG, errno.EIO}  # the disk's fault, whichever file
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


def validate_name(name: str, what: str = "dataset name") -> str:
    """A store name: letters, digits, '.', '_' and '-', starting alphanumeric, no '..'."""
    if not isinstance(name, str) or not _NAME_RE.match(name) or ".." in name:
        raise StoreError(
            f"{what} {name!r} is not allowed: use 1-128 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit, without '..'"
        )
    return name


PATH_MAX_BYTES = 4096  # Linux's PATH_MAX: a longer path cannot be opened at all
NAME_MAX_BYTES = 255  # one folder or file name


def check_path(path: Path | str, what: str, param: str | None = None) -> Path:
    """`path` if the system can use it, else StoreError naming `what` (a flag or a variable) and
    saying in words what is wrong, showing only the start of the path."""
    raw = os.fsencode(str(path))
    head = shown(str(path), 60, quote=False)
    if len(raw) > PATH_MAX_BYTES:
        raise StoreError(f"{what} {head}: the path is {len(raw):,} bytes long; at most {PATH_MAX_BYTES:,} are allowed", param=param)
    long = next((part for part in raw.split(b"/") if len(part) > NAME_MAX_BYTES), None)
    if long is not None:
        raise StoreError(f"{what} {head}: a folder or file name in the path is {len(long):,} bytes long; at most "
                         f"{NAME_MAX_BYTES} are allowed", param=param)  # fmt: skip
    return Path(path)


def default_home() -> Path:
    env = os.environ.get("RLHAB_HOME")
    if env:
        home = check_path(Path(env).expanduser(), "RLHAB_HOME")
        if home.is_symlink() and not home.exists():
            raise StoreError(f"RLHAB_HOME {home}: is a dangling symbolic link (it points to {os.readlink(home)}, which does not exist)")
        if home.exists() and not home.is_dir():
            raise StoreError(f"RLHAB_HOME {home}: exists and is not a folder (the store is a folder)")
        return home
    import platformdirs

    return Path(platformdirs.user_cache_dir("rlhab"))


def fs_problem(err: OSError) -> str:
    """What went wrong, in words (``No space left on device``)."""
    return err.strerror or type(err).__name__


def make_dir(folder: Path, param: str | None = None) -> Path:
    """mkdir -p, or StoreError naming the folder and the problem (a file in the way, read-only, ...)."""
    folder = Path(folder)
    if str(folder) == "":
        raise StoreError(f"{param or 'folder'} '': an empty path is not a folder (use . for this one)", param=param)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise StoreError(f"{folder}: exists and is not a folder", param=param) from None
    except OSError as err:
        raise StoreError(f"{folder}: cannot create the folder ({fs_problem(err)})", param=param) from None
    if not folder.is_dir():
        raise StoreError(f"{folder}: exists and is not a folder", param=param)
    return folder


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


@contextlib.contextmanager
def atomic_path(final: Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `final`; rename it onto `final` only if the block succeeds.

    A file-system failure (full or read-only disk, a file or folder in the way) while creating,
    writing or renaming is a StoreError naming `final`: one line, never half a file."""
    final = Path(final)
    if final.is_dir():
        raise StoreError(f"{final}: is a folder, not a file")
    make_dir(final.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=suffix or ".part", dir=final.parent)
    except OSError as err:
        raise StoreError(f"{final}: cannot be written ({fs_problem(err)})") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, _FILE_MODE)
        os.replace(tmp_path, final)
    except OSError as err:
        if err.errno is None or (err.filename not in (None, str(tmp_path), str(final)) and err.errno not in _DISK_ERRNOS):
            raise  # not the file system's (a network error is an OSError too), or about another file the block read
        raise StoreError(f"{final}: cannot be written ({fs_problem(err)})") from None
    finally:
        with contextlib.suppress(OSError):
            tmp_path.unlink()


def atomic_write_bytes(final: Path, data: bytes) -> None:
    with atomic_path(final) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def atomic_write_text(final: Path, text: str) -> None:
    atomic_write_bytes(final, text.encode("utf-8"))


def atomic_write_json(final: Path, obj: Any) -> None:
    atomic_write_text(final, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def check_out_file(out: Path | str | None, param: str = "out") -> Path | None:
    """A file to write (None: the store picks), checked before any work: not a folder, not under a file."""
    if out is None:
        return None
    if str(out) == "":
        raise StoreError(f"{param} '': an empty path names no file", param=param)
    out = check_path(Path(out).expanduser(), param, param)
    if out.is_dir():
        raise StoreError(f"{param} {out}: is a folder; give a file name (e.g. {out / 'winds.nc'})", param=param)
    for p in out.parents:
        if p.exists():
            if not p.is_dir():
                raise StoreError(f"{param} {out}: {p} exists and is not a folder", param=param)
            break
    return out


def new_stamped_dir(base: Path, label: str) -> Path:
    """base/<label>-<UTC timestamp>[-k]/, created empty and unique (for runs and reports)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    make_dir(base)
    for k in range(1000):
        cand = base / (f"{label}-{stamp}" + (f"-{k}" if k else ""))
        try:
            cand.mkdir()
            return cand
        except FileExistsError:
            continue
        except OSError as err:
            raise StoreError(f"{cand}: cannot create the folder ({fs_problem(err)})") from None
    raise StoreError(f"could not create a new folder under {base}")


@dataclass(frozen=True)
class Store:
    """Paths and manifests under one root. Cheap to construct; creates folders on first write."""

    root: Path

    @classmethod
    def default(cls) -> "Store":
        return cls(default_home())

    @property
    def datasets_dir(self) -> Path:
        return self.root / "datasets"

    @property
    def runs_dir(self) -> Path:
        return self.root / "runs"

    # ---- datasets -------------------------------------------------------------------------
    def dataset_path(self, name: str) -> Path:
        return self.datasets_dir / f"{validate_name(name)}.nc"

    def manifest_path(self, name: str) -> Path:
        return self.datasets_dir / f"{validate_name(name)}.json"

    def has_dataset(self, name: str, verify: bool = False) -> bool:
        """True when both the data and its manifest exist (and, with verify, the sha256 agrees)."""
        data, man = self.dataset_path(name), self.manifest_path(name)
        if not (data.is_file() and man.is_file()):
            return False
        if verify:
            try:
                man = self.read_manifest(name)
                return isinstance(man, dict) and man.get("sha256") == sha256_file(data)
            except (OSError, ValueError, StoreError):  # a corrupt manifest vouches for nothing
                return False
        return True

    def read_manifest(self, name: str) -> dict[str, Any]:
        try:
            return json.loads(self.manifest_path(name).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise StoreError(f"dataset {name!r} is not in the store ({self.datasets_dir})") from None
        except json.JSONDecodeError as err:
            raise StoreError(f"dataset {name!r}: manifest {self.manifest_path(name)} is corrupt ({err})") from None

    def register_dataset(self, name: str, data_file: Path, manifest: dict[str, Any]) -> Path:
        """Move a finished netCDF file into the store and write its manifest last.

        `data_file` should lie on the same file system (e.g. from `atomic_path` under the
        datasets folder); it is renamed, not copied.
        """
        final = self.dataset_path(name)
        make_dir(final.parent)
        man_path = self.manifest_path(name)
        if man_path.exists():
            man_path.unlink()  # the old manifest must not vouch for the new data
        try:
            os.chmod(data_file, _FILE_MODE)
            os.replace(data_file, final)
        except OSError as err:
            raise StoreError(f"{final}: cannot be written ({fs_problem(err)})") from None
        full = {
            "name": name,
            "created": utc_now(),
            "rlhab_version": __version__,
            **manifest,
            "sha256": sha256_file(final),
            "bytes": final.stat().st_size,
        }
        atomic_write_json(man_path, full)
        return final

    @contextlib.contextmanager
    def new_dataset_file(self, name: str) -> Iterator[Path]:
        """A temporary path in the datasets folder to write a netCDF file into, then register."""
        validate_name(name)
        make_dir(self.datasets_dir)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".nc.part", dir=self.datasets_dir)
        except OSError as err:
            raise StoreError(f"{self.datasets_dir}: cannot write a dataset ({fs_problem(err)})") from None
        os.close(fd)
        tmp_path = Path(tmp)
        try:
            yield tmp_path
        finally:
            if tmp_path.exists():
                tmp_path.unlink()

    def list_datasets(self) -> list[dict[str, Any]]:
        if not self.datasets_dir.is_dir():
            return []
        out = []
        for man in sorted(self.datasets_dir.glob("*.json")):
            try:
                info = json.loads(man.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                continue
            if (self.datasets_dir / f"{man.stem}.nc").is_file():
                out.append(info)
        return out

    # ---- runs -----------------------------------------------------------------------------
    def new_run_dir(self, kind: str, label: str) -> Path:
        """runs/<kind>/<label>-<UTC timestamp>[-k]/, created empty and unique."""
        validate_name(kind, "run kind")
        label = validate_name(re.sub(r"[^A-Za-z0-9._-]", "-", label).strip("-.") or "run", "run label")
        return new_stamped_dir(self.runs_dir / kind, label)

    def list_runs(self, kind: str | None = None) -> list[Path]:
        kinds = [kind] if kind else sorted(p.name for p in self.runs_dir.glob("*") if p.is_dir())
        runs: list[Path] = []
        for k in kinds:
            runs.extend(sorted(p for p in (self.runs_dir / k).glob("*") if p.is_dir()))
        return runs
