"""ArduPilot Rover's behaviour as seen over MAVLink: modes, arming, GUIDED, failsafes.

Facts follow Rover 4.6/4.7 source (Rover/GCS_MAVLink_Rover.cpp, mode_guided.cpp, GCS_Common.cpp):
SET_* setpoints are ignored outside GUIDED, SET_ATTITUDE_TARGET thrust is a fraction of
WP_SPEED, SET_POSITION_TARGET_LOCAL_NED needs the EKF origin, a heading/speed target older
than 3 s stops the rover ("target not received last 3secs, stopping") but keeps GUIDED, and
MAV_CMD_NAV_SET_YAW_SPEED is compiled out (UNSUPPORTED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.state import VehicleState

MODES: dict[int, str] = {
    0: "MANUAL",
    1: "ACRO",
    3: "STEERING",
    4: "HOLD",
    5: "LOITER",
    6: "FOLLOW",
    7: "SIMPLE",
    8: "DOCK",
    9: "CIRCLE",
    10: "AUTO",
    11: "RTL",
    12: "SMART_RTL",
    15: "GUIDED",
}
MANUAL = 0
ACRO = 1
STEERING = 3
HOLD = 4
GUIDED = 15
AUTO = 10
RTL = 11
SMART_RTL = 12
_MANUAL_INPUT_MODES = frozenset({MANUAL, ACRO, STEERING})  # Mode::has_manual_input()
# Mode::is_autopilot_mode()
_AUTOPILOT_MODES = frozenset({5, 6, 8, 9, AUTO, RTL, SMART_RTL, GUIDED})
# modes that cannot be entered without a position estimate (GUIDED can: DESIGN §3)
_NEED_POSITION = frozenset({5, 6, 7, 8, 9, AUTO, RTL, SMART_RTL})

# AP_ServoRelayEvents::do_set_servo: none, RC pass-thru (manual), sprayer pump and spinner,
# gripper, RCIN1..16; any other SERVOn_FUNCTION means "already in use"
SERVO_FUNCTIONS_FREE_FOR_DO_SET_SERVO = frozenset({0, 1, 22, 23, 28, *range(51, 67)})
GUIDED_TIMEOUT_S = 3.0  # mode_guided.cpp: hard-coded, not a parameter
FORCE_ARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that skips the pre-arm checks
UNSIGNED_ACCEPT_LIST = frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS, mav.MAVLINK_MSG_ID_RADIO})

# Rover's own SET_POSITION_TARGET type_mask bits (Rover/defines.h: x/y only)
_POS_IGNORE = 0b11
_VEL_IGNORE = 0b11 << 3
_ACC_IGNORE = 0b11 << 6
_YAW_IGNORE = 1 << 10
_YAW_RATE_IGNORE = 1 << 11
_ATT_YAW_RATE_IGNORE = 1 << 2
_ATT_THROTTLE_IGNORE = 1 << 6


def wrap_pi(a: float) -> float:
    """An angle in radians wrapped to [-pi, pi)."""
    return (a + math.pi) % math.tau - math.pi


@dataclass
class GuidedTarget:
    """What GUIDED is doing: 'heading' (yaw + speed), 'rate' (turn rate + speed) or 'point'."""

    kind: str
    speed: float = 0.0
    heading: float = 0.0  # rad
    turn_rate: float = 0.0  # rad/s
    x: float = 0.0  # 'point': local NED metres
    y: float = 0.0
    time_s: float = 0.0


class Autopilot:
    """Rover state machine; `demand()` gives the speed and turn rate the motors are asked for."""

    def __init__(self, sim: VehicleState) -> None:
        self.sim = sim
        p = sim.params
        mode = int(p.get("INITIAL_MODE")) if "INITIAL_MODE" in p else MANUAL
        self.mode = mode if mode in MODES else MANUAL
        self.armed = False
        self.target: GuidedTarget | None = None
        self.speed_demand = 0.0
        self.failsafe_gcs = False
        self.failsafe_battery = 0  # 0 none, 1 low, 2 critical
        self._batt_low_since: float | None = None
        self._last_gcs_heartbeat: float | None = None
        self._gcs_lost_since: float | None = None
        self.home_xy = (sim.body.x, sim.body.y)
        # servo outputs 1..N: 0 = never commanded (what SERVO_OUTPUT_RAW shows)
        self.servo_pwm = [0] * sim.cfg.servos.outputs
        self._deadband = math.radians(sim.cfg.rover.heading_deadband_deg)
        self._gain = sim.cfg.rover.heading_gain_per_s
        self._params_read = -1  # the parameter table's revision the figures below are from
        self._read_params()

    def _read_params(self) -> None:
        """The parameters the control loop uses, read again after any of them changed (as
        ArduPilot's controllers hold their parameters, not look them up on every loop)."""
        p = self.sim.params
        if p.revision == self._params_read:
            return
        self._params_read = p.revision
        self._max_rate = math.radians(p.get("ATC_STR_RAT_MAX"))
        self._accel = p.get("ATC_ACCEL_MAX")
        self._decel = p.get("ATC_DECEL_MAX")
        self._wp_radius = p.get("WP_RADIUS")
        self._failsafes_enabled = bool(
            p.get("FS_GCS_ENABLE") or p.get("BATT_LOW_VOLT") > 0 or p.get("BATT_CRT_VOLT") > 0
        )

    # --- state -------------------------------------------------------------------------------

    @property
    def max_turn_rate(self) -> float:
        """ATC_STR_RAT_MAX in rad/s (what full steering output means)."""
        self._read_params()
        return self._max_rate

    @property
    def mode_name(self) -> str:
        """The Rover mode's name (MANUAL, HOLD, GUIDED, ...)."""
        return MODES.get(self.mode, str(self.mode))

    def base_mode(self) -> int:
        """HEARTBEAT base_mode as GCS_MAVLINK_Rover::base_mode builds it."""
        bm = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in _MANUAL_INPUT_MODES:
            bm |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in _AUTOPILOT_MODES:
            bm |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            bm |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    def system_status(self) -> int:
        """GCS_MAVLINK_Rover::vehicle_system_status: CRITICAL in a failsafe (the EKF one only
        bites when armed), STANDBY in HOLD, else ACTIVE."""
        ekf_failsafe = self.armed and not self.sim.ekf_ready
        if self.failsafe_gcs or self.failsafe_battery or ekf_failsafe:
            return mav.MAV_STATE_CRITICAL
        if self.mode == HOLD:
            return mav.MAV_STATE_STANDBY
        return mav.MAV_STATE_ACTIVE

    def set_mode(self, mode: int) -> bool:
        """Rover::set_mode: unknown or not enterable -> False (and the mode stays)."""
        if mode not in MODES:
            return False
        if mode in _NEED_POSITION and not self.sim.ekf_ready:
            self.sim.statustext(mav.MAV_SEVERITY_WARNING, "Flight mode change failed")
            return False
        if mode != self.mode:
            self.target = None  # entering GUIDED starts stopped, leaving it drops the target
            self.mode = mode
        return True

    # --- arming ------------------------------------------------------------------------------

    def prearm_failure(self) -> str | None:
        """Why arming would fail now ("PreArm: ..." text), None if it would not."""
        sim = self.sim
        if sim.params.get("ARMING_CHECK") == 0:
            return None
        if sim.cfg.arming.prearm_failure:
            return sim.cfg.arming.prearm_failure
        arm_volt = sim.params.get("BATT_ARM_VOLT")
        if arm_volt > 0 and sim.battery.voltage < arm_volt:
            return "Battery 1 below minimum arming voltage"
        if self.failsafe_battery:
            return "Battery failsafe"
        return None

    def arm(self, force: bool) -> bool:
        """AP_Arming_Rover::arm: already armed is success; a failed check says why (PreArm)."""
        if self.armed:
            return True
        failure = None if force else self.prearm_failure()
        if failure is not None:
            self.sim.statustext(mav.MAV_SEVERITY_CRITICAL, f"PreArm: {failure}")
            return False
        self.armed = True
        self.sim.statustext(mav.MAV_SEVERITY_INFO, "Throttle armed")
        return True

    def disarm(self) -> bool:
        """Always possible; drops any GUIDED target."""
        if self.armed:
            self.armed = False
            self.target = None
            self.sim.statustext(mav.MAV_SEVERITY_INFO, "Throttle disarmed")
        return True

    # --- commands ----------------------------------------------------------------------------

    def command(self, cmd: int, p: tuple[float, ...], is_int: bool) -> int:
        """One COMMAND_LONG / COMMAND_INT for the vehicle (sitl.protocol answers the requests
        for messages itself); returns the MAV_RESULT for its COMMAND_ACK."""
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return (
                    mav.MAV_RESULT_ACCEPTED if self.set_mode(int(p[1])) else mav.MAV_RESULT_FAILED
                )
            return mav.MAV_RESULT_DENIED
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                ok = self.arm(force=int(p[1]) == FORCE_ARM_MAGIC)
                return mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_FAILED
            if p[0] == 0.0:
                return mav.MAV_RESULT_ACCEPTED if self.disarm() else mav.MAV_RESULT_FAILED
            return mav.MAV_RESULT_UNSUPPORTED
        if cmd == mav.MAV_CMD_DO_SET_SERVO:
            return self._do_set_servo(int(p[0]), int(p[1]))
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return mav.MAV_RESULT_ACCEPTED if self.set_mode(RTL) else mav.MAV_RESULT_FAILED
        if cmd == mav.MAV_CMD_DO_REPOSITION and is_int:
            return self._do_reposition(p)
        # MAV_CMD_NAV_SET_YAW_SPEED is compiled out of Rover 4.6+ and lands here
        return mav.MAV_RESULT_UNSUPPORTED

    def _do_set_servo(self, output: int, pwm: int) -> int:
        """AP_ServoRelayEvents::do_set_servo: only outputs not driven by another function."""
        sim = self.sim
        if not 1 <= output <= len(self.servo_pwm):
            return mav.MAV_RESULT_FAILED
        function = int(sim.params.get(f"SERVO{output}_FUNCTION"))
        if function not in SERVO_FUNCTIONS_FREE_FOR_DO_SET_SERVO:
            sim.statustext(
                mav.MAV_SEVERITY_INFO, f"ServoRelayEvent: Channel {output} is already in use"
            )
            return mav.MAV_RESULT_FAILED
        self.servo_pwm[output - 1] = pwm  # not clamped to SERVOn_MIN/MAX
        if output == sim.cfg.head.servo_output:
            sim.head.command_pwm(pwm)
        return mav.MAV_RESULT_ACCEPTED

    def _do_reposition(self, p: tuple[float, ...]) -> int:
        sim = self.sim
        change_mode = int(p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if self.mode != GUIDED and not change_mode:
            return mav.MAV_RESULT_DENIED
        lat, lon = p[4] * 1e-7, p[5] * 1e-7
        if (lat == 0.0 and lon == 0.0) or not sim.ekf_ready:
            return mav.MAV_RESULT_DENIED
        if self.mode != GUIDED and not self.set_mode(GUIDED):
            return mav.MAV_RESULT_FAILED
        x, y = sim.geo.to_local(lat, lon)
        speed = p[0] if p[0] > 0 else sim.params.get("WP_SPEED")
        self.target = GuidedTarget("point", speed=speed, x=x, y=y, time_s=sim.time_s)
        return mav.MAV_RESULT_ACCEPTED

    # --- setpoints ---------------------------------------------------------------------------

    def set_attitude_target(self, m: mav.MAVLink_set_attitude_target_message) -> None:
        """GCS_MAVLINK_Rover::handle_set_attitude_target: GUIDED only, thrust x WP_SPEED."""
        if self.mode != GUIDED or m.type_mask & _ATT_THROTTLE_IGNORE:
            return
        speed = self.sim.params.get("WP_SPEED") * max(-1.0, min(1.0, m.thrust))
        now = self.sim.time_s
        if m.type_mask & _ATT_YAW_RATE_IGNORE:
            w, x, y, z = m.q
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            self.target = GuidedTarget("heading", speed=speed, heading=yaw, time_s=now)
        else:
            self.target = GuidedTarget("rate", speed=speed, turn_rate=m.body_yaw_rate, time_s=now)

    def set_position_target_local_ned(
        self, m: mav.MAVLink_set_position_target_local_ned_message
    ) -> None:
        """handle_set_position_target_local_ned: GUIDED and an EKF origin; the mask's cases."""
        sim = self.sim
        if self.mode != GUIDED or not sim.ekf_ready:
            return
        frame = m.coordinate_frame
        body = frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED)
        if frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED) and not body:
            return
        tm = m.type_mask
        pos_ignore, vel_ignore = tm & _POS_IGNORE, tm & _VEL_IGNORE
        yaw_ignore, rate_ignore = tm & _YAW_IGNORE, tm & _YAW_RATE_IGNORE
        if not tm & _ACC_IGNORE:
            sim.statustext(
                mav.MAV_SEVERITY_INFO,
                "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask",
            )
            return
        now, h = sim.time_s, sim.body.heading
        if not pos_ignore:
            bx, by = sim.body.x, sim.body.y
            if frame == mav.MAV_FRAME_LOCAL_NED:
                x, y = m.x, m.y
            elif body:
                x = bx + m.x * math.cos(h) - m.y * math.sin(h)
                y = by + m.x * math.sin(h) + m.y * math.cos(h)
            else:
                x, y = bx + m.x, by + m.y
            speed = sim.params.get("WP_SPEED")
            self.target = GuidedTarget("point", speed=speed, x=x, y=y, time_s=now)
            return
        speed_max = sim.params.get("WP_SPEED")
        speed, yaw = 0.0, 0.0
        if not vel_ignore:
            speed = min(speed_max, math.hypot(m.vx, m.vy))
            yaw = math.atan2(m.vy, m.vx) + (h if body else 0.0)
        if not yaw_ignore:
            yaw = m.yaw + (h if body else 0.0)
        if not vel_ignore and (not yaw_ignore or not rate_ignore) and m.vx < 0:
            speed = -speed
        if not rate_ignore and yaw_ignore:
            self.target = GuidedTarget("rate", speed=speed, turn_rate=m.yaw_rate, time_s=now)
        elif not vel_ignore or not yaw_ignore:
            self.target = GuidedTarget("heading", speed=speed, heading=yaw, time_s=now)

    # --- failsafes ---------------------------------------------------------------------------

    def heartbeat_from(self, sysid: int) -> None:
        """Only heartbeats from MAV_GCS_SYSID (4.7's SYSID_MYGCS) hold off the GCS failsafe
        (never the companion's)."""
        if sysid == int(self.sim.params.get("MAV_GCS_SYSID")):
            self._last_gcs_heartbeat = self.sim.time_s
            if self._gcs_lost_since is not None:
                self._gcs_lost_since = None
                if self.failsafe_gcs:
                    self.failsafe_gcs = False
                    self.sim.statustext(mav.MAV_SEVERITY_INFO, "GCS Failsafe Cleared")

    def _failsafe_action(self, action: int) -> None:
        """Rover::failsafe_trigger's FS_ACTION switch: SmartRTL falls to RTL, RTL to Hold."""
        if action in (3, 1) and (action == 1 or not self.set_mode(SMART_RTL)):
            if not self.set_mode(RTL):
                self.set_mode(HOLD)
        elif action == 2 or (action == 4 and not self.set_mode(SMART_RTL)):
            self.set_mode(HOLD)
        elif action == 5:
            self.disarm()

    def _check_failsafes(self) -> None:
        sim, p, now = self.sim, self.sim.params, self.sim.time_s
        last = self._last_gcs_heartbeat
        if (
            p.get("FS_GCS_ENABLE") != 0
            and last is not None
            and now - last > p.get("FS_GCS_TIMEOUT")
        ):
            if self._gcs_lost_since is None:
                self._gcs_lost_since = now
            if (
                not self.failsafe_gcs
                and self.armed
                and now - self._gcs_lost_since > p.get("FS_TIMEOUT")
                and self.mode not in (RTL, HOLD)
            ):
                self.failsafe_gcs = True
                sim.statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe")
                self._failsafe_action(int(p.get("FS_ACTION")))
        low_v, crit_v = p.get("BATT_LOW_VOLT"), p.get("BATT_CRT_VOLT")
        v = sim.battery.voltage
        level = 0
        if crit_v > 0 and v < crit_v:
            level = 2
        elif low_v > 0 and v < low_v:
            level = 1
        if level > self.failsafe_battery:
            if self._batt_low_since is None:
                self._batt_low_since = now
            if now - self._batt_low_since >= p.get("BATT_LOW_TIMER"):
                self.failsafe_battery = level
                used = sim.battery.consumed_mah
                word = "critical" if level == 2 else "low"
                sim.statustext(
                    mav.MAV_SEVERITY_CRITICAL, f"Battery 1 is {word} {v:.2f}V used {used:.0f} mAh"
                )
                act = p.get("BATT_FS_CRT_ACT" if level == 2 else "BATT_FS_LOW_ACT")
                if self.armed:
                    self._failsafe_action(int(act))
        else:
            self._batt_low_since = None

    # --- control -----------------------------------------------------------------------------

    def demand(self, dt: float) -> tuple[float, float]:
        """(speed m/s, turn rate rad/s) asked of the motors this tick, rate-limited."""
        sim = self.sim
        self._read_params()
        if self._failsafes_enabled:
            self._check_failsafes()
        want_speed, want_rate = 0.0, 0.0
        t = self.target
        if t is not None:
            stale = t.kind != "point" and sim.time_s - t.time_s > GUIDED_TIMEOUT_S
            if self.mode == GUIDED and stale:
                sim.statustext(mav.MAV_SEVERITY_WARNING, "target not received last 3secs, stopping")
                self.target = t = None
        if self.armed and sim.ekf_ready:
            want_speed, want_rate = self._guidance(t)
        max_rate = self._max_rate
        want_rate = max(-max_rate, min(max_rate, want_rate))
        # speed ramp: ATC_ACCEL_MAX speeding up, ATC_DECEL_MAX slowing down
        cur = self.speed_demand
        slowing = abs(want_speed) < abs(cur) or want_speed * cur < 0
        step = (self._decel if slowing else self._accel) * dt
        self.speed_demand = cur + max(-step, min(step, want_speed - cur))
        return self.speed_demand, want_rate

    def _guidance(self, t: GuidedTarget | None) -> tuple[float, float]:
        """(speed, turn rate) wanted by the mode, armed and with a position estimate."""
        if self.mode == GUIDED and t is not None:
            if t.kind == "heading":
                return t.speed, self._heading_rate(wrap_pi(t.heading - self.sim.body.heading))
            if t.kind == "rate":
                return t.speed, t.turn_rate
            return self._to_point(t.x, t.y, t.speed)
        if self.mode in (RTL, SMART_RTL):
            hx, hy = self.home_xy
            return self._to_point(hx, hy, self.sim.params.get("WP_SPEED"))
        return 0.0, 0.0

    def _to_point(self, x: float, y: float, speed: float) -> tuple[float, float]:
        body = self.sim.body
        dx, dy = x - body.x, y - body.y
        if math.hypot(dx, dy) <= self._wp_radius:
            return 0.0, 0.0
        err = wrap_pi(math.atan2(dy, dx) - body.heading)
        # slow down for big heading errors so a skid-steer pivots before it drives
        return speed * max(0.0, math.cos(err)), self._heading_rate(err)

    def _heading_rate(self, err: float) -> float:
        """Turn-rate demand for a heading error; none inside the deadband, so a settled rover
        stops turning exactly (real wheels stop on friction) instead of creeping forever."""
        return 0.0 if -self._deadband < err < self._deadband else self._gain * err
