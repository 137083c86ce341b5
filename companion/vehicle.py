"""The ArduPilot Rover facade: everything the companion says to and hears from the autopilot.

One `pump()` reads one message and keeps the promises that must hold at every instant:
the telemetry cache and vehicle clock are current, sensors are fed, the GUIDED setpoint is
re-sent at the keep-alive rate, and a mode change away from GUIDED ends commanding at once
(`ControlLost`). Every wait is measured in vehicle time (the autopilot's time_boot_ms), so the
facade behaves the same at any simulator speedup and in replay; wall time is used only for
the connect timeout, link-loss detection, the watchdog and the companion heartbeat.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import CompanionConfig
from companion.link import Link, LinkLost
from companion.sensors import Sensors

GUIDED = 15
HOLD = 4
MODE_NAMES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW",
              7: "SIMPLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED"}  # fmt: skip

# every custom_mode a Rover HEARTBEAT can carry (pymavlink's table of ArduPilot Rover's modes):
# a number outside it is not a mode change but garbage or another vehicle
ROVER_MODES = frozenset(mavutil.mode_mapping_rover)

ACK_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
             4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}  # fmt: skip

# SERVOn_FUNCTION values for which ArduPilot accepts DO_SET_SERVO besides 0 (Disabled):
# RCPassThru and RCIN1..16. SRV_Channel::output_ch then copies RC input over the commanded
# PWM every loop, so for a head servo they are a misconfiguration too: only 0 is right.
SERVO_FUNCTIONS_PASSTHROUGH = {1, *range(51, 67)}
# EKF_STATUS_REPORT flags a rover needs before it can drive (EKF_STATUS_FLAGS).
EKF_READY_FLAGS = mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_POS_HORIZ_ABS
_TYPE_MASK_ATTITUDE = 7  # ignore body roll/pitch/yaw rates: q + thrust only
_TYPE_MASK_VEL_YAW = 2535  # LOCAL_NED: use vx, vy, vz and yaw only
_STATUSTEXT_KEEP = 50
_TWO_PI = 2 * math.pi


def _attitude_sane(msg: Any) -> bool:
    """Finite angles within one turn (a NaN yaw would become a NaN setpoint)."""
    roll, pitch, yaw = msg.roll, msg.pitch, msg.yaw
    # (abs(NaN) <= x is False, abs(inf) <= x is False: the comparison alone rules them out)
    return abs(roll) <= _TWO_PI and abs(pitch) <= _TWO_PI and abs(yaw) <= _TWO_PI


def _hud_sane(msg: Any) -> bool:
    return 0 <= msg.heading <= 360


# per message type: what a healthy autopilot's message satisfies; others are dropped whole
# (a non-finite ATTITUDE would become a NaN heading, and a NaN setpoint)
_SANE: dict[str, Callable[[Any], bool]] = {"ATTITUDE": _attitude_sane, "VFR_HUD": _hud_sane}


class VehicleError(Exception):
    """The vehicle refused, or is not configured for, what the companion needs."""


class ConnectError(VehicleError):
    """No usable autopilot on the link; the message says what was seen instead."""


class PreflightError(VehicleError):
    """A misconfiguration found before taking control; the message says how to fix it."""


class CommandFailed(VehicleError):
    """A COMMAND_LONG was refused or never acknowledged."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result


class ControlLost(VehicleError):
    """Someone else (pilot, failsafe) took the vehicle: stop commanding, never fight back."""


class WatchdogStall(VehicleError):
    """The control loop stalled: setpoints and heartbeats were withheld."""


@dataclass
class Setpoint:
    """The GUIDED target the keep-alive re-sends: an absolute heading and a speed."""

    heading_deg: float
    speed_m_s: float


