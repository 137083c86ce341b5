"""Sensor intake: sentinels, Kalman smoothing, hysteresis, 'nothing seen' ranges, bad values."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import load_config, with_overrides
from companion.sensors import UINT16_MAX, Sensors

AP = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def roundtrip(msg):
    """Encode and decode, so the sensors see exactly what a link delivers."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(AP)))


def sys_status(mv: int):
    return roundtrip(AP.sys_status_encode(0, 0, 0, 500, mv, -1, -1, 0, 0, 0, 0, 0, 0))


def battery_status(cells: list[int], battery_id: int = 0):
    volts = (cells + [UINT16_MAX] * 10)[:10]
    return roundtrip(AP.battery_status_encode(battery_id, 0, 0, 2500, volts, -1, -1, -1, -1))


def distance(cm: int, t_ms: int = 1000, sensor_id: int = 0):
    return roundtrip(AP.distance_sensor_encode(t_ms, 3, 255, cm, 1, sensor_id, 0, 0))


def light(value: float, name: bytes = b"LIGHT", t_ms: int = 1000):
    return roundtrip(AP.named_value_float_encode(t_ms, name, value))


def make() -> Sensors:
    return Sensors(load_config().sensors)


def test_battery_sentinels_are_unknown_not_zero():
    s = make()
    s.on_message(sys_status(UINT16_MAX))
    assert s.battery.voltage is None
    s.on_message(sys_status(8200))
    assert math.isclose(s.battery.voltage, 8.2)


def test_battery_kalman_filter_smooths_noise():
    s = make()
    rng = np.random.default_rng(0)
    readings = 8.0 + rng.normal(0.0, 0.1, 400)
    for v in readings:
        s.battery.add_voltage(float(v))
    assert abs(s.battery.voltage - 8.0) < 0.03
    assert abs(s.battery.voltage - 8.0) < np.std(readings)


def test_hunger_hysteresis_and_latched_critical_floor():
    # low 7.4 V, hysteresis 0.1 V, critical 7.0 V; a fast filter so each level settles
    fast = {"sensors": {"battery": {"measurement_noise_v2": 1e-6, "process_noise_v2": 1e-2}}}
    b = Sensors(with_overrides(load_config(), fast).sensors).battery

    def settle(v: float) -> None:
        for _ in range(50):
            b.add_voltage(v)

    settle(7.6)
    assert not b.low
    settle(7.35)
    assert b.low
    settle(7.45)  # above the threshold, inside the hysteresis band: still low
    assert b.low
    settle(7.6)
    assert not b.low
    settle(6.9)
    assert b.critical and b.low
    settle(8.0)
    assert b.critical  # the floor is final for the run


def test_battery_status_preferred_in_auto_and_cells_summed():
    s = make()
    s.on_message(battery_status([8100]))
    assert math.isclose(s.battery.voltage, 8.1)
    s.on_message(sys_status(5000))  # ignored once BATTERY_STATUS is seen
    assert math.isclose(s.battery.voltage, 8.1)
    s2 = make()
    s2.on_message(battery_status([4000, 4100]))
    assert math.isclose(s2.battery.voltage, 8.1)
    s2.on_message(battery_status([1000], battery_id=1))  # another battery
    assert math.isclose(s2.battery.voltage, 8.1)


def test_out_of_range_voltage_rejected():
    s = make()
    s.battery.add_voltage(float("nan"))
    s.battery.add_voltage(1e6)
    assert s.battery.voltage is None and s.battery.rejected == 2


def test_range_nothing_seen_is_max_range_never_zero():
    s = make()
    s.on_message(distance(0))
    assert s.range.latest.value == 255.0
    s.on_message(distance(65535, t_ms=1100))
    assert s.range.latest.value == 255.0
    s.on_message(distance(300, t_ms=1150))  # beyond max_distance 255
    assert s.range.latest.value == 255.0
    s.on_message(distance(42, t_ms=1200))
    assert s.range.latest.value == 42.0 and s.range.latest.time_s == 1.2
    s.on_message(distance(10, sensor_id=11))  # a proximity sector, not our sensor
    assert s.range.latest.value == 42.0


def test_light_by_name_with_invalid_values_rejected():
    s = make()
    s.on_message(light(500.0, b"OTHER"))
    assert s.light.latest(0.0) is None and s.light.other_names == 1
    for bad in (float("nan"), float("inf"), -1.0, 5000.0):
        s.on_message(light(bad))
    assert s.light.latest(0.0) is None and s.light.rejected == 4
    s.on_message(light(612.0, t_ms=2500))
    sample = s.light.latest(0.0)
    assert (sample.value, sample.time_s) == (612.0, 2.5)
