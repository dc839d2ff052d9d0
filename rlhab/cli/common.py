"""Shared CLI plumbing: one console, the profile options, the error boundary and the flag names.

Library errors (`RlhabError`) become one red line on stderr and exit status 2, the parameter
the error names (`err.param`) written as the command's flag (``episodes 0: ...`` ->
``--episodes 0: ...``); Ctrl-C becomes exit status 130 after the command has had its chance to save.
"""

from __future__ import annotations

import errno
import functools
import inspect
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Optional, get_args, get_type_hints

import typer
from rich.console import Console
from rich.markup import escape

from rlhab.errors import RlhabError, shown
from rlhab.profile import DEFAULT_PROFILE, check_seed, load_profile, parse_override
from rlhab.report.animate import animate_episode
from rlhab.runs import load_run


def _width(stream) -> int | None:
    """Terminal width on a terminal; 120 columns when piped, so tables are not cut at 80."""
    if os.environ.get("COLUMNS", "").isdigit():
        return int(os.environ["COLUMNS"])
    return None if stream.isatty() else 120


console = Console(width=_width(sys.stdout))
err_console = Console(stderr=True, width=_width(sys.stderr))

# None means "not given" (`rlhab train --resume` refuses a profile); the library resolves the default
PROFILE_HELP = f"a bundled profile's name (six_agents.yaml) or a YAML file's path, ./NAME.yaml for one here (default: {DEFAULT_PROFILE})"
ProfileOpt = typer.Option(None, "--profile", "-p", help=PROFILE_HELP, show_default=False)
SetOpt = typer.Option(None, "--set", help="override a profile key, e.g. --set episode.steps=100 (repeatable)")

def command_flags(fn: Callable[..., Any], params: dict[str, str] | None = None) -> dict[str, str]:
    """Library parameter name -> the long flag of the command's option that feeds it: each option's
    own name, and `params` (library parameter -> the command's parameter) where the names differ."""
    flags = {}
    for name, p in inspect.signature(fn).parameters.items():
        decls = getattr(p.default, "param_decls", None) if isinstance(p.default, typer.models.OptionInfo) else None
        long = [d for d in decls or () if d.startswith("--")]
        if long:
            flags[name] = long[0]
    flags.update({lib: flags[opt] for lib, opt in (params or {}).items() if opt in flags})
    return flags


def flag_message(err: RlhabError, flags: dict[str, str]) -> str:
    """The error's line as the command's user knows it: the parameter it is about (`err.param`, the
    one name a library error carries) written as the command's flag, the rest as the library wrote it."""
    text, param = str(err), getattr(err, "param", None)
    if param not in flags:
        return text
    if text == param or text.startswith((f"{param} ", f"{param}:")):
        return flags[param] + text[len(param) :]
    return f"{flags[param]}: {text}"


MAX_MESSAGE_CHARS = 2000
# the file system's faults (whichever file): one line naming the path, not a traceback
_FS_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EISDIR,
              errno.EEXIST, errno.ENAMETOOLONG, errno.ELOOP, errno.EFBIG, errno.EIO, errno.ENOENT}  # fmt: skip


def fail(message: str) -> None:
    """Print one error line (however long or multi-line the message) and exit with status 2."""
    err_console.print(f"[bold red]error:[/] {escape(shown(message, MAX_MESSAGE_CHARS, quote=False))}", highlight=False, soft_wrap=True)
    raise typer.Exit(2)


def _path_arg(text: str) -> Path | str:
    """A path option's value; '' stays '' (click would make it '.', this folder) to be refused."""
    return Path(text) if text else ""


def _is_path(annotation: Any) -> bool:
    return annotation is Path or Path in get_args(annotation) or any(Path in get_args(a) for a in get_args(annotation))


def _check_args(flags: dict[str, str], kwargs: dict[str, Any], paths: set[str]) -> None:
    """What holds for every command's arguments, before any work: finite numbers, seeds in the
    one seed range, no empty paths."""
    for name, value in kwargs.items():
        flag = flags.get(name, name)
        if isinstance(value, float) and not math.isfinite(value):
            fail(f"{flag} {value}: must be a finite number")
        if name in paths and (value == "" or (isinstance(value, list) and "" in value)):
            fail(f"{flag} '': an empty path names no file or folder (use . for this folder)")
        if name == "seed" and value is not None:
            check_seed(value)


def guarded(fn: Callable[..., Any] | None = None, *, params: dict[str, str] | None = None) -> Any:
    """Run a command body, turning user errors into one line and exit status 2.

    Every argument is checked first (`_check_args`); an OSError from the file system that a
    library call did not already explain becomes one line naming the path. `params` maps the
    library's parameter names to the command's where they differ (``{"out_dir": "out"}``), so an
    error about one shows the command's flag. Use as ``@guarded`` or ``@guarded(params=...)``."""
    if fn is None:
        return functools.partial(guarded, params=params)
    flags = command_flags(fn, params)
    paths = set()
    hints = get_type_hints(fn)
    for name, p in inspect.signature(fn).parameters.items():
        if isinstance(p.default, typer.models.ParameterInfo) and _is_path(hints.get(name)):
            paths.add(name)
            if p.default.parser is None:
                p.default.parser = _path_arg

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            _check_args(flags, kwargs, paths)
            return fn(*args, **kwargs)
        except RlhabError as err:
            fail(flag_message(err, flags))
        except OSError as err:
            if err.errno not in _FS_ERRNOS or not err.filename:
                raise
            fail(f"{err.filename}: {err.strerror}")
        except KeyboardInterrupt:
            err_console.print("[yellow]interrupted[/]")
            raise typer.Exit(130)

    return wrapper


def load_profile_cli(profile: str | None, sets: Optional[list[str]]):
    """The profile of --profile (None: the default) with the --set overrides applied."""
    overrides = dict(parse_override(s) for s in (sets or []))
    return load_profile(profile, overrides)


def is_tty() -> bool:
    return sys.stderr.isatty()


def progress_columns() -> tuple:
    """The columns of every episode-steps progress bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())


def print_summary(summary: dict) -> None:
    """Mean ± std and median of every metric (the `rlhab baseline` / `rlhab evaluate` table)."""
    from rich.table import Table

    table = Table()
    table.add_column("metric")
    table.add_column("mean ± std", justify="right")
    table.add_column("median", justify="right")
    for name, s in summary.items():  # METRIC_COLUMNS, then no_fly_fraction where the profile has zones
        fmt = "{:,.0f}" if name == "episode_reward" else "{:.3f}" if s["mean"] < 10 else "{:.1f}"
        table.add_row(name, f"{fmt.format(s['mean'])} ± {fmt.format(s['std'])}", fmt.format(s["median"]))
    console.print(table)


def check_gif(animate) -> None:
    if animate is not None and animate.suffix.lower() != ".gif":
        fail(f"--animate {animate}: the file name must end in .gif")


def write_animation(run_dir, animate) -> None:
    """Render episode 0 of a finished run folder as a GIF and say where it went."""
    run = load_run(run_dir)
    path = animate_episode(run.trajectories(), run.profile, animate, episode=0)
    console.print(f"animation of episode 0 written to {path}", highlight=False)
