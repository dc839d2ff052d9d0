"""User-facing errors: each carries one line that names the culprit and what is allowed.

The library raises these; the CLI prints the message and exits with status 2. Anything else
that escapes is a bug, and shows as a traceback on purpose.
"""


class RlhabError(Exception):
    """Bad input from the user (profile, data file, argument). str(err) is the one line.

    A message about one argument starts with the parameter's name (``episodes 0: must be at
    least 1``) and `param` names it, so a front end can say it its own way: the CLI shows the
    flag (``--episodes 0: ...``). `param` is the one thing a front end rewrites; the rest of the
    line, other parameters it mentions included, reads the same to every caller.
    """

    def __init__(self, message: str, *, param: str | None = None):
        super().__init__(message)
        self.param = param


class ProfileError(RlhabError):
    """A mission profile that cannot be found, parsed or validated."""


class WindDataError(RlhabError):
    """A wind file that is missing, unreadable, or cannot hold an episode."""


class StoreError(RlhabError):
    """A dataset or run name that is invalid or not in the store."""


SHOWN_CHARS = 100


def shown(value: object, limit: int = SHOWN_CHARS, *, quote: bool = True) -> str:
    """A user-given value as an error message echoes it: its repr (a string as written, with
    quote=False), on one line and cut to about `limit` characters, so a megabyte of input never
    becomes a megabyte of message."""
    text = value if isinstance(value, str) and not quote else repr(value)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= limit else f"{text[: limit - 1]}… ({len(text):,} characters)"
