"""Vehicle.pump's one-lookup routing and inlined clock check behave exactly as the pump first
written (kept here as the reference): the same messages dropped, the same vehicle clock, the
same leap bookkeeping, handlers and keep-alive sends, message by message."""

from __future__ import annotations

import math
import random
from collections import deque
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import load_config, with_overrides
from companion.link import LinkCounters
from companion.sensors import Sensors
from companion.vehicle import _SANE, GUIDED, Setpoint, Vehicle

AP = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
UINT32_MAX = 0xFFFFFFFF
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def roundtrip(msg: Any) -> Any:
    """Encode and decode, so the vehicle sees exactly what a link delivers."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(AP)))


class ScriptedLink:
    """Hands out a fixed list of messages (None: an empty poll); sends are kept, decoded."""

    def __init__(self, script: list[Any], clock: list[float]) -> None:
        self._script = deque(script)
        self._clock = clock
        self.counters = LinkCounters()
        self.queued = 0
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
        self.sent: list[tuple[str, dict]] = []

    def recv(self, timeout_s: float) -> Any:
        self._clock[0] += timeout_s
        return self._script.popleft()

    def send(self, msg: Any) -> None:
        self.sent.append((msg.get_type(), msg.to_dict()))


class ReferenceVehicle(Vehicle):
    """The pump as first written: `_plausible` then the clock, then the handlers."""

    def pump(self) -> Any:
        now = self._wall()
        self._check_watchdog(now)
        if now >= self._next_hb_wall:
            self._send_heartbeat()
            self._next_hb_wall = now + self._hb_period
        msg = self.link.recv(self._poll_s)
        if msg is None:
            self._check_link_alive()
            return None
        self._last_rx_wall = self._wall()
        mtype = msg.get_type()
        t = vars(msg).get("time_boot_ms")
        if not self._plausible(msg, mtype, t):
            self.telemetry_rejected += 1
            return None
        self.last[mtype] = msg
        if t is not None and (self.time_s is None or t / 1000.0 > self.time_s):
            self.time_s = t / 1000.0
        handlers = (self._handlers.get(mtype), self.sensors.handler_for(mtype))
        for handler in (h for h in handlers if h is not None):
            handler(msg)
        if (
            self.in_control
            and self.setpoint is not None
            and self.time_s is not None
            and self.time_s >= self._next_keepalive
        ):
            self._send_setpoint()
        return msg

    def _plausible(self, msg: Any, mtype: str, t: int | None) -> bool:
        sane = _SANE.get(mtype)
        if sane is not None and not sane(msg):
            return False
        if t is None:
            return True
        leap_s = self._clock_leap_s
        if self.time_s is None or t / 1000.0 <= self.time_s + leap_s:
            if self._leap:
                self._leap.clear()
            if self.time_s is not None and t / 1000.0 < self.time_s - leap_s:
                # far behind (a reboot): kept; the clock goes back once enough agree
                behind = self._behind
                if behind and abs(t / 1000.0 - behind[-1]) > leap_s:
                    behind.clear()
                behind.append(t / 1000.0)
                if len(behind) >= self._clock_leap_confirm:
                    behind.clear()
                    self.time_s = t / 1000.0
                    self.clock_rebases += 1
                    self._next_keepalive = self.time_s
            else:
                self._behind.clear()
            return True
        t_s = t / 1000.0
        if self._leap and abs(t_s - self._leap[-1]) > leap_s:
            self._leap.clear()
        self._leap.append(t_s)
        if len(self._leap) >= self._clock_leap_confirm:
            self._leap.clear()
            return True
        return False


def random_script(rng: random.Random, n: int) -> list[Any]:
    """Telemetry with honest time, lone garbage leaps, confirmed leaps, steps back, bad
    attitudes and headings, messages without a clock, and empty polls."""
    # exactly clock_leap_s (10 s) ahead is honest, a millisecond more is suspect
    out: list[Any] = [roundtrip(AP.system_time_encode(0, t)) for t in (1000, 11000, 21001)]
    t_ms = 11000
    while len(out) < n:
        kind = rng.random()
        if kind < 0.03:  # a lone far-future frame, or a run of agreeing ones (a real leap)
            # around clock_leap_s (10 s), far, and to the end of time_boot_ms
            leap = t_ms + rng.choice([5_000, 9_990, 10_000, 10_010, 60_000, UINT32_MAX])
            wobble = rng.choice([0, 0, 20_000])  # a run whose frames disagree (garbage)
            for k in range(rng.choice([1, 1, 2, 3, 4, 5, 6])):
                t = min(leap + 50 * k + wobble * (k % 2), UINT32_MAX)
                out.append(roundtrip(AP.system_time_encode(0, t)))
            if rng.random() < 0.5:
                t_ms = leap
            continue
        t_ms += rng.choice([0, 10, 20, 50, -30])
        t = min(max(t_ms, 0), UINT32_MAX)
        if kind < 0.10:
            out.append(None)
        elif kind < 0.30:
            yaw = rng.choice([0.5, -3.0, 7.0, math.nan, math.inf, 6.283185307179586])
            out.append(roundtrip(AP.attitude_encode(t, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)))
        elif kind < 0.40:
            heading = rng.choice([0, 90, 360, 361, -1])
            out.append(roundtrip(AP.vfr_hud_encode(0.0, 0.5, heading, 10, 0.0, 0.0)))
        elif kind < 0.60:
            cm = rng.choice([0, 40, 120, 65535])
            out.append(roundtrip(AP.distance_sensor_encode(t, 3, 255, cm, 1, 0, 0, 0)))
        elif kind < 0.80:
            value = rng.choice([10.0, 500.0, -1.0, math.nan])
            out.append(roundtrip(AP.named_value_float_encode(t, b"LIGHT", value)))
        elif kind < 0.88:
            out.append(roundtrip(AP.heartbeat_encode(10, 3, ARMED, GUIDED, 4)))
        elif kind < 0.94:
            mv = rng.choice([8100, 7300, 65535])
            args = (0, 0, 0, 500, mv, -1, -1, 0, 0, 0, 0, 0, 0)
            out.append(roundtrip(AP.sys_status_encode(*args)))
        else:
            out.append(roundtrip(AP.system_time_encode(0, t)))
    return out


def state(v: Vehicle) -> tuple:
    s = v.sensors
    light = s.light.latest(0.0)
    return (
        v.time_s,
        v.telemetry_rejected,
        list(v._leap),
        list(v._behind),
        v.clock_rebases,
        {k: id(m) for k, m in v.last.items()},
        v.mode,
        v.armed,
        s.range.latest,
        light,
        s.battery.voltage,
        v.setpoints_sent,
        v._next_keepalive,
    )


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("in_control", [False, True])
def test_pump_equals_the_reference_pump_message_by_message(seed, in_control):
    cfg = with_overrides(load_config(), {"watchdog": {"stall_timeout_s": 0.0}})
    script = random_script(random.Random(seed), 2000)
    vehicles = []
    for cls in (ReferenceVehicle, Vehicle):
        clock = [0.0]
        link = ScriptedLink(script, clock)
        v = cls(link, cfg, Sensors(cfg.sensors), wall_clock=lambda c=clock: c[0])
        if in_control:
            v.in_control, v.setpoint = True, Setpoint(90.0, 0.3)
        vehicles.append(v)
    ref, new = vehicles
    for _ in script:
        assert new.pump() is ref.pump()
        assert state(new) == state(ref)
    assert new.link.sent == ref.link.sent
    assert ref.telemetry_rejected > 0 and ref.time_s > 60.0  # leaps were dropped and taken
