"""Shared fixtures: real simulator subprocesses on 127.0.0.1, always stopped.

`sitl_server(mission=..., speedup=..., seed=..., extra_args=[...])` starts
`python -m sitl --listen tcp:127.0.0.1:0 ...`, waits for its one "listening" line
(docs/interfaces.md §2) and returns a `SitlServer` with `.url` and `.port`. Every process a
test starts is killed at teardown, also when the test fails.
"""

from __future__ import annotations

import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LISTENING = re.compile(r"^humaq-sitl listening (tcp:(\S+):(\d+)) mission=(\S+) speedup=(\S+)")
START_TIMEOUT_S = 60.0  # generous: two cores shared by several test runs


@dataclass
class SitlServer:
    """A running `python -m sitl` subprocess."""

    proc: subprocess.Popen
    url: str
    host: str
    port: int
    mission: str
    args: list[str] = field(default_factory=list)

    def stop(self) -> int | None:
        """SIGTERM, then SIGKILL if it does not exit; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
        return self.proc.returncode


def start_sitl(
    mission: str = "indoor",
    speedup: float = 10.0,
    seed: int = 1,
    extra_args: list[str] | None = None,
) -> SitlServer:
    """Start the simulator on a free port and wait for its listening line."""
    args = [
        sys.executable, "-m", "sitl", "--listen", "tcp:127.0.0.1:0", "--mission", mission,
        "--speedup", str(speedup), "--seed", str(seed), *(extra_args or []),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + START_TIMEOUT_S
    try:
        while time.monotonic() < deadline:
            if not sel.select(timeout=0.5):
                if proc.poll() is not None:
                    break
                continue
            line = proc.stdout.readline()
            if not line:
                break
            m = LISTENING.match(line.strip())
            if m:
                return SitlServer(proc, m.group(1), m.group(2), int(m.group(3)), m.group(4), args)
        err = proc.stderr.read() if proc.poll() is not None else ""
        raise RuntimeError(f"simulator did not report listening: {' '.join(args)}\n{err}")
    except BaseException:
        SitlServer(proc, "", "", 0, mission).stop()
        raise
    finally:
        sel.close()


@pytest.fixture
def sitl_server() -> Iterator[Callable[..., SitlServer]]:
    """Factory fixture: `server = sitl_server(mission="indoor", speedup=10)`; all stopped."""
    started: list[SitlServer] = []

    def factory(**kw) -> SitlServer:
        server = start_sitl(**kw)
        started.append(server)
        return server

    try:
        yield factory
    finally:
        for server in started:
            server.stop()


class TcpPeer:
    """A minimal MAVLink peer on 127.0.0.1 for unit tests: accepts one client, sends what
    the test gives it and collects what the client sends. Not an autopilot: tests script it.
    """

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        import socket
        import threading

        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.url = f"tcp:127.0.0.1:{self.port}"
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list = []
        self.conn: socket.socket | None = None
        self._accepted = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        import select

        self.server.settimeout(0.05)  # short, so close() need not wait out an accept
        while not self._stop.is_set():
            try:
                self.conn, _ = self.server.accept()
                break
            except TimeoutError:
                continue
            except OSError:
                return
        if self.conn is None:
            return
        self._accepted.set()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.conn], [], [], 0.05)
            if not ready:
                continue
            try:
                data = self.conn.recv(65536)
            except OSError:
                return
            if not data:
                return
            with self._lock:
                self.received.extend(self.parser.parse_buffer(data) or [])

    def wait_client(self, timeout_s: float = 5.0) -> None:
        if not self._accepted.wait(timeout_s):
            raise RuntimeError("no client connected to the test peer")

    def send(self, msg, mav=None) -> None:
        """Encode `msg` with this peer's identity (or `mav`'s) and send it."""
        self.send_bytes(bytes(msg.pack(mav or self.mav)))

    def send_bytes(self, data: bytes) -> None:
        self.wait_client()
        assert self.conn is not None
        self.conn.sendall(data)

    def messages(self, mtype: str | None = None) -> list:
        with self._lock:
            return [m for m in self.received if mtype is None or m.get_type() == mtype]

    def drop_client(self) -> None:
        if self.conn is not None:
            self.conn.close()

    def close(self) -> None:
        self._stop.set()
        self.server.close()
        self._thread.join(timeout=5)
        if self.conn is not None:
            self.conn.close()


@pytest.fixture
def refused_url() -> Iterator[str]:
    """A tcp: URL on 127.0.0.1 where connecting is refused: the port is bound but not
    listening, and held for the test, so no test running beside it can be given that port."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        yield f"tcp:127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def tcp_peer() -> Iterator[Callable[..., TcpPeer]]:
    """Factory fixture: `peer = tcp_peer(sysid=1, compid=1)`; closed at teardown."""
    peers: list[TcpPeer] = []

    def factory(**kw) -> TcpPeer:
        peer = TcpPeer(**kw)
        peers.append(peer)
        return peer

    try:
        yield factory
    finally:
        for peer in peers:
            peer.close()
