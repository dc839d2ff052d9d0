"""Where a sweep runs: `--address` (or RAY_ADDRESS), checked in form and reached before any work.

    none        in this process, without Ray
    local       a private Ray instance on 127.0.0.1 (also what no address means)
    host:port   a Ray cluster's head (its GCS port, 1-65535), reached first with a short timeout

Anything else (``foo``, ``auto``, ``ray://...``, ``http://...``, port 0) is refused with one line
naming where the value came from, before the sweep's folder is touched; so is a head that does
not answer within CONNECT_TIMEOUT_S.
"""

from __future__ import annotations

import os
import re
import socket
from dataclasses import dataclass

from rlhab.errors import RlhabError, shown

CONNECT_TIMEOUT_S = 5.0
MODES = ("none", "local")
_HOST = re.compile(r"^(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,251}[A-Za-z0-9])?)$")
FORMS = "host:port of a Ray cluster's head (port 1-65535), local (a private instance) or none (in this process)"


@dataclass(frozen=True)
class Address:
    """A checked address: `mode` none, local or cluster; host and port for a cluster."""

    mode: str
    host: str | None = None
    port: int | None = None

    @property
    def ray_address(self) -> str | None:
        """What ray.init joins (None: start a private instance)."""
        return f"{self.host}:{self.port}" if self.mode == "cluster" else None


def parse_address(address: str | None, environ: dict[str, str] | None = None) -> Address:
    """`address` (None: $RAY_ADDRESS, else local) checked in form; RlhabError naming its source."""
    environ = os.environ if environ is None else environ
    source, param = ("address", "address")
    if address is None or address == "":
        address = environ.get("RAY_ADDRESS") or None
        source, param = ("RAY_ADDRESS", None)
        if address is None:
            return Address("local")
    text = address.strip()
    if text.lower() in MODES:
        return Address(text.lower())
    host, sep, port = text.rpartition(":")
    why = None
    if "://" in text:
        why = "a URL is not a Ray head's address (Ray Client and dashboard URLs are not supported)"
    elif not sep or not host:
        why = "expected host:port"
    elif not _HOST.match(host):
        why = f"{shown(host, 40)} is not a host name or IP address"
    elif not port.isdigit() or not 1 <= int(port) <= 65535:
        why = f"the port {shown(port, 20)} is not a number from 1 to 65535"
    if why is not None:
        raise RlhabError(f"{source} {shown(address, 60)}: {why}; allowed: {FORMS}", param=param)
    return Address("cluster", host.strip("[]"), int(port))


def check_reachable(addr: Address, timeout_s: float = CONNECT_TIMEOUT_S, source: str = "address") -> None:
    """Open (and close) a TCP connection to a cluster's head, or RlhabError saying what failed."""
    if addr.mode != "cluster":
        return
    try:
        with socket.create_connection((addr.host, addr.port), timeout=timeout_s):
            pass
    except socket.timeout:
        why = f"no answer within {timeout_s:g} s"
    except socket.gaierror as err:
        why = f"the host name does not resolve ({err.strerror or err})"
    except OSError as err:
        why = err.strerror or type(err).__name__
    else:
        return
    raise RlhabError(f"{source} {addr.ray_address}: cannot reach a Ray head there ({why}); start one with ray start --head, "
                     "or run with --address local or none", param="address" if source == "address" else None)  # fmt: skip


def resolve_address(address: str | None, timeout_s: float = CONNECT_TIMEOUT_S) -> Address:
    """`parse_address`, then `check_reachable`: what a sweep does before it opens its folder."""
    addr = parse_address(address)
    check_reachable(addr, timeout_s, "address" if address else "RAY_ADDRESS")
    return addr