def head_servo_problem(n: int, function: float | None, hint: str = "") -> str | None:
    """What is wrong with SERVOn_FUNCTION for the head servo (None: it is 0, Disabled)."""
    name = f"SERVO{n}_FUNCTION"
    if function is None:
        return (
            f"{name}: the vehicle did not answer PARAM_REQUEST_READ; check head.servo "
            f"(= {n}) is an output this board has{hint}"
        )
    if int(function) in SERVO_FUNCTIONS_PASSTHROUGH:
        return (
            f"{name} is {int(function)} (RC pass-through): ArduPilot accepts DO_SET_SERVO on "
            f"output {n} but overwrites it with RC input every loop, so the head would not "
            f"hold its sectors. Set {name}=0 (Disabled) for the head servo"
        )
    if int(function) != 0:
        return (
            f"{name} is {int(function)}: output {n} is assigned to another function, so "
            f"DO_SET_SERVO fails ('Channel {n} is already in use'). Set {name}=0, or "
            "set head.servo to the output the head servo is wired to"
        )
    return None


def rangefinder_type_problem(inst: int, rtype: float) -> str | None:
    """What is wrong with RNGFNDn_TYPE (None: a rangefinder is configured)."""
    if int(rtype) == 0:
        return (
            f"RNGFND{inst}_TYPE is 0 (no rangefinder): configure the head's ultrasonic "
            f"sensor (e.g. RNGFND{inst}_TYPE=2 MaxbotixI2C) and reboot"
        )
    return None


def wrap_deg(angle: float) -> float:
    """Wrap to [0, 360)."""
    return angle % 360.0


def heading_error_deg(target: float, current: float) -> float:
    """Signed shortest turn from current to target, in (-180, 180]."""
    err = (target - current + 180.0) % 360.0 - 180.0
    return 180.0 if err == -180.0 else err


