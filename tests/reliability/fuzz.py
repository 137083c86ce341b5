"""Fuzzing the companion through a real socket: a fake autopilot that mixes garbage into
honest telemetry, and the companion's real Link -> Sensors -> Vehicle -> Head -> HuMAQ path.

The fake autopilot (a thread serving TCP on 127.0.0.1) streams what a Rover sends — HEARTBEAT
(GUIDED, armed), ATTITUDE, SYS_STATUS, DISTANCE_SENSOR, NAMED_VALUE_FLOAT "LIGHT" — on a
50 ms vehicle clock, acknowledges every COMMAND_LONG, and puts fuzz frames between them:

- random bytes (often starting with a MAVLink magic byte) and valid frames cut short;
- valid frames of the telemetry the companion uses, from the autopilot's own ids, with
  fields set to what should never reach learning (NaN/inf floats, int extremes, sentinel
  voltages, distance 0 and 65535, unknown NAMED_VALUE_FLOAT names, light out of range, a
  vehicle clock far in the future or the past) and the CRC recomputed, so they parse;
- frames with unknown message ids and with wrong lengths (CRC recomputed);
- valid frames from other systems (a foreign HEARTBEAT in HOLD, LIGHT 1023 from sysid 3).

HEARTBEAT and COMMAND_ACK of the autopilot are never mutated: a CRC-valid heartbeat saying
HOLD *is* a mode change (the companion rightly stops), and a valid "FAILED" ACK is a refusal.

The companion side runs the real loop body: sweep, decide, command, sweep, learn. The checks:
every sweep reading, heading and battery value is finite and in range, every reward and
Q-value stays finite, nothing crashes or hangs, and the bad frames are counted.
"""

from __future__ import annotations

import math
import random
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

BATCH_MS = 50  # vehicle time per batch of telemetry
FUZZ_PER_BATCH = 25
CLEAN_BATCHES = 10  # the first 0.5 s of vehicle time is clean: the clock starts from honest data
VOLTAGE_MV = 7900
HOLD = 4
GUIDED = 15


def _float_extremes() -> list[float]:
    return [math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, -1.0, 1e9]


