"""Serve the simulator over TCP in real time × speedup, like ArduPilot SITL's port 5760.

One thread, one selector: the simulation clock follows the wall clock times `speedup`, each
accepted client becomes a `Link` of the shared simulator, and sockets only carry bytes.
Slow clients get their bytes buffered (up to sim.tx_buffer_bytes), never stall the others.

Paced as ArduPilot SITL paces itself (SITL::Aircraft::sync_frame_time): a host stall is made up
for at most sim.max_catchup_wall_s (ArduPilot's sleep-debt floor, -1e5 us), older lag is
dropped; and while catching up the sockets are still served every sim.catchup_io_every_s of
simulated time, as the firmware's loop keeps serving its UARTs. So a stalled simulator never
runs seconds of vehicle time in one burst with nobody listening, which would fire GUIDED's 3 s
timeout on a healthy companion.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import time
from dataclasses import dataclass

from sitl.link import Link
from sitl.simulator import Simulator

_RECV_BYTES = 65536
_MAX_WAIT_S = 0.05  # longest select(): stop() is seen this soon even with no traffic


@dataclass
class ServerStats:
    lag_max_s: float = 0.0  # worst lag of the sim clock behind wall × speedup (sim s)
    lag_s: float = 0.0  # the lag at the last loop turn
    dropped_s: float = 0.0  # sim time not made up after host stalls (wall × speedup lost)
    accepted: int = 0
    refused: int = 0


class RealTimeClock:
    """Simulated time due now: (wall - start) × speedup."""

    def __init__(self, speedup: float) -> None:
        if speedup <= 0:
            raise ValueError(f"speedup: expected > 0, got {speedup}")
        self.speedup = speedup
        self._t0 = time.monotonic()

    def sim_due(self) -> float:
        return (time.monotonic() - self._t0) * self.speedup

    def wall_until(self, sim_t: float, sim_now_due: float) -> float:
        return max(0.0, (sim_t - sim_now_due) / self.speedup)

    def slip(self, sim_s: float) -> None:
        """Let `sim_s` of due simulated time go, as if the stall had not happened."""
        self._t0 += sim_s / self.speedup


class SitlServer:
    """A listening socket plus the clients of one simulator."""

    def __init__(self, sim: Simulator, host: str, port: int, speedup: float) -> None:
        self.sim = sim
        self.clock = RealTimeClock(speedup)
        self.stats = ServerStats()
        self._sel = selectors.DefaultSelector()
        self._listener = socket.create_server((host, port), reuse_port=False)
        self._listener.setblocking(False)
        self._sel.register(self._listener, selectors.EVENT_READ, None)
        self._clients: dict[socket.socket, Link] = {}
        self._stop = False

    @property
    def address(self) -> tuple[str, int]:
        host, port = self._listener.getsockname()[:2]
        return host, port

    def stop(self) -> None:
        """Ask serve_forever to return (safe from a signal handler)."""
        self._stop = True

    def close(self) -> None:
        for sock in list(self._clients):
            self._drop(sock)
        self._sel.unregister(self._listener)
        self._listener.close()
        self._sel.close()

    def _accept(self) -> None:
        try:
            sock, _ = self._listener.accept()
        except BlockingIOError:
            return
        if len(self._clients) >= self.sim.cfg.sim.max_links:
            self.stats.refused += 1
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._clients[sock] = self.sim.open_link()
        self._sel.register(sock, selectors.EVENT_READ, None)
        self.stats.accepted += 1

    def _drop(self, sock: socket.socket) -> None:
        link = self._clients.pop(sock, None)
        if link is not None:
            self.sim.close_link(link)
        with contextlib.suppress(KeyError, ValueError):
            self._sel.unregister(sock)
        sock.close()

    def _read(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(sock)
            return
        if not data:
            self._drop(sock)
            return
        self.sim.receive(self._clients[sock], data)

    def _flush(self) -> None:
        for sock, link in list(self._clients.items()):
            if link.closed:  # fault injection closed it
                self._drop(sock)
                continue
            if not link.pending():
                continue
            data = link.take()
            try:
                sent = sock.send(data)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError:
                self._drop(sock)
                continue
            if sent < len(data):
                link.unread(data[sent:])

    def serve_forever(self) -> None:
        """Run until stop(): the physics ticks now due (a bounded batch), then bytes both ways."""
        sim, clock, stats = self.sim, self.clock, self.stats
        max_lag = sim.cfg.sim.max_catchup_wall_s * clock.speedup
        batch = max(1, round(sim.cfg.sim.catchup_io_every_s / sim.dt))
        while not self._stop:
            due = clock.sim_due()
            lag = due - sim.time_s
            stats.lag_s = lag
            stats.lag_max_s = max(stats.lag_max_s, lag)
            if lag > max_lag + sim.dt:
                clock.slip(lag - max_lag)
                stats.dropped_s += lag - max_lag
                due = sim.time_s + max_lag
            n = 0
            while n < batch and sim.time_s + sim.dt <= due:
                sim.step()
                n += 1
            self._flush()
            timeout = clock.wall_until(sim.time_s + sim.dt, clock.sim_due())
            for key, _ in self._sel.select(timeout=min(timeout, _MAX_WAIT_S)):
                if key.fileobj is self._listener:
                    self._accept()
                else:
                    self._read(key.fileobj)  # type: ignore[arg-type]
            self._flush()