class Vehicle:
    """The Rover facade over one Link; see the module docstring."""

    def __init__(
        self,
        link: Link,
        config: CompanionConfig,
        sensors: Sensors,
        *,
        wall_clock: Callable[[], float] = time.monotonic,
        on_statustext: Callable[[int, str], None] | None = None,
    ) -> None:
        self.link = link
        self.config = config
        self.sensors = sensors
        self._wall = wall_clock
        self.on_statustext = on_statustext
        ident = config.identity
        self._target = (ident.autopilot_sysid, ident.autopilot_compid)
        self.last: dict[str, Any] = {}  # telemetry cache: message type -> latest message
        self.time_s: float | None = None  # vehicle clock (time_boot_ms / 1000)
        self.mode: int | None = None
        self.armed = False
        self.statustexts: deque[tuple[float | None, int, str]] = deque(maxlen=_STATUSTEXT_KEEP)
        self.setpoint_timeouts = 0  # "target not received" texts seen (must stay 0)
        self.params: dict[str, float] = {}
        self.wp_speed_m_s = config.steering.wp_speed_default_m_s
        self.in_control = False
        self.control_lost_reason: str | None = None
        self.setpoint: Setpoint | None = None
        self.setpoints_sent = 0
        self._keepalive_period = 1.0 / config.steering.keepalive_hz
        self._next_keepalive: float = -math.inf
        self._hb_period = 1.0 / config.heartbeat.rate_hz
        self._next_hb_wall = -math.inf
        self._last_rx_wall = self._wall()
        self._last_pump_wall: float | None = None
        self._acks: dict[int, Any] = {}  # command id -> latest COMMAND_ACK
        self.async_failures: list[str] = []
        self.stalls = 0
        self.telemetry_rejected = 0  # implausible messages dropped (see _SANE and _agreeing)
        self.heartbeats_refused = 0  # of those: autopilot heartbeats no Rover sends
        self.refused_heartbeat: Any = None  # the last of them (what connect() reports)
        self._leap: list[float] = []  # consecutive time_boot_ms leaps awaiting confirmation
        self._behind: list[float] = []  # consecutive time_boot_ms far behind the clock
        self.clock_rebases = 0  # times the clock was re-based to a confirmed earlier time
        self._ack_watch: set[int] = set()
        self._handlers: dict[str, Callable[[Any], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_ACK": self._on_ack,
            "STATUSTEXT": self._on_statustext,
            "PARAM_VALUE": self._on_param,
        }

    # -- the pump ---------------------------------------------------------------------------

    def pump(self) -> Any:
        """Read at most one message and keep the invariants (keep-alive, control, clock)."""
        now = self._wall()
        self._check_watchdog(now)
        if now >= self._next_hb_wall:
            self._send_heartbeat()
            self._next_hb_wall = now + self._hb_period
        msg = self.link.recv(self.config.link.poll_s)
        if msg is None:
            self._check_link_alive()
            return None
        self._last_rx_wall = self._wall()
        mtype = msg.get_type()
        if not self._plausible(msg, mtype):
            self.telemetry_rejected += 1
            return None
        self.last[mtype] = msg
        for handler in (self._handlers.get(mtype), self.sensors.handler_for(mtype)):
            if handler is not None:
                handler(msg)
        if (
            self.in_control
            and self.setpoint is not None
            and self.time_s is not None
            and self.time_s >= self._next_keepalive
        ):
            self._send_setpoint()  # the keep-alive is due by the vehicle clock
        return msg

    def _plausible(self, msg: Any, mtype: str) -> bool:
        """Whether a message is one a healthy autopilot sends (see `_SANE` and
        `_heartbeat_plausible`) and its time_boot_ms, if it has one, is taken by the clock."""
        sane = self._heartbeat_plausible if mtype == "HEARTBEAT" else _SANE.get(mtype)
        if sane is not None and not sane(msg):
            return False
        t = getattr(msg, "time_boot_ms", None)
        return t is None or self._take_time(t / 1000.0)

    def _take_time(self, t_s: float) -> bool:
        """Move the vehicle clock on to a message's time `t_s`; False for a message to drop.

        A time far ahead is dropped until confirmed (`_agreeing`); far behind is kept and
        re-bases the clock once confirmed (`_rebase`); the clock never runs backwards else."""
        if self.time_s is None:
            self.time_s = t_s  # the first clock is taken: no run is pending before it
            return True
        leap_s = self.config.link.clock_leap_s
        if t_s > self.time_s + leap_s:
            if not self._agreeing(self._leap, t_s):
                return False
        else:
            self._leap.clear()
            if t_s < self.time_s - leap_s:
                if self._agreeing(self._behind, t_s):
                    self._rebase(t_s)
            else:
                self._behind.clear()
        self.time_s = max(self.time_s, t_s)
        return True

    def _heartbeat_plausible(self, msg: Any) -> bool:
        """Whether an autopilot HEARTBEAT is one this vehicle could send: its type and
        autopilot are the configured ones, its custom_mode is a Rover mode and base_mode says
        so (ArduPilot always sets CUSTOM_MODE_ENABLED). Anything else
        (a CRC-valid garbage frame, another vehicle with our ids) is refused and counted, never
        taken as a mode change; a genuine change (HOLD by a pilot) passes and ends control."""
        ident = self.config.identity
        if (
            msg.type == ident.vehicle_type
            and msg.autopilot == ident.autopilot_type
            and msg.custom_mode in ROVER_MODES
            and msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        ):
            return True
        self.heartbeats_refused += 1
        self.refused_heartbeat = msg
        return False

    def _check_link_alive(self) -> None:
        """After an empty receive: LinkLost once the autopilot has been silent too long."""
        timeout_s = self.config.link.link_loss_timeout_s
        if self._wall() - self._last_rx_wall > timeout_s:
            self.in_control = False
            raise LinkLost(f"no message from the autopilot for {timeout_s} s")

    def _agreeing(self, run: list[float], t_s: float) -> bool:
        """Whether a time_boot_ms jump to `t_s` (s) counts, once `clock_leap_confirm`
        messages in a row agree on it (`run` holds the run so far).

        Non-finite ATTITUDE and the like are dropped before this (see `_SANE`). A time_boot_ms
        far ahead of the vehicle clock would freeze every vehicle-time wait (nothing after it
        is 'later'), so a leap counts only once several messages agree on it, as they do
        after a link outage; a lone CRC-valid garbage frame never moves the clock, and a
        message of a leap not yet confirmed is dropped. Far *behind* is what an autopilot
        reboot (time_boot_ms from 0) or a garbage first clock looks like: those messages are
        kept, and the clock is re-based once enough agree (`_rebase`).
        """
        if run and abs(t_s - run[-1]) > self.config.link.clock_leap_s:
            run.clear()
        run.append(t_s)
        if len(run) >= self.config.link.clock_leap_confirm:
            run.clear()
            return True
        return False

    def _rebase(self, t_s: float) -> None:
        """Move the vehicle clock back to `t_s`: without it every vehicle-time wait would
        hang after an autopilot reboot. Waits in progress restart their timeout on the new
        clock (`wait_until`), a `sleep` ends, and the setpoint keep-alive is due at once."""
        self.time_s = t_s
        self.clock_rebases += 1
        self._next_keepalive = t_s

    def _check_watchdog(self, now: float) -> None:
        last, self._last_pump_wall = self._last_pump_wall, now
        limit_s = self.config.watchdog.stall_timeout_s
        if self.in_control and last is not None and now - last > limit_s > 0:
            self._stalled(now - last)

    def _stalled(self, gap_s: float) -> None:
        """The loop went `gap_s` without a pump while in control: stop sending."""
        self.stalls += 1
        self.in_control = False  # nothing more is sent: the autopilot's failsafes act
        limit_s = self.config.watchdog.stall_timeout_s
        raise WatchdogStall(f"control loop stalled {gap_s:.1f} s (limit {limit_s} s)")

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Pump until `predicate()` or `timeout_s` of vehicle time have passed."""
        if predicate():
            return True
        start = self.time_s
        rebases = self.clock_rebases
        wall_start = self._wall()
        while True:
            self.pump()
            if predicate():
                return True
            time_s = self.time_s
            if time_s is None:
                # No vehicle clock yet (no time-stamped message): only then wall time bounds it.
                if self._wall() - wall_start >= timeout_s:
                    return False
            elif start is None:
                start = time_s
            elif time_s - start >= timeout_s:
                return False
            elif self.clock_rebases != rebases:  # the clock went back: time out on the new one
                start, rebases = time_s, self.clock_rebases

    def sleep(self, duration_s: float) -> None:
        """Pass `duration_s` of vehicle time (keep-alive and control checks continue)."""
        while self.time_s is None:
            self.pump()
        end = self.time_s + duration_s
        rebases = self.clock_rebases  # a re-based clock says nothing of the time left: stop

        def done() -> bool:
            now = self.time_s  # never None again once set; the test is for the type checker
            return (now is not None and now >= end) or self.clock_rebases != rebases

        self.wait_until(done, duration_s + self._keepalive_period)

    # -- message handlers -------------------------------------------------------------------

    def _on_heartbeat(self, msg: Any) -> None:
        self.mode = msg.custom_mode
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if self.in_control and (self.mode != GUIDED or not self.armed):
            self.in_control = False
            what = (
                f"mode {MODE_NAMES.get(self.mode, self.mode)}" if self.mode != GUIDED else "disarm"
            )
            self.control_lost_reason = f"{what} by pilot or failsafe"
            raise ControlLost(f"vehicle left GUIDED control ({self.control_lost_reason})")

    def _on_ack(self, msg: Any) -> None:
        self._acks[msg.command] = msg
        if msg.command in self._ack_watch and msg.result != mavlink.MAV_RESULT_ACCEPTED:
            self.async_failures.append(
                f"command {msg.command} {ACK_NAMES.get(msg.result, msg.result)}: "
                + self.recent_text()
            )

    def _on_statustext(self, msg: Any) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        text = text.rstrip("\x00")
        self.statustexts.append((self.time_s, msg.severity, text))
        if "target not received" in text:
            self.setpoint_timeouts += 1
        if self.on_statustext is not None:
            self.on_statustext(msg.severity, text)

    def _on_param(self, msg: Any) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        self.params[name.rstrip("\x00")] = float(msg.param_value)

    def recent_text(self, since_s: float | None = None) -> str:
        """STATUSTEXTs since a vehicle time (all kept ones if None), joined for errors."""
        texts = [t for ts, _, t in self.statustexts if since_s is None or (ts or 0) >= since_s]
        return "; ".join(texts[-5:]) or "no STATUSTEXT from the vehicle"

    # -- sends ------------------------------------------------------------------------------

    def _send_heartbeat(self) -> None:
        self.link.send(
            self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def _time_ms(self) -> int:
        return int((self.time_s or 0.0) * 1000) & 0xFFFFFFFF

    def _send_setpoint(self) -> None:
        sp = self.setpoint
        assert sp is not None
        yaw = math.radians(sp.heading_deg)
        ts, tc = self._target
        if self.config.steering.method == "attitude":
            thrust = max(-1.0, min(1.0, sp.speed_m_s / self.wp_speed_m_s))
            q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            msg = self.link.mav.set_attitude_target_encode(
                self._time_ms(), ts, tc, _TYPE_MASK_ATTITUDE, q, 0.0, 0.0, 0.0, thrust
            )
        else:
            msg = self.link.mav.set_position_target_local_ned_encode(
                self._time_ms(), ts, tc, mavlink.MAV_FRAME_LOCAL_NED, _TYPE_MASK_VEL_YAW,
                0.0, 0.0, 0.0, sp.speed_m_s, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, 0.0,
            )  # fmt: skip
        self.link.send(msg)
        self.setpoints_sent += 1
        if self.time_s is not None:
            self._next_keepalive = self.time_s + self._keepalive_period

    def set_target(self, heading_deg: float, speed_m_s: float) -> None:
        """Command an absolute heading and a speed now; the keep-alive repeats it."""
        if not self.in_control:
            raise ControlLost(self.control_lost_reason or "not in control of the vehicle")
        # a loop that resumes after a stall must not get one more setpoint out before the
        # next pump notices: the watchdog is checked on every send, not only in pump()
        self._check_watchdog(self._wall())
        if not (math.isfinite(heading_deg) and math.isfinite(speed_m_s)):
            raise ValueError(f"setpoint must be finite, got {heading_deg}, {speed_m_s}")
        self.setpoint = Setpoint(wrap_deg(heading_deg), speed_m_s)
        self._send_setpoint()

    def hold_position(self) -> None:
        """Speed 0 on the current target heading (or the current heading)."""
        heading = self.setpoint.heading_deg if self.setpoint else self.heading_deg()
        self.set_target(heading, 0.0)

    def release(self) -> None:
        """Stop commanding (setpoints cease); the vehicle is not told anything else."""
        self.in_control = False
        self.setpoint = None

    def command_long(
        self, command: int, params: tuple[float, ...], *, wait: bool = True, what: str = ""
    ) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK (retries per config).

        With wait=False the ACK is watched in the background and a refusal is recorded in
        `async_failures` (the head sweep checks it between sectors).
        """
        cfg = self.config.command
        ts, tc = self._target
        p = (list(params) + [0.0] * 7)[:7]
        name = what or f"command {command}"
        self._check_watchdog(self._wall())  # no command out of a loop that just stalled
        if not wait:
            self._ack_watch.add(command)
            self.link.send(self.link.mav.command_long_encode(ts, tc, command, 0, *p))
            return mavlink.MAV_RESULT_IN_PROGRESS
        for attempt in range(cfg.retries):
            self._acks.pop(command, None)
            self.link.send(self.link.mav.command_long_encode(ts, tc, command, attempt, *p))
            if self.wait_until(lambda: command in self._acks, cfg.ack_timeout_s):
                result = self._acks[command].result
                if result == mavlink.MAV_RESULT_IN_PROGRESS:
                    continue
                return result
        raise CommandFailed(
            f"{name}: no COMMAND_ACK after {cfg.retries} attempts{self.signing_hint()}", None
        )

    def signing_hint(self) -> str:
        """Why a vehicle may ignore every command: it signs, and so wants signed packets."""
        sig = self.link.mav.signing
        if sig.secret_key is None and sig.sig_count > 0:
            return (
                "; the vehicle sends MAVLink2-signed packets, so it ignores unsigned ones: "
                "set [link.signing] key_file or key_env"
            )
        return ""

    def _collect_failure_texts(self) -> None:
        """After a refusal: the autopilot's reason (STATUSTEXT) may trail the COMMAND_ACK."""
        self.sleep(self.config.command.failure_text_s)

    def _check(self, result: int, what: str, since_s: float | None) -> None:
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self._collect_failure_texts()
            raise CommandFailed(
                f"{what} refused: {ACK_NAMES.get(result, result)} ({self.recent_text(since_s)})",
                result,
            )

    # -- connect, streams, params -----------------------------------------------------------

    def connect(self) -> None:
        """Wait (wall clock) for the autopilot heartbeat; say precisely what was seen if none."""
        timeout = self.config.link.connect_timeout_s
        deadline = self._wall() + timeout
        ident = self.config.identity
        while self._wall() < deadline:
            msg = self.pump_connecting()
            if msg is not None and msg.get_type() == "HEARTBEAT":
                return
        if self.refused_heartbeat is not None:
            hb = self.refused_heartbeat
            raise ConnectError(
                f"autopilot {ident.autopilot_sysid}/{ident.autopilot_compid} sent "
                f"{self.heartbeats_refused} HEARTBEAT(s) but none a Rover sends: vehicle type "
                f"{hb.type}, autopilot {hb.autopilot}, mode {hb.custom_mode}; expected vehicle "
                f"type {ident.vehicle_type} (MAV_TYPE_GROUND_ROVER), autopilot "
                f"{ident.autopilot_type} (ARDUPILOTMEGA) and a Rover mode number: "
                "is this an ArduPilot Rover?"
            )
        c = self.link.counters
        if c.bytes_received == 0:
            seen = "no bytes at all (wrong port/baud, or SERIALn_PROTOCOL is not MAVLink2)"
        elif c.foreign_heartbeats:
            others = ", ".join(
                f"sysid {s} compid {cid} type {typ}"
                for (s, cid), typ in c.foreign_heartbeats.items()
            )
            seen = (
                f"heartbeats only from {others}; set identity.autopilot_sysid/compid "
                "(and identity.sysid) to the vehicle's MAV_SYSID (SYSID_THISMAV before 4.7)"
            )
        elif c.received == 0 and c.foreign_ignored == 0:
            seen = f"{c.bytes_received} bytes but no valid MAVLink frame ({c.bad_frames} bad)"
        else:
            seen = f"{c.received + c.foreign_ignored} MAVLink messages but no HEARTBEAT"
        raise ConnectError(
            f"no heartbeat from autopilot {ident.autopilot_sysid}/{ident.autopilot_compid} "
            f"within {timeout} s: saw {seen}"
        )

    def pump_connecting(self) -> Any:
        """One pump during connect: link silence is not yet link loss."""
        self._last_rx_wall = self._wall()
        return self.pump()

    def request_streams(self) -> list[str]:
        """SET_MESSAGE_INTERVAL for each configured stream; returns the refusals (warnings)."""
        problems = []
        for name, rate_hz in self.config.streams.items():
            if rate_hz <= 0:
                continue
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            interval_us = 1e6 / rate_hz
            try:
                result = self.command_long(
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    (msg_id, interval_us),
                    what=f"SET_MESSAGE_INTERVAL {name}",
                )
            except CommandFailed as exc:
                problems.append(str(exc))
                continue
            if result != mavlink.MAV_RESULT_ACCEPTED:
                problems.append(f"stream {name}: {ACK_NAMES.get(result, result)}")
        return problems

    def read_param(self, name: str) -> float | None:
        """PARAM_REQUEST_READ by name; None if the vehicle has no such parameter."""
        cfg = self.config.command
        ts, tc = self._target
        self.params.pop(name, None)
        for _ in range(cfg.param_retries):
            self.link.send(self.link.mav.param_request_read_encode(ts, tc, name.encode(), -1))
            if self.wait_until(lambda: name in self.params, cfg.param_timeout_s):
                return self.params[name]
        return None

    # -- readiness, preflight, control ------------------------------------------------------

    def wait_ready(self) -> None:
        """Wait for a usable position estimate (GUIDED is accepted long before it exists)."""
        cfg = self.config.ready

        def ready() -> bool:
            ekf = self.last.get("EKF_STATUS_REPORT")
            gpi = self.last.get("GLOBAL_POSITION_INT")
            ekf_ok = not cfg.require_ekf or (
                ekf is not None and (ekf.flags & EKF_READY_FLAGS) == EKF_READY_FLAGS
                and not ekf.flags & mavlink.EKF_UNINITIALIZED
            )  # fmt: skip
            pos_ok = not cfg.require_position or (gpi is not None and (gpi.lat or gpi.lon))
            return bool(ekf_ok and pos_ok)

        if not self.wait_until(ready, cfg.timeout_s):
            ekf = self.last.get("EKF_STATUS_REPORT")
            seen = f"EKF flags 0x{ekf.flags:x}" if ekf else "no EKF_STATUS_REPORT"
            gpi = "a valid" if self.last.get("GLOBAL_POSITION_INT") else "no"
            raise PreflightError(
                f"position estimate not ready after {cfg.timeout_s} s of vehicle time: {seen}, "
                f"{gpi} GLOBAL_POSITION_INT (wait for GPS/EKF, or relax [ready] in the config)"
                + self.signing_hint()
            )

    def preflight(self) -> dict[str, float]:
        """Read WP_SPEED and check head servo, rangefinder and light; actionable errors."""
        found: dict[str, float] = {}
        wp = self.read_param("WP_SPEED")
        if wp is not None and wp > 0:
            self.wp_speed_m_s = wp
            found["WP_SPEED"] = wp
        n = self.config.head.servo
        fn_name = f"SERVO{n}_FUNCTION"
        fn = self.read_param(fn_name)
        problem = head_servo_problem(n, fn, self.signing_hint())
        if problem is not None:
            raise PreflightError(problem)
        assert fn is not None  # (no problem: it was read)
        found[fn_name] = fn
        inst = self.config.sensors.range.sensor_id + 1
        rtype = self.read_param(f"RNGFND{inst}_TYPE")
        if rtype is not None:
            found[f"RNGFND{inst}_TYPE"] = rtype
            problem = rangefinder_type_problem(inst, rtype)
            if problem is not None:
                raise PreflightError(problem)
        # Rover 4.6+ names the limit RNGFNDn_MAX in metres; 4.5 has RNGFNDn_MAX_CM.
        rmax = self.read_param(f"RNGFND{inst}_MAX")
        if rmax is not None:
            found[f"RNGFND{inst}_MAX"] = rmax
        else:
            rmax_cm = self.read_param(f"RNGFND{inst}_MAX_CM")
            if rmax_cm is not None:
                found[f"RNGFND{inst}_MAX_CM"] = rmax_cm
        light = self.config.sensors.light
        if not self.wait_until(
            lambda: self.sensors.light.latest(self.time_s or 0.0) is not None,
            light.presence_timeout_s,
        ):
            raise PreflightError(
                f"light source: no NAMED_VALUE_FLOAT {light.name!r} within "
                f"{light.presence_timeout_s} s; is the light Lua script installed and "
                "SCR_ENABLE=1 (see companion/ardupilot)?"
            )
        self.wait_streams()
        return found

    def wait_streams(self) -> None:
        """The rangefinder and heading streams must flow before the first sweep; a lost
        SET_MESSAGE_INTERVAL (or its ACK) is re-sent once before this becomes an error."""
        sensor_id = self.config.sensors.range.sensor_id
        timeout = self.config.sensors.light.presence_timeout_s

        def flowing() -> bool:
            return self.sensors.range.latest is not None and "ATTITUDE" in self.last

        if self.wait_until(flowing, timeout):
            return
        self.request_streams()
        if not self.wait_until(flowing, timeout):
            missing = (
                "ATTITUDE"
                if self.sensors.range.latest is not None
                else (f"DISTANCE_SENSOR id {sensor_id}")
            )
            raise PreflightError(
                f"no {missing} within {timeout} s although requested with "
                "SET_MESSAGE_INTERVAL: check the rangefinder (RNGFNDn_TYPE, wiring) and "
                "sensors.range.sensor_id"
            )

    def set_mode(self, mode: int) -> None:
        """DO_SET_MODE with ACK, then confirm from HEARTBEAT custom_mode."""
        name = MODE_NAMES.get(mode, str(mode))
        since = self.time_s
        result = self.command_long(
            mavlink.MAV_CMD_DO_SET_MODE,
            (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode),
            what=f"mode {name}",
        )
        self._check(result, f"mode {name}", since)
        if not self.wait_until(lambda: self.mode == mode, self.config.command.confirm_timeout_s):
            raise CommandFailed(f"mode {name} acknowledged but HEARTBEAT still shows {self.mode}")

    def arm(self) -> None:
        """Arm with ACK and HEARTBEAT confirmation; PreArm texts go into the error."""
        if self.armed:
            return
        since = self.time_s
        result = self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), what="arm")
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self._collect_failure_texts()
            prearm = [t for ts, _, t in self.statustexts if t.startswith("PreArm") and
                      (since is None or (ts or 0) >= since)]  # fmt: skip
            detail = "; ".join(prearm) or self.recent_text(since)
            raise CommandFailed(f"arming refused ({ACK_NAMES.get(result, result)}): {detail}")
        if not self.wait_until(lambda: self.armed, self.config.command.confirm_timeout_s):
            raise CommandFailed("arm acknowledged but HEARTBEAT does not show armed")

    def disarm(self) -> None:
        result = self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,), what="disarm")
        self._check(result, "disarm", None)

    def take_control(self) -> None:
        """GUIDED + armed, confirmed; from now on a mode change means ControlLost."""
        self.set_mode(GUIDED)
        self.arm()
        if self.mode != GUIDED:
            mode = MODE_NAMES.get(self.mode, self.mode) if self.mode is not None else "unknown"
            raise ControlLost(f"mode changed to {mode} while arming (pilot or failsafe)")
        self.in_control = True
        self.control_lost_reason = None
        self.set_target(self.heading_deg(), 0.0)

    def finish(self, *, disarm: bool = False) -> None:
        """Leave the vehicle stopped in HOLD, if we still have it; never fight a pilot."""
        if not self.in_control:
            self.release()
            return
        try:
            self.hold_position()
            self.in_control = False  # no more setpoints: HOLD takes over
            self.set_mode(HOLD)
            if disarm:
                self.disarm()
        finally:
            self.release()

    def set_servo(self, servo: int, pwm_us: int, *, wait: bool = True) -> None:
        """DO_SET_SERVO (output number is 1-based); FAILED names the channel conflict."""
        since = self.time_s
        result = self.command_long(
            mavlink.MAV_CMD_DO_SET_SERVO, (servo, pwm_us), wait=wait, what=f"servo {servo}"
        )
        if wait:
            self._check(result, f"DO_SET_SERVO {servo} {pwm_us}", since)

    # -- telemetry --------------------------------------------------------------------------

    def heading_deg(self) -> float:
        """Current heading, 0..360 clockwise from north (ATTITUDE yaw, else VFR_HUD)."""
        att = self.last.get("ATTITUDE")
        if att is not None:
            return wrap_deg(math.degrees(att.yaw))
        hud = self.last.get("VFR_HUD")
        if hud is not None:
            return wrap_deg(float(hud.heading))
        raise VehicleError("no ATTITUDE or VFR_HUD received yet: heading unknown")
