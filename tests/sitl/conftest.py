"""Fixtures for the simulator's tests: a real TCP server on 127.0.0.1, real pymavlink clients.

`served(...)` runs `sitl.server.SitlServer` in a thread of the test process (so a test can
also read the simulator's ground truth); `client(port)` is a pymavlink TCP connection. Both are
always stopped and closed at teardown. CLI tests use the shared `sitl_server` subprocess
fixture from tests/conftest.py instead.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink import mavutil

from sitl.config import load_config
from sitl.missions import load_mission
from sitl.server import SitlServer
from sitl.simulator import Simulator

DEFAULT_SPEEDUP = 10.0  # 3 s of GUIDED timeout in 0.3 s of wall time


@dataclass
class Served:
    sim: Simulator
    server: SitlServer
    thread: threading.Thread
    port: int

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def stop(self) -> None:
        self.server.stop()
        self.thread.join(timeout=10)
        self.server.close()


@pytest.fixture
def served() -> Iterator[Callable[..., Served]]:
    """Factory: `s = served(mission="indoor", overrides={...}, params={...}, speedup=10)`."""
    running: list[Served] = []

    def factory(
        mission: str = "indoor",
        seed: int = 1,
        speedup: float = DEFAULT_SPEEDUP,
        overrides: dict[str, Any] | None = None,
        params: dict[str, float] | None = None,
    ) -> Served:
        cfg = load_config(overrides=overrides)
        sim = Simulator(load_mission(mission), seed=seed, config=cfg, params=params)
        server = SitlServer(sim, "127.0.0.1", 0, speedup)
        thread = threading.Thread(target=server.serve_forever, name="sitl-server", daemon=True)
        thread.start()
        s = Served(sim, server, thread, server.address[1])
        running.append(s)
        return s

    try:
        yield factory
    finally:
        for s in running:
            s.stop()


@pytest.fixture
def client() -> Iterator[Callable[..., Any]]:
    """Factory: `c = client(port, sysid=1, compid=191)`: a pymavlink TCP client, closed after."""
    conns: list[Any] = []

    def factory(port: int, sysid: int = 1, compid: int = 191) -> Any:
        conn = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{port}", source_system=sysid, source_component=compid
        )
        conns.append(conn)
        return conn

    try:
        yield factory
    finally:
        for conn in conns:
            conn.close()
