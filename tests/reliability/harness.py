"""Test harness for the reliability suite: a watched simulator, a TCP proxy, the companion.

`WatchedSim` serves the real simulator (`sitl.server.SitlServer`, the code behind
`python -m sitl`) over TCP on 127.0.0.1 from a thread of the test process, so a test can read
the simulator's own record of what happened in simulated time: every message it accepted
from the companion, and the rover's speed and mode at every tick. `Proxy` sits between the
companion and the simulator to cut the link at a chosen moment or to put other systems'
packets on it. `Companion` runs `python -m companion` as a subprocess, as a user would.

Everything started here is stopped by `close()`/`stop()`; the scenario functions use them in
try/finally, and every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.config import load_config as load_sim_config
from sitl.missions import load_mission
from sitl.server import SitlServer
from sitl.simulator import Simulator

REPO = Path(__file__).resolve().parents[2]
COMPANION_COMPID = 191
UPDATE_LINE = re.compile(r"#\d+ t=")  # the companion's per-update line on stdout
MOVING_MPS = 0.05  # faster than this is "moving"
GUIDED_TIMEOUT_S = 3.0  # ArduPilot Rover's GUIDED setpoint timeout (DESIGN §3)
SETPOINT_IDS = {
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
    mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
}


@dataclass
class Seen:
    """One message the simulator accepted and handled, stamped with simulated time."""

    time_s: float
    link: int
    src: tuple[int, int]
    msgid: int
    mtype: str
    detail: dict[str, float] = field(default_factory=dict)


@dataclass
class Tick:
    time_s: float
    speed_mps: float
    mode: int
    armed: bool
    generation: int = 1


class WatchedSim:
    """The simulator served over TCP from a thread, with its own record of events.

    `faults`, `params`, `signing_key` mirror `--fault-*`, `--param`, `--signing-key`.
    Records are appended by the server thread only; readers take copies (`seen()`).
    """

    def __init__(
        self,
        mission: str = "indoor",
        *,
        speedup: float = 20.0,
        seed: int = 1,
        faults: dict[str, float] | None = None,
        params: dict[str, float] | None = None,
        signing_key: bytes | None = None,
        port: int = 0,
    ) -> None:
        self.mission, self.speedup, self.seed = mission, speedup, seed
        self.faults, self.params, self.signing_key = faults, params, signing_key
        self.port = port
        self._seen: list[Seen] = []
        self._ticks: list[Tick] = []
        self.texts: list[tuple[float, str]] = []
        self.generation = 0  # how many simulators have served this port (restarts + 1)
        self._thread: threading.Thread | None = None
        self.sim: Simulator | None = None
        self.server: SitlServer | None = None
        self.start()

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def start(self) -> None:
        """Boot a fresh simulator (a restart if one ran before) on the same port."""
        over: dict[str, Any] = {}
        if self.faults:
            over["faults"] = dict(self.faults)
        if self.signing_key is not None:
            over["signing"] = {"require": True, "key_hex": self.signing_key.hex()}
        cfg = load_sim_config(overrides=over or None)
        sim = Simulator(load_mission(self.mission), seed=self.seed, config=cfg, params=self.params)
        self._hook(sim)
        deadline = time.monotonic() + 10.0
        while True:  # a restart may find the port in TIME_WAIT for a moment
            try:
                server = SitlServer(sim, "127.0.0.1", self.port, self.speedup)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.sim, self.server = sim, server
        self.port = server.address[1]
        self.generation += 1
        self._thread = threading.Thread(target=self._serve, args=(server,), daemon=True)
        self._thread.start()

    def _serve(self, server: SitlServer) -> None:
        try:
            server.serve_forever()
        finally:
            server.close()

    def _hook(self, sim: Simulator) -> None:
        """Wrap the simulator's message handler and tick so they record what happened."""
        # every accepted client message passes through the protocol handler
        owner = getattr(sim, "protocol", sim)
        name = "handle" if hasattr(owner, "handle") else "_handle"
        handle, step, statustext = getattr(owner, name), sim.step, sim.statustext
        gen = self.generation + 1

        def on_handle(link: Any, m: Any) -> None:
            detail: dict[str, float] = {"generation": gen}
            mid = m.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                detail.update(thrust=m.thrust, time_boot_ms=m.time_boot_ms)
            elif mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                detail.update(thrust=m.vx, time_boot_ms=m.time_boot_ms)
            elif mid in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT):
                detail.update(command=m.command, param1=m.param1, param2=m.param2)
            self._seen.append(
                Seen(sim.time_s, link.index, (m.get_srcSystem(), m.get_srcComponent()), mid,
                     m.get_type(), detail)
            )  # fmt: skip
            handle(link, m)

        def on_step() -> None:
            step()
            ap = sim.autopilot
            self._ticks.append(Tick(sim.time_s, sim.body.speed, ap.mode, ap.armed, gen))

        def on_text(severity: int, text: str) -> None:
            self.texts.append((sim.time_s, text))
            statustext(severity, text)

        setattr(owner, name, on_handle)
        sim.step = on_step  # type: ignore[method-assign]
        sim.statustext = on_text  # type: ignore[method-assign]

    def stop(self) -> None:
        """Stop serving: every client sees its TCP connection close (like a crash/reboot)."""
        if self.server is not None and self._thread is not None:
            self.server.stop()
            self._thread.join(timeout=10)
            self.server = None

    def restart(self, down_s: float = 0.3) -> None:
        """The simulator restarts: connections drop, a new vehicle boots on the same port."""
        self.stop()
        time.sleep(down_s)
        self.start()

    def close(self) -> None:
        self.stop()

    # -- what the simulator saw -------------------------------------------------------------

    def seen(self, *, companion_only: bool = True, generation: int | None = None) -> list[Seen]:
        out = list(self._seen)
        if generation is not None:
            out = [s for s in out if s.detail.get("generation") == generation]
        if companion_only:
            out = [s for s in out if s.src[1] == COMPANION_COMPID]
        return out

    def ticks(self, generation: int | None = None) -> list[Tick]:
        """Ticks of one simulator run (default: the current one; each restart begins anew)."""
        gen = self.generation if generation is None else generation
        return [t for t in self._ticks if t.generation == gen]

    def time_s(self) -> float:
        return self.sim.time_s if self.sim is not None else 0.0

    def wait_sim_time(self, seconds: float, wall_limit_s: float = 30.0) -> None:
        """Let `seconds` of simulated time pass (bounded by wall time)."""
        end = self.time_s() + seconds
        deadline = time.monotonic() + wall_limit_s
        while self.time_s() < end and time.monotonic() < deadline:
            time.sleep(0.01)


