"""What can go wrong talking to the Climate Data Store (each a one-line `RlhabError`)."""

from __future__ import annotations

from rlhab.errors import RlhabError


class CdsError(RlhabError):
    """The Climate Data Store could not deliver (network, server, job failure, bad delivery)."""


class CdsCredentialsError(CdsError):
    """Missing, malformed or rejected CDS credentials."""


class CdsRefusedError(CdsError):
    """The CDS refused a request as too large (its cost limits)."""