_INT_RANGE = {
    "uint8_t": (0, 0xFF), "int8_t": (-0x80, 0x7F), "uint16_t": (0, 0xFFFF),
    "int16_t": (-0x8000, 0x7FFF), "uint32_t": (0, 0xFFFFFFFF),
    "int32_t": (-0x80000000, 0x7FFFFFFF), "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}  # fmt: skip

# field -> values that must never reach learning (beyond each type's extremes)
_SENTINELS: dict[str, list[Any]] = {
    "voltage_battery": [0xFFFF, 0, 1, 65534],
    "current_battery": [-1],
    "battery_remaining": [-1],
    "voltages": [[0xFFFF] * 10, [0] * 10, [65534] + [0xFFFF] * 9],
    "current_distance": [0, 0xFFFF, 0xFFFE, 1],
    "max_distance": [0, 1],
    "name": [b"LIGHTS", b"light", b"", b"LIGH", b"X" * 10, b"LIGHT\x01", b"\xff\xfeLIGHT"],
    "value": [math.nan, math.inf, -math.inf, -5.0, 1024.5, 1e9, -0.0001],
    "time_boot_ms": [0, 0xFFFFFFFF, 0x7FFFFFFF, 1],
    "yaw": [math.nan, math.inf, -math.inf, 1e30],
}


class FrameFuzzer:
    """Makes fuzz frames; `kind_counts` says how many of each kind were made."""

    KINDS = ("random", "truncated", "mutated", "unknown_id", "wrong_length", "foreign")

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.kind_counts = dict.fromkeys(self.KINDS, 0)

    def templates(self, t_ms: int) -> list[Any]:
        """Valid messages of everything the companion reads (not HEARTBEAT / COMMAND_ACK)."""
        r = self.rng
        return [
            mavlink.MAVLink_sys_status_message(0, 0, 0, 500, VOLTAGE_MV, 120, 80, 0, 0, 0, 0, 0, 0),
            mavlink.MAVLink_battery_status_message(
                0, 0, 0, 2500, [VOLTAGE_MV] + [0xFFFF] * 9, 120, -1, -1, 80),
            mavlink.MAVLink_distance_sensor_message(t_ms, 3, 255, r.randint(3, 255), 1, 0, 0, 0),
            mavlink.MAVLink_named_value_float_message(t_ms, b"LIGHT", r.uniform(0, 1023)),
            mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, r.uniform(-3.1, 3.1), 0, 0, 0),
            mavlink.MAVLink_vfr_hud_message(0.0, 0.0, r.randint(0, 359), 0, 0.0, 0.0),
            mavlink.MAVLink_global_position_int_message(t_ms, -353632620, 1491652370, 584000,
                                                        0, 0, 0, 0, 9000),
            mavlink.MAVLink_servo_output_raw_message(t_ms * 1000 & 0xFFFFFFFF, 0, *[1500] * 8),
            mavlink.MAVLink_statustext_message(6, b"fuzz", 0, 0),
            mavlink.MAVLink_param_value_message(b"WP_SPEED", 2.0, 9, 100, 1),
            mavlink.MAVLink_rangefinder_message(1.0, 3.3),
        ]  # fmt: skip

    def frame(self, t_ms: int) -> bytes:
        kind = self.rng.choice(self.KINDS)
        self.kind_counts[kind] += 1
        return getattr(self, f"_{kind}")(t_ms)

    def _pack(self, msg: Any, src: tuple[int, int] = (1, 1)) -> bytes:
        self.mav.srcSystem, self.mav.srcComponent = src
        return bytes(msg.pack(self.mav))

    def _random(self, _t: int) -> bytes:
        r = self.rng
        data = bytes(r.getrandbits(8) for _ in range(r.randint(1, 120)))
        return bytes([r.choice((0xFD, 0xFE))]) + data if r.random() < 0.7 else data

    def _truncated(self, t_ms: int) -> bytes:
        frame = self._pack(self.rng.choice(self.templates(t_ms)))
        return frame[: self.rng.randint(1, len(frame) - 1)]

    def _mutated(self, t_ms: int) -> bytes:
        r = self.rng
        msg = r.choice(self.templates(t_ms))
        names = [n for n in msg.fieldnames if n not in ("type", "id", "orientation")]
        for name in r.sample(names, k=min(len(names), r.randint(1, 3))):
            setattr(msg, name, self._bad_value(msg, name))
        try:
            return self._pack(msg)
        except (struct.error, TypeError, ValueError, OverflowError):
            return self._random(t_ms)  # a value the encoder cannot put on the wire

    def _bad_value(self, msg: Any, name: str) -> Any:
        r = self.rng
        i = msg.fieldnames.index(name)
        ftype, alen = msg.fieldtypes[i], msg.array_lengths[i]
        if name in _SENTINELS and r.random() < 0.7:
            return r.choice(_SENTINELS[name])
        if ftype == "char":
            return bytes(r.getrandbits(8) for _ in range(r.randint(0, alen or 1)))
        if ftype in ("float", "double"):
            one = lambda: r.choice(_float_extremes())  # noqa: E731
        else:
            lo, hi = _INT_RANGE[ftype]
            one = lambda: r.choice((lo, hi, 0, r.randint(lo, hi)))  # noqa: E731
        return [one() for _ in range(alen)] if alen else one()

    def _unknown_id(self, _t: int) -> bytes:
        r = self.rng
        while (msgid := r.randint(1, 0xFFFFFF)) in mavlink.mavlink_map:
            pass
        payload = bytes(r.getrandbits(8) for _ in range(r.randint(1, 64)))
        header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 1, 1,
                             msgid & 0xFFFF, msgid >> 16)  # fmt: skip
        crc = mavlink.x25crc(header[1:] + payload + bytes([r.getrandbits(8)])).crc
        return header + payload + struct.pack("<H", crc)

    def _wrong_length(self, t_ms: int) -> bytes:
        r = self.rng
        msg = r.choice(self.templates(t_ms))
        frame = bytearray(self._pack(msg))
        payload = bytes(frame[10:-2])
        if r.random() < 0.5 and len(payload) > 1:
            payload = payload[: r.randint(1, len(payload) - 1)]  # shorter than it says
        else:
            payload = payload + bytes(r.getrandbits(8) for _ in range(r.randint(1, 40)))
        header = bytearray(frame[:10])
        header[1] = min(len(payload), 255)
        payload = payload[:255]
        crc = mavlink.x25crc(bytes(header[1:]) + payload + bytes([msg.crc_extra])).crc
        return bytes(header) + payload + struct.pack("<H", crc)

    def _foreign(self, t_ms: int) -> bytes:
        r = self.rng
        src = r.choice([(2, 1), (1, 2), (255, 190), (3, 1), (1, 191)])
        msg = r.choice(
            [
                mavlink.MAVLink_heartbeat_message(10, 3, 1, HOLD, 4, 3),
                mavlink.MAVLink_named_value_float_message(t_ms, b"LIGHT", 1023.0),
                mavlink.MAVLink_distance_sensor_message(t_ms, 3, 255, 0, 1, 0, 0, 0),
                mavlink.MAVLink_command_long_message(1, 191, 176, 0, 1, HOLD, 0, 0, 0, 0, 0),
                *self.templates(t_ms),
            ]
        )
        return self._pack(msg, src)


