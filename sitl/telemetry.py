"""Outgoing telemetry: one builder per streamed message, filled from the simulator's state.

Field conventions are ArduPilot's (GCS_Common.cpp): SYS_STATUS mV / cA / %, BATTERY_STATUS
pack voltage in voltages[0] and UINT16_MAX in unused cells, DISTANCE_SENSOR in cm with the
fixed RNGFND1_ORIENT, RANGEFINDER in metres, GLOBAL_POSITION_INT zero until the EKF has an
origin, LOCAL_POSITION_NED only once it has one, SERVO_OUTPUT_RAW 0 on never-used outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from mavwire import Outgoing, Packer
from sitl.autopilot import Autopilot
from sitl.gcs_telemetry import GcsTelemetry
from sitl.state import VehicleState

UINT16_MAX = 0xFFFF
INT16_MAX = 0x7FFF

# EKF_STATUS_REPORT flags: a healthy EKF3 on a rover (attitude, velocities, positions)
EKF_FLAGS_READY = (
    mav.EKF_ATTITUDE
    | mav.EKF_VELOCITY_HORIZ
    | mav.EKF_VELOCITY_VERT
    | mav.EKF_POS_HORIZ_REL
    | mav.EKF_POS_HORIZ_ABS
    | mav.EKF_POS_VERT_ABS
    | mav.EKF_PRED_POS_HORIZ_REL
    | mav.EKF_PRED_POS_HORIZ_ABS
)
EKF_FLAGS_WARMUP = mav.EKF_ATTITUDE | mav.EKF_UNINITIALIZED

# SYS_STATUS sensor bits as Rover 4.7 SITL reports them with default parameters
# (GCS_MAVLINK::update_sensor_status_flags and GCS_Rover::update_vehicle_sensor_status_flags).
# Present: IMU, compass, baro, GPS, motors, RC, geofence, AHRS, logging, battery, pre-arm and
# the four mode controllers; the geofence is present and healthy but enabled only with
# FENCE_ENABLE (MAVProxy announces "fence breach" when a present fence is not healthy).
_S = mav
_SENSORS_BASE = (
    _S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _S.MAV_SYS_STATUS_SENSOR_3D_MAG | _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | _S.MAV_SYS_STATUS_SENSOR_GPS | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER | _S.MAV_SYS_STATUS_AHRS
    | _S.MAV_SYS_STATUS_SENSOR_BATTERY | _S.MAV_SYS_STATUS_PREARM_CHECK
)  # fmt: skip
_STABILIZED = (
    _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
)
_POSITION_CONTROL = (
    _S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
)
SENSORS_PRESENT = (
    _SENSORS_BASE
    | _STABILIZED
    | _POSITION_CONTROL
    | _S.MAV_SYS_STATUS_GEOFENCE
    | _S.MAV_SYS_STATUS_LOGGING
)  # fmt: skip  (0x1331dc2f)
SENSORS_ENABLED = _SENSORS_BASE  # (0x1221802f)
# 4.7 SITL reports LASER_POSITION healthy with or without a rangefinder
SENSORS_HEALTH = (
    _SENSORS_BASE
    | _S.MAV_SYS_STATUS_GEOFENCE
    | _S.MAV_SYS_STATUS_LOGGING
    | _S.MAV_SYS_STATUS_SENSOR_LASER_POSITION
)  # fmt: skip  (0x1331812f)
RANGEFINDER_BIT = _S.MAV_SYS_STATUS_SENSOR_LASER_POSITION  # present + enabled with one
# healthy only once the position estimate is up (GPS fix, EKF) and the pre-arm checks pass
NOT_UP_YET = _S.MAV_SYS_STATUS_SENSOR_GPS | _S.MAV_SYS_STATUS_AHRS
PREARM_BIT = _S.MAV_SYS_STATUS_PREARM_CHECK
# Rover modes whose attitude_stabilized() is false (ModeManual, ModeHold)
_UNSTABILIZED_MODES = frozenset({0, 4})
# Mode::is_autopilot_mode(): LOITER, FOLLOW, DOCK, CIRCLE, AUTO, RTL, SMART_RTL, GUIDED
_AUTOPILOT_MODES = frozenset({5, 6, 8, 9, 10, 11, 12, 15})

# SERVOn_FUNCTION values of the drive outputs (ArduPilot SRV_Channel::Aux_servo_function_t)
_THROTTLE_LEFT = 73
_THROTTLE_RIGHT = 74
_THROTTLE = 70
_STEERING = 26

FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | mav.FIRMWARE_VERSION_TYPE_DEV
CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
)


# the streamed messages, packed straight from their fields (mavwire.Packer)
HEARTBEAT = Packer(mav.MAVLink_heartbeat_message)
SYS_STATUS = Packer(mav.MAVLink_sys_status_message)
BATTERY_STATUS = Packer(mav.MAVLink_battery_status_message)
ATTITUDE = Packer(mav.MAVLink_attitude_message)
VFR_HUD = Packer(mav.MAVLink_vfr_hud_message)
GLOBAL_POSITION_INT = Packer(mav.MAVLink_global_position_int_message)
LOCAL_POSITION_NED = Packer(mav.MAVLink_local_position_ned_message)
EKF_STATUS_REPORT = Packer(mav.MAVLink_ekf_status_report_message)
DISTANCE_SENSOR = Packer(mav.MAVLink_distance_sensor_message)
RANGEFINDER = Packer(mav.MAVLink_rangefinder_message)
SERVO_OUTPUT_RAW = Packer(mav.MAVLink_servo_output_raw_message)
SYSTEM_TIME = Packer(mav.MAVLink_system_time_message)
AUTOPILOT_VERSION = Packer(mav.MAVLink_autopilot_version_message)
HOME_POSITION = Packer(mav.MAVLink_home_position_message)
NAMED_VALUE_FLOAT = Packer(mav.MAVLink_named_value_float_message)


class Telemetry:
    """Builds messages on demand. Every builder is a pure function of the vehicle's state
    (none draws a random number or changes anything), so a message built twice in a tick
    (two links, a stream and a request) is the same message."""

    def __init__(self, sim: VehicleState, autopilot: Autopilot) -> None:
        self.sim = sim
        self.autopilot = autopilot
        self.builders: dict[int, Callable[[], Outgoing | None]] = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mav.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            mav.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mav.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status_report,
            mav.MAVLINK_MSG_ID_DISTANCE_SENSOR: self.distance_sensor,
            mav.MAVLINK_MSG_ID_RANGEFINDER: self.rangefinder,
            mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mav.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            **GcsTelemetry(sim).builders(),
        }

    def build(self, msgid: int) -> Outgoing | None:
        """The message for `msgid` now (None: not available, e.g. no EKF origin yet)."""
        return self.builders[msgid]()

    def _ms(self) -> int:
        """time_boot_ms now."""
        return round(self.sim.time_s * 1000.0) & 0xFFFFFFFF

    # --- builders ----------------------------------------------------------------------------

    def heartbeat(self) -> Outgoing:
        ap = self.autopilot
        return HEARTBEAT(
            mav.MAV_TYPE_GROUND_ROVER,
            mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            ap.base_mode(),
            ap.mode,
            ap.system_status(),
            3,
        )

    def sensor_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS (present, enabled, health) now: see SENSORS_PRESENT and below."""
        sim = self.sim
        p = sim.params
        present, enabled, health = SENSORS_PRESENT, SENSORS_ENABLED, SENSORS_HEALTH
        if p.get("RNGFND1_TYPE") != 0:
            present |= RANGEFINDER_BIT
            enabled |= RANGEFINDER_BIT
        if "FENCE_ENABLE" in p and p.get("FENCE_ENABLE") != 0:
            enabled |= mav.MAV_SYS_STATUS_GEOFENCE
        mode = self.autopilot.mode
        if mode not in _UNSTABILIZED_MODES:
            enabled |= _STABILIZED
            health |= _STABILIZED
        if mode in _AUTOPILOT_MODES:
            enabled |= _POSITION_CONTROL
            health |= _POSITION_CONTROL
        if not sim.ekf_ready:
            health &= ~NOT_UP_YET
        if not sim.ekf_ready or self.autopilot.prearm_failure() is not None:
            health &= ~PREARM_BIT
        return present, enabled, health

    def sys_status(self) -> Outgoing:
        b = self.sim.battery
        present, enabled, health = self.sensor_bits()
        return SYS_STATUS(
            present,
            enabled,
            health,
            100,  # load (per mille)
            min(UINT16_MAX - 1, round(b.voltage * 1000.0)),
            round(b.current_a * 100.0),
            b.remaining_pct,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def battery_status(self) -> Outgoing:
        b = self.sim.battery
        cells = [UINT16_MAX] * 10
        cells[0] = min(UINT16_MAX - 1, round(b.voltage * 1000.0))
        return BATTERY_STATUS(
            0,
            mav.MAV_BATTERY_FUNCTION_UNKNOWN,
            mav.MAV_BATTERY_TYPE_UNKNOWN,  # what ArduPilot reports for an analog monitor
            INT16_MAX,
            cells,
            round(b.current_a * 100.0),
            round(b.consumed_mah),
            -1,
            b.remaining_pct,
            0,
            mav.MAV_BATTERY_CHARGE_STATE_OK,
            [0, 0, 0, 0],
            0,
            0,
        )

    def attitude(self) -> Outgoing:
        body = self.sim.body
        yaw = (body.heading + math.pi) % math.tau - math.pi
        return ATTITUDE(self._ms(), 0.0, 0.0, yaw, 0.0, 0.0, body.turn_rate)

    def vfr_hud(self) -> Outgoing:
        sim = self.sim
        body = sim.body
        speed = abs(body.speed)
        throttle = round(100.0 * self.autopilot.speed_demand / sim.cfg.rover.max_speed_mps)
        return VFR_HUD(
            speed,
            speed,
            int(body.heading_deg) % 360,
            min(100, abs(throttle)),  # ArduPilot sends abs(throttle) (uint16 field)
            sim.geo.alt_mm / 1000.0,
            0.0,
        )

    def global_position_int(self) -> Outgoing:
        sim = self.sim
        body = sim.body
        vx = body.speed * math.cos(body.heading)
        vy = body.speed * math.sin(body.heading)
        hdg = round(body.heading_deg * 100.0) % 36000
        if not sim.ekf_ready:
            return GLOBAL_POSITION_INT(self._ms(), 0, 0, 0, 0, 0, 0, 0, hdg)
        lat, lon = sim.geo.to_global(body.x, body.y)
        return GLOBAL_POSITION_INT(
            self._ms(), lat, lon, sim.geo.alt_mm, 0, round(vx * 100.0), round(vy * 100.0), 0, hdg
        )

    def local_position_ned(self) -> Outgoing | None:
        sim = self.sim
        if not sim.ekf_ready:
            return None
        body = sim.body
        vx = body.speed * math.cos(body.heading)
        vy = body.speed * math.sin(body.heading)
        return LOCAL_POSITION_NED(self._ms(), body.x, body.y, 0.0, vx, vy, 0.0)

    def ekf_status_report(self) -> Outgoing:
        ready = self.sim.ekf_ready
        var = 0.02 if ready else 1.0
        flags = EKF_FLAGS_READY if ready else EKF_FLAGS_WARMUP
        return EKF_STATUS_REPORT(flags, var, var, var, var, 0.0, 0.0)

    def _range_limits_cm(self) -> tuple[int, int, int]:
        """(min cm, max cm, orientation) from RNGFND1_*."""
        p = self.sim.params
        return (
            round(p.get("RNGFND1_MIN") * 100.0),
            round(p.get("RNGFND1_MAX") * 100.0),
            int(p.get("RNGFND1_ORIENT")),
        )

    def _range_reported_cm(self, lo: int, hi: int) -> int:
        """The rangefinder's reading as ArduPilot reports it: within RNGFND1_MIN/MAX, and
        no_echo_cm when nothing is in range."""
        cm = self.sim.range_cm
        return self.sim.cfg.rangefinder.no_echo_cm if cm is None or cm > hi else max(lo, cm)

    def distance_sensor(self) -> Outgoing | None:
        """DISTANCE_SENSOR in cm; none without a rangefinder (RNGFND1_TYPE 0).

        Sent without its MAVLink2 extensions (fov, quaternion, signal quality: all zero,
        as the Packer fills them in), which packs only the base fields: the same bytes."""
        if self.sim.params.get("RNGFND1_TYPE") == 0:
            return None  # ArduPilot has no rangefinder to report, even when asked
        lo, hi, orient = self._range_limits_cm()
        rf = self.sim.cfg.rangefinder
        current = self._range_reported_cm(lo, hi)
        return DISTANCE_SENSOR(self._ms(), lo, hi, current, rf.sensor_type, rf.instance, orient, 0)

    def rangefinder(self) -> Outgoing | None:
        if self.sim.params.get("RNGFND1_TYPE") == 0:
            return None
        lo, hi, _ = self._range_limits_cm()
        return RANGEFINDER(self._range_reported_cm(lo, hi) / 100.0, 0.0)

    def servo_output_raw(self) -> Outgoing:
        """SERVO_OUTPUT_RAW: commanded PWM, not positions; 0 on outputs never used."""
        pwm = self.motor_pwm()
        return SERVO_OUTPUT_RAW(round(self.sim.time_s * 1e6) & 0xFFFFFFFF, 0, *pwm[:16])

    def motor_pwm(self) -> list[int]:
        """SERVO_OUTPUT_RAW values: motors from the demands, others as last commanded."""
        ap, p = self.autopilot, self.sim.params
        out = list(ap.servo_pwm)
        throttle = ap.speed_demand / self.sim.cfg.rover.max_speed_mps if ap.armed else 0.0
        max_rate = ap.max_turn_rate
        steer = self.sim.body.turn_rate / max_rate if ap.armed and max_rate > 0 else 0.0
        mix = {
            _THROTTLE_LEFT: throttle + steer,
            _THROTTLE_RIGHT: throttle - steer,
            _THROTTLE: throttle,
            _STEERING: steer,
        }
        for i in range(len(out)):
            n = i + 1
            function = int(p.get(f"SERVO{n}_FUNCTION"))
            if function not in mix:
                continue
            trim = p.get(f"SERVO{n}_TRIM")
            up, down = p.get(f"SERVO{n}_MAX") - trim, trim - p.get(f"SERVO{n}_MIN")
            x = max(-1.0, min(1.0, mix[function]))
            out[i] = round(trim + x * (up if x > 0 else down))
        return out

    def system_time(self) -> Outgoing:
        sim = self.sim
        unix_us = round((sim.cfg.sim.epoch_unix_s + sim.time_s) * 1e6)
        return SYSTEM_TIME(unix_us, self._ms())

    def autopilot_version(self) -> Outgoing:
        sysid = self.sim.cfg.identity.sysid
        return AUTOPILOT_VERSION(
            CAPABILITIES,
            FLIGHT_SW_VERSION,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x48554D4151000000 + sysid,  # "HUMAQ" + sysid: a stable board uid
            [0] * 18,
        )

    def home_position(self) -> Outgoing | None:
        sim = self.sim
        if not sim.ekf_ready:
            return None
        hx, hy = self.autopilot.home_xy
        lat, lon = sim.geo.to_global(hx, hy)
        return HOME_POSITION(
            lat, lon, sim.geo.alt_mm, hx, hy, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0
        )
