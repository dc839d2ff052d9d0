"""Builders for the report's tests: small real runs (rollout + metrics + write_run) in a store.

Runs are flown by the real baseline and by `rlhab evaluate`'s QMIX controller around an untrained,
seeded agent network, so every file the report reads is the genuine article, just small: 3-4
agents, 40 steps, a few episodes.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from rlhab.metrics import episode_metrics
from rlhab.profile import load_profile
from rlhab.rollout import rollout
from rlhab.runs import METRICS_COLUMNS, run_header, write_run, write_train_meta
from rlhab.store import Store, atomic_write_text

TINY = {"episode.steps": 40, "baseline.reassign_interval_steps": 5}


def tiny_profile(agents: int = 3, **overrides):
    base = "four_agents.yaml" if agents == 4 else "six_agents.yaml"
    return load_profile(base, {"agents": agents, **TINY, **overrides})


def untrained_qmix(profile, seed: int = 0):
    """`rlhab evaluate`'s controller around rlhab's QMIX agent network, seeded and untrained."""
    import torch

    from rlhab.controllers.learned import QMIXController
    from rlhab.marl.networks import AgentNet
    from rlhab.marl.policy import QMIXPolicy

    torch.manual_seed(seed)
    agent = AgentNet(profile.obs_size(), profile.agents, 3, (32, 32))
    spec = {"agent_names": [f"balloon_{i}" for i in range(profile.agents)], "obs_size": profile.obs_size(), "n_agents": profile.agents, "n_actions": 3}
    return QMIXController(QMIXPolicy(agent, spec, {"hidden_sizes": (32, 32)}), fingerprint=f"untrained-{seed}")


def make_run(store: Store, winds, profile, controller, kind: str, seed: int = 0, episodes=range(4), meta: dict | None = None) -> Path:
    """Fly `controller` and write a run folder under the store; returns it."""
    traj = rollout(profile, winds, controller, seed, list(episodes))
    rows = episode_metrics(traj, profile)
    run_dir = store.new_run_dir(kind, Path(profile.name).stem)
    return write_run(run_dir, kind, controller.name, profile, traj, rows, meta)


def make_train_run(store: Store, profile, rows: int = 30) -> Path:
    """A training run folder with a metrics.csv in the contract's columns (curves rising linearly)."""
    return write_train_run(store.new_run_dir("train", Path(profile.name).stem), profile, rows=rows)


def write_train_run(run_dir: Path, profile, seed: int = 0, rows: int = 30, offset: float = 0.0) -> Path:
    """A training run folder of `seed` in `run_dir`: metrics.csv rising linearly (group TWR
    0.3 + 0.02 k + offset at row k, evaluations every 10th row), run.json saying finished."""
    run_dir.mkdir(parents=True, exist_ok=True)
    cols = METRICS_COLUMNS
    lines = []
    for k in range(rows):
        row = {c: "" for c in cols}
        row.update({"env_steps": str(1000 * (k + 1)), "episodes": str(k), "wall_s": str(k),
                    "charts/episode_reward": str(100.0 + 10 * k), "charts/group_twr": str(0.3 + 0.02 * k + offset),
                    "charts/separation_ratio": str(0.2 + 0.01 * k), "charts/epsilon": str(1.0 - k / rows)})  # fmt: skip
        if k % 10 == 9:
            row.update({"eval/episode_reward": str(120.0 + 10 * k), "eval/group_twr": str(0.35 + 0.02 * k + offset), "eval/separation_ratio": str(0.25 + 0.01 * k)})
        lines.append(row)
    with open(run_dir / "metrics.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(lines)
    atomic_write_text(run_dir / "profile.yaml", profile.to_yaml())
    winds = {"forecast": profile.winds.forecast, "truth": profile.winds.truth}
    write_train_meta(run_dir, {**run_header("train", "qmix", profile.name, profile.agents, seed, rows, winds, "2025-01-01T00:00:00+00:00"), "status": "finished"})
    return run_dir


def write_valued_run(run_dir: Path, kind: str, controller: str, profile, traj, values: dict[str, list[float]], meta: dict | None = None) -> Path:
    """A run folder of real trajectories whose episode rows carry the given metric values, episode
    by episode (the other metrics are the rollout's): hand-checkable numbers for the report."""
    rows = episode_metrics(traj, profile)
    for metric, vs in values.items():
        assert len(vs) == len(rows), (metric, len(vs), len(rows))
        for row, v in zip(rows, vs):
            row[metric] = float(v)
    return write_run(run_dir, kind, controller, profile, traj, rows, meta)


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def read_json(path: Path):
    return json.loads(Path(path).read_text(encoding="utf-8"))


# ---- headless Chromium over the DevTools protocol (stdlib only: a minimal WebSocket client) ------
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--disable-default-apps", "--disable-extensions", "--mute-audio",
]  # fmt: skip