@dataclass
class FakeAutopilotStats:
    fuzz_frames: int = 0
    valid_frames: int = 0


class FakeAutopilot:
    """A scripted Rover on 127.0.0.1 that mixes fuzz frames into its telemetry (a thread)."""

    def __init__(self, n_fuzz: int, seed: int = 0, wall_limit_s: float = 120.0) -> None:
        self.n_fuzz = n_fuzz
        self.fuzzer = FrameFuzzer(seed)
        self.rng = random.Random(seed + 1)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.stats = FakeAutopilotStats()
        self.wall_limit_s = wall_limit_s
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 16384)
        self.url = f"tcp:127.0.0.1:{self.server.getsockname()[1]}"
        self.done = threading.Event()  # all fuzz frames sent (or the wall limit hit)
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _frames(self, t_ms: int, yaw: float, acks: list[int], batch: int) -> bytearray:
        out = bytearray()
        r = self.rng

        def add(msg: Any) -> None:
            out.extend(msg.pack(self.mav))
            self.stats.valid_frames += 1

        armed = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if batch % 20 == 0:
            add(mavlink.MAVLink_heartbeat_message(10, 3, armed, GUIDED, 4, 3))
        for cmd in acks:
            add(mavlink.MAVLink_command_ack_message(cmd, 0, 0, 0, 1, 191))
        add(mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0))
        add(mavlink.MAVLink_sys_status_message(0, 0, 0, 500, VOLTAGE_MV, 120, 80, 0, 0, 0, 0, 0, 0))
        cm = r.choice((r.randint(20, 254), 0xFFFF))  # 65535 = nothing in range, as SITL sends
        add(mavlink.MAVLink_distance_sensor_message(t_ms, 3, 255, cm, 1, 0, 0, 0))
        add(mavlink.MAVLink_named_value_float_message(t_ms, b"LIGHT", r.uniform(0, 800)))
        frames = [bytes(out)]
        n = FUZZ_PER_BATCH if batch >= CLEAN_BATCHES else 0
        for _ in range(min(n, self.n_fuzz - self.stats.fuzz_frames)):
            frames.append(self.fuzzer.frame(t_ms))
            self.stats.fuzz_frames += 1
        r.shuffle(frames)
        return bytearray(b"".join(frames))

    def _run(self) -> None:
        try:
            self.server.settimeout(30)
            conn, _ = self.server.accept()
        except OSError as exc:
            self.error = exc
            self.done.set()
            return
        deadline = time.monotonic() + self.wall_limit_s
        t_ms, yaw, batch = 1000, 0.0, 0
        try:
            with conn:
                conn.setblocking(True)
                while not self._stop.is_set() and time.monotonic() < deadline:
                    acks: list[int] = []
                    while select.select([conn], [], [], 0)[0]:
                        data = conn.recv(65536)
                        if not data:
                            return
                        for m in self.parser.parse_buffer(data) or []:
                            if m.get_type() == "COMMAND_LONG":
                                acks.append(m.command)
                            elif m.get_type() == "SET_ATTITUDE_TARGET":
                                w, _x, _y, z = m.q
                                yaw = 2.0 * math.atan2(z, w)  # turns at once: a fast rover
                    t_ms += BATCH_MS
                    conn.sendall(self._frames(t_ms, yaw, acks, batch))
                    batch += 1
                    if self.stats.fuzz_frames >= self.n_fuzz:
                        self.done.set()
                    time.sleep(0.0005)
        except OSError:
            pass  # the companion side closed: the test decides if that was early
        finally:
            self.done.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.server.close()


@dataclass
class FuzzResult:
    frames_fuzzed: int
    kinds: dict[str, int]
    valid_frames: int
    updates: int  # Q-updates made from fuzzed telemetry
    sweeps: int
    crashes: int  # exceptions the companion code did not turn into a clear error
    sweep_errors: int  # SensorTimeout / CommandFailed: clear errors a run would end with
    invalid_values: list[str]  # anything non-finite or out of range that reached learning
    counters: dict[str, int] = field(default_factory=dict)
    hung: bool = False
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.crashes and not self.invalid_values and not self.hung


