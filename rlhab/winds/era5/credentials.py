"""CDS credentials, found the way cdsapi finds them, and kept out of every message.

``~/.cdsapirc`` (or $CDSAPI_RC) with ``url:`` and ``key:``, or CDSAPI_URL / CDSAPI_KEY. The key
is passed to the client only: `Redactor` takes it (and any user:password@ in a URL) out of every
message the fetcher emits, and it is never written anywhere.
"""

from __future__ import annotations

import os
import re
import urllib.parse

from rlhab.winds.inputs import check_url
from rlhab.winds.era5.errors import CdsCredentialsError


def rc_path() -> str:
    return os.environ.get("CDSAPI_RC", "~/.cdsapirc")


def cds_credentials() -> tuple[str, str]:
    """(url, key) the way cdsapi finds them, or a CdsCredentialsError saying what to do."""
    from cdsapi.api import get_url_key_verify

    try:
        url, key, _ = get_url_key_verify(None, None, None)
    except Exception:  # cdsapi raises a bare Exception for a missing/incomplete configuration
        raise CdsCredentialsError(
            f"no Climate Data Store credentials: create {rc_path()} with the lines 'url: https://cds.climate.copernicus.eu/api' "
            "and 'key: <your personal access token>' (from your CDS profile page), or set CDSAPI_URL and CDSAPI_KEY"
        ) from None
    url, key = str(url).strip(), str(key).strip()
    redact = Redactor(key, url)
    if ":" in key:
        raise CdsCredentialsError(
            f"the CDS key (from CDSAPI_KEY or {rc_path()}) looks like an old 'UID:KEY' pair; the new Climate Data Store "
            "takes the personal access token shown on your CDS profile page"
        )
    check_url(url, f"the CDS url (from CDSAPI_URL or {rc_path()})", CdsCredentialsError, shown=redact(url))
    return url, key


_USERINFO = re.compile(r"(?i)\b([a-z][a-z0-9+.-]*://)[^/\s]*@")  # to the last @ before the path: a password may hold @


class Redactor:
    """Keeps secrets out of a message: the key, the userinfo (user:password@) of the CDS url
    and of any URL in the text become ***."""

    def __init__(self, key: str, url: str = ""):
        try:
            user, password = urllib.parse.urlsplit(url).username, urllib.parse.urlsplit(url).password
        except ValueError:
            user = password = None
        # a url's password stands alone in a message only when it is long enough not to be a common word
        found = [p for p in (password, f"{user}:{password}" if user and password else None) if p and len(p) >= 4]
        self.secrets = sorted({s for s in [key, *found] if s}, key=len, reverse=True)  # longest first

    def __call__(self, text: str) -> str:
        text = _USERINFO.sub(r"\1***@", str(text))
        for secret in self.secrets:
            text = text.replace(secret, "***")
        return text
