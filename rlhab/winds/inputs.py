"""The text forms users hand the wind tools, checked once: values echoed in messages, URLs."""

from __future__ import annotations

import urllib.parse

from rlhab.errors import RlhabError

ALLOWED_SCHEMES = ("https", "http")


def echo(value, limit: int = 100) -> str:
    """A user's value as a message echoes it: at most `limit` characters (str as is, else repr)."""
    text = value if isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def check_url(url: str, what: str, error: type[RlhabError] = RlhabError, shown: str | None = None,
              param: str | None = None) -> str:
    """`url` if it is http(s)://host..., else `error` saying which schemes are allowed.

    `shown` is what the message prints instead of the url (e.g. with its secrets redacted); `param`
    is the argument it came from, where it came from one (the CLI writes it as its flag).
    """
    try:
        parts = urllib.parse.urlsplit(str(url))
        host = parts.hostname
    except ValueError:  # e.g. an unbalanced [ in the host
        parts, host = None, None
    if parts is None or parts.scheme.lower() not in ALLOWED_SCHEMES or not host:
        raise error(
            f"{what} {echo(str(url) if shown is None else shown)!r} is not allowed: give an http:// or https:// URL "
            "with a host, e.g. https://host/path",
            param=param,
        )
    return str(url)