def run_fuzz(n_frames: int = 100_000, seed: int = 0, wall_limit_s: float = 180.0) -> FuzzResult:
    """Feed `n_frames` fuzz frames through a socket into the companion's real path."""
    from companion.cli.run import identity_of
    from companion.config import load_config, with_overrides
    from companion.head import Head, SensorTimeout
    from companion.humaq.config import load_humaq_config
    from companion.humaq.learner import HuMAQ
    from companion.humaq.types import Observation
    from companion.link import open_link
    from companion.sensors import Sensors
    from companion.vehicle import CommandFailed, Vehicle

    cfg = with_overrides(load_config(), {"watchdog": {"stall_timeout_s": 0.0}})
    fake = FakeAutopilot(n_frames, seed, wall_limit_s)
    start = time.monotonic()
    invalid: list[str] = []
    crashes = sweep_errors = updates = sweeps = 0
    link = None
    vehicle = None
    sensors = Sensors(cfg.sensors)
    b = cfg.sensors.battery
    try:
        link = open_link(fake.url, identity_of(cfg))
        vehicle = Vehicle(link, cfg, sensors)
        vehicle.connect()
        vehicle.take_control()
        head = Head(vehicle, cfg.head)
        policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(seed))
        policy.begin_run(0)

        def observe() -> Observation:
            nonlocal sweeps
            sweep = head.sweep()
            sweeps += 1
            bat = sensors.battery
            obs = Observation(sweep, bat.voltage, bat.low, bat.critical)
            for i, (lux, cm) in enumerate(zip(sweep.light, sweep.range_cm, strict=True)):
                if not (math.isfinite(lux) and 0.0 <= lux <= cfg.sensors.light.max_value):
                    invalid.append(f"sweep {sweeps} sector {i}: light {lux}")
                if not (math.isfinite(cm) and 0.0 < cm <= cfg.sensors.range.max_range_cm):
                    invalid.append(f"sweep {sweeps} sector {i}: range {cm}")
            if not (math.isfinite(sweep.heading_deg) and 0.0 <= sweep.heading_deg < 360.0):
                invalid.append(f"sweep {sweeps}: heading {sweep.heading_deg}")
            v = obs.battery_v
            if v is not None and not (math.isfinite(v) and b.min_valid_v <= v <= b.max_valid_v):
                invalid.append(f"sweep {sweeps}: battery {v}")
            return obs

        obs = None
        while not fake.done.is_set() and time.monotonic() - start < wall_limit_s:
            try:
                if obs is None:
                    obs = observe()
                decision = policy.decide(obs)
                sector = decision.sector or 0
                heading = obs.sweep.heading_deg + 45.0 * sector
                vehicle.set_target(heading, cfg.motion.speed_m_s(decision.speed_level or 0))
                vehicle.sleep(0.2)
                vehicle.set_target(heading, 0.0)
                nxt = observe()
                rec = policy.learn(nxt, False)
                updates += 1
                for agent, r in rec.rewards.items():
                    if not math.isfinite(float(r)):
                        invalid.append(f"update {updates}: {agent} reward {r}")
                obs = nxt
            except (SensorTimeout, CommandFailed):
                sweep_errors += 1  # a clear error (a real run ends on it); try again
                obs = None
                if policy._open is not None:  # abandon the step, as a run would
                    policy._open = None
        for name, agent in policy.agents.items():
            if not np.all(np.isfinite(agent.table.values)):
                invalid.append(f"{name} Q-table has non-finite values")
    except Exception as exc:  # a crash is what this test looks for
        crashes += 1
        invalid.append(f"crash: {type(exc).__name__}: {exc}")
    finally:
        hung = not fake.done.is_set()
        if link is not None:
            link.close()
        fake.close()
    counters = {}
    if link is not None:
        c = link.counters
        counters = {
            "bad_frames": c.bad_frames,
            "foreign_ignored": c.foreign_ignored,
            "received": c.received,
            "unknown_ignored": c.unknown_ignored,
        }
    counters.update(
        battery_rejected=sensors.battery.rejected,
        light_rejected=getattr(sensors.light, "rejected", 0),
        light_other_names=getattr(sensors.light, "other_names", 0),
        telemetry_rejected=vehicle.telemetry_rejected if vehicle is not None else 0,
    )
    return FuzzResult(
        frames_fuzzed=fake.stats.fuzz_frames,
        kinds=dict(fake.fuzzer.kind_counts),
        valid_frames=fake.stats.valid_frames,
        updates=updates,
        sweeps=sweeps,
        crashes=crashes,
        sweep_errors=sweep_errors,
        invalid_values=invalid,
        counters=counters,
        hung=hung,
        wall_s=time.monotonic() - start,
    )
