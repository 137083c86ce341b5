"""Small MAVLink client steps shared by the simulator tests (autotest style: act, then wait
for the observable effect; timeouts only guard against hangs, they are never the assertion)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

GUARD_S = 20.0  # wall-clock guard against a hung test, generous for a loaded 2-core machine


def recv(
    conn: Any,
    mtype: str | list[str],
    cond: Callable[[Any], bool] | None = None,
    guard_s: float = GUARD_S,
) -> Any:
    """The next message of `mtype` (satisfying `cond`); fails the test after `guard_s`."""
    types = [mtype] if isinstance(mtype, str) else mtype
    deadline = time.monotonic() + guard_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=0.2)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    raise AssertionError(f"no {types} message{' matching the condition' if cond else ''}")


def collect(conn: Any, mtype: str, sim_span_s: float, guard_s: float = GUARD_S) -> list[Any]:
    """All `mtype` messages over `sim_span_s` of vehicle time (by their time_boot_ms / the
    HEARTBEAT count), so rates are measured on the simulated clock, never the wall clock."""
    start = recv(conn, "SYSTEM_TIME", guard_s=guard_s).time_boot_ms
    out = []
    deadline = time.monotonic() + guard_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=[mtype, "SYSTEM_TIME"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "SYSTEM_TIME":
            if msg.time_boot_ms - start >= sim_span_s * 1000:
                return out
        elif msg.get_type() == mtype:
            out.append(msg)
    raise AssertionError(f"SYSTEM_TIME stopped before {sim_span_s} s of {mtype}")


def count_between_heartbeats(conn: Any, mtype: str, beats: int) -> int:
    """How many `mtype` messages arrive over `beats` autopilot heartbeats (1 Hz, sim time)."""
    recv(conn, "HEARTBEAT")
    n = seen = 0
    while seen < beats:
        msg = recv(conn, [mtype, "HEARTBEAT"])
        if msg.get_type() == "HEARTBEAT":
            seen += 1
        else:
            n += 1
    return n


def hello(conn: Any) -> None:
    """Send a companion heartbeat (makes the link 'active': LIGHT and STATUSTEXT flow)."""
    conn.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def command(conn: Any, cmd: int, *params: float, use_int: bool = False) -> Any:
    """COMMAND_LONG (or COMMAND_INT) to 1/1; returns its COMMAND_ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    if use_int:
        conn.mav.command_int_send(
            1, 1, 0, cmd, 0, 0, p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6]
        )
    else:
        conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", lambda m: m.command == cmd)


def set_interval(conn: Any, msgid: int, hz: float) -> Any:
    us = 1e6 / hz if hz > 0 else -1
    return command(conn, mav.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, us)


def set_mode(conn: Any, mode: int) -> Any:
    return command(conn, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)


def arm(conn: Any, on: bool = True) -> Any:
    return command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if on else 0.0)


def yaw_speed(conn: Any, heading_deg: float, thrust: float) -> None:
    """SET_ATTITUDE_TARGET: absolute heading as a yaw-only quaternion, thrust = speed/WP_SPEED."""
    yaw = math.radians(heading_deg)
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    conn.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, thrust)


def statustext(conn: Any, text: str) -> Any:
    return recv(conn, "STATUSTEXT", lambda m: text in m.text)