def stale_setpoint_violations(
    ticks: list[Tick], seen: list[Seen], brake_s: float = 1.0
) -> list[float]:
    """Simulated times at which the rover moved on a setpoint older than the GUIDED timeout.

    The rule checked: whenever the rover moves, a setpoint (any source) arrived within the
    last GUIDED_TIMEOUT_S + `brake_s` (time to brake from the companion's top speed), or the
    rover is in a mode that drives by itself (none is used here). One time per violation run.
    """
    sp_times = sorted(s.time_s for s in seen if s.msgid in SETPOINT_IDS)
    out: list[float] = []
    j, last_sp, in_violation = 0, -math.inf, False
    for t in ticks:
        while j < len(sp_times) and sp_times[j] <= t.time_s:
            last_sp = sp_times[j]
            j += 1
        bad = abs(t.speed_mps) > MOVING_MPS and t.time_s - last_sp > GUIDED_TIMEOUT_S + brake_s
        if bad and not in_violation:
            out.append(t.time_s)
        in_violation = bad
    return out


def at_rest_at_end(ticks: list[Tick], settle_s: float) -> bool:
    """The rover's speed stayed under MOVING_MPS over the last `settle_s` of the record."""
    if not ticks:
        return False
    end = ticks[-1].time_s
    tail = [t for t in ticks if t.time_s >= end - settle_s]
    return bool(tail) and all(abs(t.speed_mps) <= MOVING_MPS for t in tail)


