"""Sensor intake: battery, rangefinder and light, turned from MAVLink into checked samples.

Everything that reaches the learning core passes through here, so this is where invalid
values stop: sentinels (-1, UINT16_MAX), NaN/inf, out-of-range readings. A sample carries the
vehicle time (time_boot_ms) it was measured at, so the head can insist on fresh samples.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from filterpy.kalman import KalmanFilter

from companion.config import BatteryConfig, LightConfig, RangeConfig, SensorsConfig

UINT16_MAX = 65535
_MV_PER_V = 1000.0
_MS_PER_S = 1000.0


class Sample(NamedTuple):
    """One reading and the vehicle time (s) it was measured at."""

    time_s: float
    value: float


class BatteryMonitor:
    """Pack voltage smoothed by a 1-D Kalman filter, with the Hunger threshold and floor.

    The filter rides through the voltage sag of a turn and sensor noise, and the hysteresis
    keeps the Hunger state from chattering around the threshold (one flip per crossing).
    """

    def __init__(self, config: BatteryConfig) -> None:
        self.config = config
        self._kf: KalmanFilter | None = None
        self.low = False
        self.critical = False
        self.rejected = 0
        self._use_battery_status = config.source == "battery_status"

    @property
    def voltage(self) -> float | None:
        """The filtered voltage, None until a first valid reading."""
        return None if self._kf is None else float(self._kf.x[0, 0])

    def on_sys_status(self, msg: Any) -> None:
        if self.config.source == "battery_status" or self._use_battery_status:
            return
        mv = msg.voltage_battery
        if mv == UINT16_MAX or mv <= 0:  # unknown
            return
        self.add_voltage(mv / _MV_PER_V)

    def on_battery_status(self, msg: Any) -> None:
        if self.config.source == "sys_status" or msg.id != self.config.battery_id:
            return
        self._use_battery_status = True
        cells = [v for v in msg.voltages if v != UINT16_MAX]
        # ArduPilot sends the pack voltage in voltages[0] unless it measures cells one by one.
        mv = sum(cells) if len(cells) > 1 else (cells[0] if cells else 0)
        if mv <= 0:
            return
        self.add_voltage(mv / _MV_PER_V)

    def add_voltage(self, volts: float) -> None:
        """Filter one pack-voltage reading; out-of-range readings are counted and dropped."""
        cfg = self.config
        if not math.isfinite(volts) or not cfg.min_valid_v <= volts <= cfg.max_valid_v:
            self.rejected += 1
            return
        if self._kf is None:
            kf = KalmanFilter(dim_x=1, dim_z=1)
            kf.x = np.array([[volts]])
            kf.F = np.eye(1)
            kf.H = np.eye(1)
            kf.P *= cfg.measurement_noise_v2
            kf.R *= cfg.measurement_noise_v2
            kf.Q *= cfg.process_noise_v2
            self._kf = kf
        else:
            self._kf.predict()
            self._kf.update(np.array([[volts]]))
        v = self.voltage
        assert v is not None
        if self.low:
            self.low = v < cfg.low_v + cfg.hysteresis_v
        else:
            self.low = v < cfg.low_v
        self.critical = self.critical or v < cfg.critical_v  # latched: the floor is final


class Rangefinder:
    """The head's rangefinder from DISTANCE_SENSOR (one id), in cm.

    "Nothing in range" arrives as a distance beyond max_distance (SITL: 65535) and a sensor
    without a reading yet sends 0: both read as the sensor's max range, never as an obstacle
    at 0 cm, which would teach the Obstacle agent that open space is a wall.
    """

    def __init__(self, config: RangeConfig) -> None:
        self.config = config
        self.latest: Sample | None = None
        self.rejected = 0

    def on_distance_sensor(self, msg: Any) -> None:
        if msg.id != self.config.sensor_id:
            return
        max_cm = self.config.max_range_cm
        cm = float(msg.current_distance)
        hw_max = float(msg.max_distance) if msg.max_distance > 0 else max_cm
        if cm <= 0 or cm >= UINT16_MAX or cm > hw_max:
            cm = max_cm
        self.latest = Sample(msg.time_boot_ms / _MS_PER_S, min(cm, max_cm))


class LightSource(ABC):
    """Where light readings come from: the flight controller's Lua script, or an I²C sensor.

    A MAVLink-fed source updates from messages; a directly read source (e.g. an I²C lux
    sensor on the companion) overrides `latest` to read the sensor and stamp the sample
    with the vehicle time it is given.
    """

    def on_message(self, msg: Any) -> None:  # noqa: B027 - optional for non-MAVLink sources
        """Offer an incoming MAVLink message (ignored by sources that do not use MAVLink)."""

    @abstractmethod
    def latest(self, vehicle_time_s: float) -> Sample | None:
        """The most recent valid reading (counts 0..max), None if none yet."""


class NamedValueFloatLight(LightSource):
    """Light from NAMED_VALUE_FLOAT `name` (the Lua script's gcs:send_named_float)."""

    def __init__(self, config: LightConfig) -> None:
        self.config = config
        self._latest: Sample | None = None
        self.rejected = 0
        self.other_names = 0  # NAMED_VALUE_FLOATs of other names (other scripts): ignored

    def on_message(self, msg: Any) -> None:
        if msg.get_type() != "NAMED_VALUE_FLOAT":
            return
        name = msg.name
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        if name.rstrip("\x00") != self.config.name:
            self.other_names += 1
            return
        value = float(msg.value)
        if not math.isfinite(value) or not 0.0 <= value <= self.config.max_value:
            self.rejected += 1
            return
        self._latest = Sample(msg.time_boot_ms / _MS_PER_S, value)

    def latest(self, vehicle_time_s: float) -> Sample | None:
        return self._latest


def make_light_source(config: LightConfig) -> LightSource:
    """The light source named by `sensors.light.source`."""
    if config.source == "named_value_float":
        return NamedValueFloatLight(config)
    raise ValueError(f"sensors.light.source: expected 'named_value_float', got {config.source!r}")


class Sensors:
    """All the companion's sensors, fed from the link's messages in order."""

    def __init__(self, config: SensorsConfig, light: LightSource | None = None) -> None:
        self.battery = BatteryMonitor(config.battery)
        self.range = Rangefinder(config.range)
        self.light = light or make_light_source(config.light)
        self._dispatch = {
            "SYS_STATUS": self.battery.on_sys_status,
            "BATTERY_STATUS": self.battery.on_battery_status,
            "DISTANCE_SENSOR": self.range.on_distance_sensor,
            "NAMED_VALUE_FLOAT": self.light.on_message,
        }

    def on_message(self, msg: Any) -> None:
        handler = self._dispatch.get(msg.get_type())
        if handler is not None:
            handler(msg)

    def handler_for(self, mtype: str) -> Callable[[Any], None] | None:
        """What `on_message` calls for messages of type `mtype` (None: ignored), for a
        caller that routes by type itself."""
        return self._dispatch.get(mtype)
