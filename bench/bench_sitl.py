"""Simulator throughput figures (printed, never asserted: machines are noisy).

1. Virtual clock, in-process: simulated seconds per wall second with a scripted client that
   requests the companion's stream rates, keeps a GUIDED setpoint alive, sweeps the head and
   reads every byte — once reading raw bytes only, once also decoding them with pymavlink (what
   a companion in the same process pays).
2. Served over TCP (`python -m sitl` subprocess) with the same scripted client over a real
   socket: the highest speedup at which the simulator keeps its clock — it never had to drop
   simulated time (lag beyond sim.max_catchup_wall_s of wall time) — and the client still
   receives DISTANCE_SENSOR at its requested rate.

Usage: python bench/bench_sitl.py [--sim-seconds 120] [--speedups 25,50,100,200]
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import socket
import subprocess
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.virtual import VirtualSitl

# the companion's stream requests (companion/defaults.toml [streams]) in Hz
STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mav.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR: 20.0,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 4.0,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
}
SETPOINT_HZ = 4.0
HEAD_STEP_S = 0.25  # one head sector every 0.25 s: a sweep every 2 s


class ScriptedClient:
    """A companion-shaped traffic generator: heartbeat, streams, setpoints, head sweeps."""

    def __init__(self, decode: bool) -> None:
        self.mav = mav.MAVLink(None, srcSystem=1, srcComponent=191)
        self.decode = decode
        self.received_bytes = 0
        self._next_hb = self._next_sp = self._next_head = 0.0
        self._sector = 0

    def _pack(self, msg: mav.MAVLink_message) -> bytes:
        """`msg` framed with the next sequence number (`pack` alone does not advance it)."""
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return data

    def _command(self, command: int, p1: float, p2: float) -> bytes:
        return self._pack(mav.MAVLink_command_long_message(1, 1, command, 0, p1, p2, 0, 0, 0, 0, 0))

    def setup(self) -> list[bytes]:
        out = [self._pack(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))]
        out += [self._command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz)
                for msgid, hz in STREAMS_HZ.items()]  # fmt: skip
        return [*out, self._command(176, 1, 15), self._command(400, 1, 0)]  # GUIDED, arm

    def due(self, now: float) -> list[bytes]:
        out = []
        if now >= self._next_hb:
            self._next_hb += 1.0
            out.append(self._pack(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3)))
        if now >= self._next_sp:
            self._next_sp += 1.0 / SETPOINT_HZ
            yaw = math.radians((now * 10.0) % 360.0)
            q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            out.append(
                self._pack(mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, q, 0, 0, 0, 0.1))
            )
        if now >= self._next_head:
            self._next_head += HEAD_STEP_S
            self._sector = (self._sector + 1) % 8
            out.append(self._command(183, 9, 1000 + 125 * self._sector))  # DO_SET_SERVO
        return out

    def consume(self, data: bytes) -> None:
        self.received_bytes += len(data)
        if self.decode:
            self.mav.parse_buffer(data)


def bench_virtual(sim_seconds: float, decode: bool) -> tuple[float, float, int]:
    """(sim s per wall s, sim s per CPU s of this process, bytes received)."""
    sitl = VirtualSitl("indoor", seed=1, config={"sim": {"ekf_warmup_s": 0.0}})
    ep = sitl.connect()
    client = ScriptedClient(decode)
    for pkt in client.setup():
        ep.write(pkt)
    t0, c0 = time.perf_counter(), time.process_time()
    while sitl.time_s < sim_seconds:
        for pkt in client.due(sitl.time_s):
            ep.write(pkt)
        data = ep.read()
        if data:
            client.consume(data)
        else:
            ep.wait(sitl.tick_s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ep.close()
    return sitl.time_s / wall, sitl.time_s / cpu, client.received_bytes


LISTEN = re.compile(r"humaq-sitl listening tcp:\S+:(\d+)")
STOPPED = re.compile(r"stopped at sim t=([\d.]+) s; .* worst lag ([\d.]+) s, ([\d.]+) s dropped")


def bench_tcp(speedup: float, sim_seconds: float) -> tuple[float, float, float, float]:
    """Serve for `sim_seconds / speedup` wall seconds with the scripted client on a raw
    socket; returns (sim s per wall s of the server, DISTANCE_SENSOR Hz the client got on the
    vehicle clock, the server's worst clock lag and the sim time it dropped, both in sim s)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--listen", "tcp:127.0.0.1:0",
         "--speedup", str(speedup), "--ekf-warmup", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        port = int(LISTEN.match(proc.stdout.readline()).group(1))  # type: ignore[union-attr]
        t0 = time.perf_counter()
        sock = socket.create_connection(("127.0.0.1", port))
        client = ScriptedClient(decode=True)
        sock.sendall(b"".join(client.setup()))
        first_ms = last_ms = None
        n_dist = 0
        while time.perf_counter() - t0 < sim_seconds / speedup:
            data = sock.recv(65536)
            if not data:
                break
            for msg in client.mav.parse_buffer(data) or []:
                if msg.get_type() != "DISTANCE_SENSOR":
                    continue
                n_dist += 1
                first_ms = msg.time_boot_ms if first_ms is None else first_ms
                last_ms = msg.time_boot_ms
                out = client.due(last_ms / 1000.0)
                if out:
                    sock.sendall(b"".join(out))
        sock.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    wall = time.perf_counter() - t0
    stopped = STOPPED.search(err)
    if stopped is None or first_ms is None or last_ms == first_ms:
        raise RuntimeError(f"simulator run failed at {speedup}x:\n{err}")
    sim_t, lag, dropped = (float(g) for g in stopped.groups())
    return sim_t / wall, n_dist / ((last_ms - first_ms) / 1000.0), lag, dropped


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sim-seconds", type=float, default=120.0)
    ap.add_argument("--tcp-sim-seconds", type=float, default=60.0)
    ap.add_argument("--speedups", default="25,50,100,150,200,300")
    ap.add_argument("--skip-tcp", action="store_true")
    args = ap.parse_args()

    for decode in (False, True):
        rate, cpu_rate, nbytes = bench_virtual(args.sim_seconds, decode=decode)
        what = "client decodes" if decode else "raw bytes read"
        print(
            f"virtual clock, {what}: {rate:8.0f} sim s / wall s, {cpu_rate:8.0f} sim s / CPU s "
            f"({nbytes / args.sim_seconds:.0f} B per sim s)"
        )

    if args.skip_tcp:
        return 0
    best = None
    for speedup in (float(s) for s in args.speedups.split(",")):
        achieved, dist_hz, lag, dropped = bench_tcp(speedup, args.tcp_sim_seconds)
        want_hz = STREAMS_HZ[mav.MAVLINK_MSG_ID_DISTANCE_SENSOR]
        ok = dropped == 0.0 and dist_hz >= 0.95 * want_hz
        print(
            f"tcp speedup {speedup:6.0f}x: server {achieved:7.1f} sim s / wall s, worst clock lag "
            f"{lag:5.2f} s ({lag / speedup * 1e3:4.1f} ms wall), {dropped:5.2f} s dropped, "
            f"client got DISTANCE_SENSOR at {dist_hz:5.1f} Hz (vehicle clock): "
            f"{'kept up' if ok else 'FELL BEHIND'}"
        )
        if not ok:
            break
        best = speedup
    print(f"tcp: highest speedup sustained: {best if best is not None else 'none'}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