def chromium_path() -> str | None:
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


class _WebSocket:
    """Just enough of RFC 6455 for the DevTools protocol: masked text frames out, frames in."""

    def __init__(self, url: str, timeout_s: float):
        import base64
        import os
        import socket
        from urllib.parse import urlparse

        u = urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode("ascii")
        self.sock.sendall(
            (f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
             f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode("ascii")
        )  # fmt: skip
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            head += chunk
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"DevTools refused the WebSocket: {head[:200]!r}")
        self.buf = head.split(b"\r\n\r\n", 1)[1]

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def send(self, text: str) -> None:
        import os
        import struct

        data = text.encode("utf-8")
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else bytes([0x80 | 127]) + struct.pack(">Q", n))
        mask = os.urandom(4)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def recv(self) -> str:
        import struct

        parts = []
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            payload = self._read(n)
            opcode = b0 & 0x0F
            if opcode == 0x8:
                raise ConnectionError("DevTools closed the WebSocket")
            if opcode in (0x9, 0xA):  # ping / pong: not used by DevTools
                continue
            parts.append(payload)
            if b0 & 0x80:
                return b"".join(parts).decode("utf-8")

    def close(self) -> None:
        self.sock.close()


def load_in_chromium(html_path: Path, profile_dir: Path, timeout_s: float = 60.0) -> dict:
    """Open a page in headless Chromium; return its images' state, console errors and every URL it asked for.

    -> {"images": [{"src_kind", "complete", "width", "height"}], "errors": [str], "requests": [url], "title": str}
    """
    import subprocess
    import time
    import urllib.request

    proc = subprocess.Popen(
        [chromium_path(), *CHROMIUM_FLAGS, f"--user-data-dir={profile_dir}", "--remote-debugging-port=0", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    ws = None
    try:
        port_file = Path(profile_dir) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout_s
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("Chromium did not start its DevTools server")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        pages = []
        local = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never via a proxy
        while not pages:
            with local.open(f"http://127.0.0.1:{port}/json/list", timeout=timeout_s) as resp:
                pages = [t for t in json.loads(resp.read()) if t.get("type") == "page"]
            if not pages:
                if time.monotonic() > deadline:
                    raise RuntimeError("Chromium opened no page")
                time.sleep(0.1)
        ws = _WebSocket(pages[0]["webSocketDebuggerUrl"], timeout_s)
        errors: list[str] = []
        requests: list[str] = []
        next_id = [0]

        def call(method: str, params: dict | None = None, wait_event: str | None = None) -> dict:
            next_id[0] += 1
            my_id = next_id[0]
            ws.send(json.dumps({"id": my_id, "method": method, "params": params or {}}))
            result = None
            event_seen = wait_event is None
            while result is None or not event_seen:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"Chromium did not answer {method}")
                msg = json.loads(ws.recv())
                m = msg.get("method")
                if msg.get("id") == my_id:
                    if "error" in msg:
                        raise RuntimeError(f"{method}: {msg['error']}")
                    result = msg.get("result", {})
                elif m == wait_event:
                    event_seen = True
                elif m == "Runtime.consoleAPICalled" and msg["params"].get("type") in ("error", "assert"):
                    errors.append("console: " + " ".join(str(a.get("value", a.get("description", ""))) for a in msg["params"].get("args", [])))
                elif m == "Runtime.exceptionThrown":
                    errors.append("exception: " + str(msg["params"]["exceptionDetails"].get("text")))
                elif m == "Log.entryAdded" and msg["params"]["entry"].get("level") == "error":
                    errors.append("log: " + str(msg["params"]["entry"].get("text")))
                elif m == "Network.requestWillBeSent":
                    requests.append(msg["params"]["request"]["url"])
            return result

        for domain in ("Runtime", "Log", "Page", "Network"):
            call(f"{domain}.enable")
        call("Page.navigate", {"url": Path(html_path).resolve().as_uri()}, wait_event="Page.loadEventFired")
        probe = """(async () => {
            const imgs = Array.from(document.images);
            await Promise.all(imgs.map(i => i.decode().catch(() => null)));
            return JSON.stringify({title: document.title, images: imgs.map(i => ({
                src_kind: i.src.slice(0, i.src.indexOf(',') > 0 ? i.src.indexOf(',') : 40),
                complete: i.complete, width: i.naturalWidth, height: i.naturalHeight}))});
        })()"""
        res = call("Runtime.evaluate", {"expression": probe, "awaitPromise": True, "returnByValue": True})
        page = json.loads(res["result"]["value"])
        time.sleep(0.2)  # let late console messages arrive
        call("Runtime.evaluate", {"expression": "1", "returnByValue": True})
        return {**page, "errors": errors, "requests": requests}
    finally:
        if ws is not None:
            ws.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
