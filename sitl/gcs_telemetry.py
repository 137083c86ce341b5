"""The messages only ground stations read: what makes the simulator look like Rover 4.7.

Rover streams these by default (sitl.streams, "ardupilot" set). None of them drives the
companion; they are built from the simulator's state where it has one (pose, turn rate, the
position estimate) and from fixed figures of a healthy board at rest otherwise. Messages
that never change are packed once.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from mavwire import Outgoing, Packer
from sitl.state import VehicleState

# a healthy board at rest (the figures 4.7 SITL reports, rounded)
VCC_MV = 5000  # POWER_STATUS board supply
FREE_MEMORY_BYTES = 131072  # MEMINFO
IMU_TEMPERATURE_CDEG = 4500  # RAW_IMU / SCALED_IMU* temperature, centi-degrees C
AIR_TEMPERATURE_CDEG = 2500  # SCALED_PRESSURE* temperature
GRAVITY_MG = 1000  # RAW_IMU / SCALED_IMU* z acceleration at rest, milli-g (z down: -1 g)
GRAVITY_M_S2 = 9.80665  # SIMSTATE z acceleration
EARTH_FIELD_MGAUSS = (220.0, 450.0)  # horizontal and downward field near home (CMAC)
GPS_SATELLITES = 10
GPS_EPH_CM = 121  # HDOP x 100
GPS_EPV_CM = 200
GPS_H_ACC_MM = 300
GPS_V_ACC_MM = 500
GPS_VEL_ACC_MM_S = 40
VIBRATION_M_S2 = 0.01
RC_CHANNELS_SENT = 16  # SITL's simulated RC input, every stick centred
RC_CENTRE_US = 1500
SEA_LEVEL_HPA = 1013.25  # ISA: pressure at the home altitude
ISA_LAPSE = 2.25577e-5  # per metre
ISA_EXPONENT = 5.25588

AHRS = Packer(mav.MAVLink_ahrs_message)
AHRS2 = Packer(mav.MAVLink_ahrs2_message)
GPS_RAW_INT = Packer(mav.MAVLink_gps_raw_int_message)
MEMINFO = Packer(mav.MAVLink_meminfo_message)
MISSION_CURRENT = Packer(mav.MAVLink_mission_current_message)
POWER_STATUS = Packer(mav.MAVLink_power_status_message)
RAW_IMU = Packer(mav.MAVLink_raw_imu_message)
RC_CHANNELS = Packer(mav.MAVLink_rc_channels_message)
RC_CHANNELS_SCALED = Packer(mav.MAVLink_rc_channels_scaled_message)
SCALED_IMU2 = Packer(mav.MAVLink_scaled_imu2_message)
SCALED_IMU3 = Packer(mav.MAVLink_scaled_imu3_message)
SCALED_PRESSURE = Packer(mav.MAVLink_scaled_pressure_message)
SCALED_PRESSURE2 = Packer(mav.MAVLink_scaled_pressure2_message)
SIMSTATE = Packer(mav.MAVLink_simstate_message)
VIBRATION = Packer(mav.MAVLink_vibration_message)


class GcsTelemetry:
    """Builders of the ground-station messages, keyed by message id (see `builders`)."""

    def __init__(self, sim: VehicleState) -> None:
        self.sim = sim
        alt_m = sim.geo.alt_mm / 1000.0
        self._pressure_hpa = SEA_LEVEL_HPA * (1.0 - ISA_LAPSE * alt_m) ** ISA_EXPONENT
        self._ahrs = AHRS(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._meminfo = MEMINFO(0, min(FREE_MEMORY_BYTES, 0xFFFF), FREE_MEMORY_BYTES)
        self._mission_current = MISSION_CURRENT(0, 0, mav.MISSION_STATE_NO_MISSION, 0)
        self._power = POWER_STATUS(VCC_MV, 0, mav.MAV_POWER_STATUS_BRICK_VALID)

    def builders(self) -> dict[int, Callable[[], Outgoing | None]]:
        return {
            mav.MAVLINK_MSG_ID_AHRS: lambda: self._ahrs,
            mav.MAVLINK_MSG_ID_AHRS2: self.ahrs2,
            mav.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            mav.MAVLINK_MSG_ID_MEMINFO: lambda: self._meminfo,
            mav.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self._mission_current,
            mav.MAVLINK_MSG_ID_POWER_STATUS: lambda: self._power,
            mav.MAVLINK_MSG_ID_RAW_IMU: self.raw_imu,
            mav.MAVLINK_MSG_ID_RC_CHANNELS: self.rc_channels,
            mav.MAVLINK_MSG_ID_RC_CHANNELS_SCALED: self.rc_channels_scaled,
            mav.MAVLINK_MSG_ID_SCALED_IMU2: lambda: self._scaled_imu(SCALED_IMU2),
            mav.MAVLINK_MSG_ID_SCALED_IMU3: lambda: self._scaled_imu(SCALED_IMU3),
            mav.MAVLINK_MSG_ID_SCALED_PRESSURE: lambda: self._pressure(SCALED_PRESSURE),
            mav.MAVLINK_MSG_ID_SCALED_PRESSURE2: lambda: self._pressure(SCALED_PRESSURE2),
            mav.MAVLINK_MSG_ID_SIMSTATE: self.simstate,
            mav.MAVLINK_MSG_ID_VIBRATION: self.vibration,
        }

    # --- helpers ------------------------------------------------------------------------

    def _ms(self) -> int:
        return round(self.sim.time_s * 1000.0) & 0xFFFFFFFF

    def _us(self) -> int:
        return round(self.sim.time_s * 1e6)

    def _yaw(self) -> float:
        """Heading in radians, wrapped to [-pi, pi) as ATTITUDE has it."""
        return (self.sim.body.heading + math.pi) % math.tau - math.pi

    def _mag(self) -> tuple[int, int, int]:
        """Body-frame magnetic field (mGauss) for the current heading."""
        h = self.sim.body.heading
        horizontal, down = EARTH_FIELD_MGAUSS
        return round(horizontal * math.cos(h)), round(-horizontal * math.sin(h)), round(down)

    def _latlon(self, estimated: bool) -> tuple[int, int]:
        """(lat, lon) 1e-7 deg of the rover; (0, 0) when `estimated` and no estimate yet."""
        sim = self.sim
        if estimated and not sim.ekf_ready:
            return 0, 0
        return sim.geo.to_global(sim.body.x, sim.body.y)

    # --- builders -----------------------------------------------------------------------

    def ahrs2(self) -> Outgoing:
        lat, lon = self._latlon(estimated=True)
        return AHRS2(0.0, 0.0, self._yaw(), self.sim.geo.alt_mm / 1000.0, lat, lon)

    def gps_raw_int(self) -> Outgoing:
        sim = self.sim
        body = sim.body
        fix = mav.GPS_FIX_TYPE_3D_FIX if sim.ekf_ready else mav.GPS_FIX_TYPE_NO_FIX
        lat, lon = self._latlon(estimated=True)
        cog = round(body.heading_deg * 100.0) % 36000
        return GPS_RAW_INT(
            self._us(), fix, lat, lon, sim.geo.alt_mm, GPS_EPH_CM, GPS_EPV_CM,
            round(abs(body.speed) * 100.0), cog, GPS_SATELLITES if sim.ekf_ready else 0,
            sim.geo.alt_mm, GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MM_S, 0, 0,
        )  # fmt: skip

    def raw_imu(self) -> Outgoing:
        mx, my, mz = self._mag()
        rate = round(self.sim.body.turn_rate * 1000.0)
        return RAW_IMU(
            self._us(), 0, 0, -GRAVITY_MG, 0, 0, rate, mx, my, mz, 0, IMU_TEMPERATURE_CDEG
        )

    def _scaled_imu(self, packer: Packer) -> Outgoing:
        mx, my, mz = self._mag()
        rate = round(self.sim.body.turn_rate * 1000.0)
        return packer(self._ms(), 0, 0, -GRAVITY_MG, 0, 0, rate, mx, my, mz, IMU_TEMPERATURE_CDEG)

    def _pressure(self, packer: Packer) -> Outgoing:
        return packer(self._ms(), self._pressure_hpa, 0.0, AIR_TEMPERATURE_CDEG, 0)

    def rc_channels(self) -> Outgoing:
        chans = [RC_CENTRE_US] * RC_CHANNELS_SENT + [0, 0]
        return RC_CHANNELS(self._ms(), RC_CHANNELS_SENT, *chans, 0)

    def rc_channels_scaled(self) -> Outgoing:
        return RC_CHANNELS_SCALED(self._ms(), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def simstate(self) -> Outgoing:
        """The simulator's truth (SIMSTATE is SITL's own): true position even before the
        estimate is ready."""
        lat, lon = self._latlon(estimated=False)
        rate = self.sim.body.turn_rate
        return SIMSTATE(0.0, 0.0, self._yaw(), 0.0, 0.0, -GRAVITY_M_S2, 0.0, 0.0, rate, lat, lon)

    def vibration(self) -> Outgoing:
        v = VIBRATION_M_S2
        return VIBRATION(self._us(), v, v, v, 0, 0, 0)