class Proxy:
    """A TCP proxy on 127.0.0.1 between the companion and the simulator.

    Frames from the simulator are re-framed (parsed and forwarded whole) so packets from
    other systems can be put between them (`inject`). `on_client_msg(proxy, msg)` sees every
    message the companion sends and may call `cut()`, which drops both connections like a
    radio link going down. While `hold` is set, new connections wait unanswered in the
    listen backlog (a silent radio); they are served once it is cleared. `flaps` closes the
    next connections right after accepting them (a link that comes back for an instant).
    """

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.url = f"tcp:127.0.0.1:{self.port}"
        self.on_client_msg: Callable[[Proxy, Any], None] | None = None
        self.on_vehicle_msg: Callable[[Proxy, Any], None] | None = None
        self.connections = 0
        self.cuts = 0
        self.injected = 0
        self.hold = False
        self.flaps = 0  # this many next connections are closed as soon as they are accepted
        self._pair: tuple[socket.socket, socket.socket] | None = None
        self._inject: list[bytes] = []
        self._cut = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def inject(self, data: bytes) -> None:
        """Put `data` (whole frames) on the link to the companion, between two frames."""
        with self._lock:
            self._inject.append(data)

    def cut(self) -> None:
        self._cut = True

    def _close_pair(self) -> None:
        if self._pair is not None:
            for s in self._pair:
                with contextlib.suppress(OSError):
                    s.close()
            self._pair = None

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        self.listener.setblocking(False)
        sel.register(self.listener, selectors.EVENT_READ, "listen")
        up_parser = mavlink.MAVLink(None)
        up_parser.robust_parsing = True
        down_parser = mavlink.MAVLink(None)
        down_parser.robust_parsing = True
        try:
            while not self._stop.is_set():
                if self._cut and self._pair is not None:
                    for s in self._pair:
                        sel.unregister(s)
                    self._close_pair()
                    self.cuts += 1
                self._cut = False
                for key, _ in sel.select(timeout=0.02):
                    if key.data == "listen":
                        if self.hold:
                            time.sleep(0.01)
                            continue
                        try:
                            client, _ = self.listener.accept()
                        except OSError:
                            continue
                        if self._pair is not None:
                            client.close()  # one companion at a time
                            continue
                        if self.flaps > 0:  # a flapping radio: up for an instant, down again
                            self.flaps -= 1
                            self.connections += 1
                            client.close()
                            continue
                        try:
                            up = socket.create_connection(("127.0.0.1", self.upstream_port), 5)
                        except OSError:
                            client.close()
                            continue
                        self._pair = (client, up)
                        self.connections += 1
                        up_parser = mavlink.MAVLink(None)
                        up_parser.robust_parsing = True
                        down_parser = mavlink.MAVLink(None)
                        down_parser.robust_parsing = True
                        sel.register(client, selectors.EVENT_READ, "client")
                        sel.register(up, selectors.EVENT_READ, "up")
                        continue
                    if self._pair is None:
                        continue
                    client, up = self._pair
                    try:
                        data = key.fileobj.recv(65536)  # type: ignore[union-attr]
                    except OSError:
                        data = b""
                    if not data:
                        for s in self._pair:
                            sel.unregister(s)
                        self._close_pair()
                        continue
                    try:
                        if key.data == "client":
                            up.sendall(data)
                            for m in down_parser.parse_buffer(data) or []:
                                if self.on_client_msg is not None and m.get_type() != "BAD_DATA":
                                    self.on_client_msg(self, m)
                        else:
                            out = bytearray()
                            for m in up_parser.parse_buffer(data) or []:
                                if m.get_type() == "BAD_DATA":
                                    continue
                                out += m.get_msgbuf()
                                if self.on_vehicle_msg is not None:
                                    self.on_vehicle_msg(self, m)
                                with self._lock:
                                    extra, self._inject = self._inject, []
                                for frame in extra:
                                    out += frame
                                    self.injected += 1
                            client.sendall(bytes(out))
                    except OSError:
                        if self._pair is not None:
                            for s in self._pair:
                                sel.unregister(s)
                            self._close_pair()
        finally:
            self._close_pair()
            sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.listener.close()


def write_companion_config(path: Path, tables: dict[str, dict[str, Any]]) -> Path:
    """A companion TOML overlay from nested tables (only scalars and nested tables)."""
    lines: list[str] = []

    def emit(prefix: str, tbl: dict[str, Any]) -> None:
        scalars = {k: v for k, v in tbl.items() if not isinstance(v, dict)}
        if scalars:
            lines.append(f"[{prefix}]")
            for k, v in scalars.items():
                lines.append(f"{k} = {json.dumps(v)}")
        for k, v in tbl.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}" if prefix else k, v)

    for name, tbl in tables.items():
        emit(name, tbl)
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass
class CompanionResult:
    returncode: int | None  # None: had to be killed (a hang)
    summary: dict[str, Any]
    stdout: str
    stderr: str
    killed: bool = False


class Companion:
    """`python -m companion` as a subprocess in its own process group."""

    def __init__(self, url: str, workdir: Path, *args: str, env: dict[str, str] | None = None):
        self.workdir = workdir
        cmd = [sys.executable, "-m", "companion", "--connect", url, "--json", *args]
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        )  # fmt: skip
        self._lines: list[str] = []
        self._err: list[str] = []
        drain = self._drain
        self._out_thread = threading.Thread(target=drain, args=(self.proc.stdout, self._lines))
        self._err_thread = threading.Thread(target=drain, args=(self.proc.stderr, self._err))
        self._out_thread.start()
        self._err_thread.start()

    @staticmethod
    def _drain(stream: Any, into: list[str]) -> None:
        for line in stream:
            into.append(line)

    def lines(self) -> list[str]:
        return list(self._lines)

    def update_lines(self) -> int:
        """Updates the companion has reported on stdout so far (one line per update)."""
        return sum(1 for line in self._lines if UPDATE_LINE.match(line))

    def wait_for(self, predicate: Callable[[], bool], wall_limit_s: float) -> bool:
        deadline = time.monotonic() + wall_limit_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            if self.proc.poll() is not None:
                return predicate()
            time.sleep(0.01)
        return False

    def sigkill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)

    def finish(self, wall_limit_s: float) -> CompanionResult:
        """Wait for the process to end by itself; kill it (and say so) if it hangs."""
        killed = False
        try:
            self.proc.wait(timeout=wall_limit_s)
        except subprocess.TimeoutExpired:
            killed = True
            self.sigkill()
        self._out_thread.join(timeout=10)
        self._err_thread.join(timeout=10)
        out, err = "".join(self._lines), "".join(self._err)
        summary: dict[str, Any] = {}
        tail = out.strip().splitlines()
        if tail and tail[-1].startswith("{"):
            with contextlib.suppress(json.JSONDecodeError):
                summary = json.loads(tail[-1])
        return CompanionResult(None if killed else self.proc.returncode, summary, out, err, killed)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.sigkill()
        self._out_thread.join(timeout=10)
        self._err_thread.join(timeout=10)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
