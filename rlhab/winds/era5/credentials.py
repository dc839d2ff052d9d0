"""CDS credentials, found the way cdsapi finds them, and kept out of every message.

``~/.cdsapirc`` (or $CDSAPI_RC) with ``url:`` and ``key:``, or CDSAPI_URL / CDSAPI_KEY. The key
is passed to the client only: it is redacted from every message and never written anywhere.
"""

from __future__ import annotations

import os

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
    if ":" in key:
        raise CdsCredentialsError(
            f"the CDS key (from CDSAPI_KEY or {rc_path()}) looks like an old 'UID:KEY' pair; the new Climate Data Store "
            "takes the personal access token shown on your CDS profile page"
        )
    return url, key


class Redactor:
    """Replaces the key by *** in a message."""

    def __init__(self, key: str):
        self.key = key

    def __call__(self, text: str) -> str:
        return text.replace(self.key, "***") if self.key else text
