"""What the data-command tests share: stand-in HTTP servers on 127.0.0.1 and the CLI error check.

`LoopbackServer` runs a handler class on a free port in a daemon thread (a context manager);
`send_file` answers a GET/HEAD with bytes the way a download server does (Accept-Ranges,
``Range: bytes=N-`` -> 206 + Content-Range, 416 past the end) and can drop the connection
half-way through the body to play a network failure.
"""

from __future__ import annotations

import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class LoopbackServer:
    """Start/stop of a ThreadingHTTPServer on 127.0.0.1; subclasses say which handler."""

    def __init__(self, port: int = 0):
        self._port = port
        self._server: ThreadingHTTPServer | None = None

    def handler(self) -> type[BaseHTTPRequestHandler]:
        raise NotImplementedError

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self._server.server_address[1]}"

    def start(self):
        self._server = ThreadingHTTPServer(("127.0.0.1", self._port), self.handler())
        self._server.daemon_threads = True
        threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def send_file(h: BaseHTTPRequestHandler, body: bytes, content_type: str, head: bool = False, drop: bool = False) -> None:
    """Serve `body` (or the part a Range header asks for); `drop`: half of it, then hang up."""
    rng = h.headers.get("Range", "")
    start = int(rng[6:].split("-")[0]) if rng.startswith("bytes=") else 0
    if start and start >= len(body):
        h.send_response(416)
        h.send_header("Content-Range", f"bytes */{len(body)}")
        h.send_header("Content-Length", "0")
        h.end_headers()
        return
    chunk = body[start:]
    h.send_response(206 if start else 200)
    h.send_header("Content-Type", content_type)
    h.send_header("Accept-Ranges", "bytes")
    h.send_header("Content-Length", str(len(chunk)))
    if start:
        h.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
    h.end_headers()
    if head:
        return
    if drop:
        h.wfile.write(chunk[: len(chunk) // 2])
        h.wfile.flush()
        h.connection.shutdown(socket.SHUT_RDWR)
        h.close_connection = True
        return
    h.wfile.write(chunk)


def one_error_line(result) -> str:
    """Exit 2, no traceback, exactly one error line and it comes last (progress lines may precede it)."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], result.stderr
    return errors[0]


def listening_addresses(root_pid: int) -> list[str]:
    """The local addresses of every listening TCP socket held by `root_pid` or its descendants
    (from /proc: Linux only), e.g. ['127.0.0.1:43291', '::1:44763']; IPv4-mapped IPv6 addresses
    read as their IPv4 address."""
    import ipaddress
    import os

    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            children.setdefault(ppid, []).append(int(entry))
    tree, todo = set(), [root_pid]
    while todo:
        pid = todo.pop()
        tree.add(pid)
        todo += children.get(pid, [])
    inodes = set()
    for pid in tree:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
                if link.startswith("socket:["):
                    inodes.add(link[8:-1])
        except OSError:
            continue
    found = []
    for table, width in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                cols = line.split()
                if cols[3] != "0A" or cols[9] not in inodes:  # 0A: LISTEN
                    continue
                hex_ip, hex_port = cols[1].split(":")
                raw = bytes.fromhex(hex_ip)
                # /proc writes the address as 32-bit words in host (little-endian) order
                raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                ip = ipaddress.ip_address(raw[:width])
                ip = getattr(ip, "ipv4_mapped", None) or ip  # ::ffff:127.0.0.1 is 127.0.0.1
                found.append(f"{ip}:{int(hex_port, 16)}")
    return found


def closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on (bound, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class UnansweredPort:
    """A listener on 127.0.0.1 whose accept queue is full, so a new connection's handshake is never
    answered and connect() waits for its timeout: a head that hangs, without leaving the machine."""

    def __enter__(self) -> int:
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(0)
        port = self.srv.getsockname()[1]
        self.fillers = [socket.socket() for _ in range(3)]
        for c in self.fillers:
            c.setblocking(False)
            c.connect_ex(("127.0.0.1", port))
        return port

    def __exit__(self, *exc) -> None:
        for c in self.fillers:
            c.close()
        self.srv.close()
