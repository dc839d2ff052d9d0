"""User-facing errors: each carries one line that names the culprit and what is allowed.

The library raises these; the CLI prints the message and exits with status 2. Anything else
that escapes is a bug, and shows as a traceback on purpose.
"""


class RlhabError(Exception):
    """Bad input from the user (profile, data file, CLI argument). str(err) is the one line."""


class ProfileError(RlhabError):
    """A mission profile that cannot be found, parsed or validated."""


class WindDataError(RlhabError):
    """A wind file that is missing, unreadable, or cannot hold an episode."""


class StoreError(RlhabError):
    """A dataset or run name that is invalid or not in the store."""
