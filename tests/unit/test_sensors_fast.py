"""The sensor handlers' cheaper forms give exactly what the plain forms gave (same floats,
same objects, same counters): the plain forms are written out here as the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.common import inv_diagonal
from filterpy.kalman import KalmanFilter
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import LightConfig, RangeConfig, load_config
from companion.sensors import (
    _MS_PER_S,
    UINT16_MAX,
    BatteryMonitor,
    NamedValueFloatLight,
    Rangefinder,
    Sample,
)

AP = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def roundtrip(msg):
    """Encode and decode, so the handlers see exactly what a link delivers."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(AP)))


def plain_filter(first_v: float, cfg) -> KalmanFilter:
    """The battery filter as first written: numpy.linalg.inv, z reshaped by filterpy."""
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[first_v]])
    kf.F = np.eye(1)
    kf.H = np.eye(1)
    kf.P *= cfg.measurement_noise_v2
    kf.R *= cfg.measurement_noise_v2
    kf.Q *= cfg.process_noise_v2
    return kf


def test_diagonal_inverse_is_numpy_inverse_bit_for_bit_on_1x1():
    rng = np.random.default_rng(0)
    # the whole normal range, subnormals, and the magnitudes a voltage filter meets
    values = np.concatenate(
        [
            np.exp(rng.uniform(-700.0, 700.0, 20_000)),
            rng.uniform(1e-6, 1.0, 20_000),
            [5e-324, 2.2250738585072014e-308, 1.0, 0.01, 0.0100001, 1e308],
        ]
    )
    with np.errstate(over="ignore"):  # 1 / 5e-324 is inf, on both sides
        for s in values:
            S = np.array([[s]])
            assert inv_diagonal(S)[0, 0] == np.linalg.inv(S)[0, 0]


def test_battery_filter_equals_plain_filterpy_bit_for_bit():
    cfg = load_config().sensors.battery
    mon = BatteryMonitor(cfg)
    rng = np.random.default_rng(1)
    # a discharge with noise, sag, out-of-range readings and NaN (counted, never filtered)
    readings = list(np.linspace(8.4, 6.0, 3000) + rng.normal(0.0, 0.15, 3000))
    readings[100:100] = [math.nan, math.inf, -1.0, 100.0, cfg.min_valid_v, cfg.max_valid_v]
    ref: KalmanFilter | None = None
    low = critical = False
    rejected = 0
    for volts in readings:
        volts = float(volts)
        mon.add_voltage(volts)
        if not math.isfinite(volts) or not cfg.min_valid_v <= volts <= cfg.max_valid_v:
            rejected += 1
        elif ref is None:
            ref = plain_filter(volts, cfg)
        else:
            ref.predict()
            ref.update(np.array([[volts]]))
        if ref is not None:
            v = float(ref.x[0, 0])
            low = v < cfg.low_v + cfg.hysteresis_v if low else v < cfg.low_v
            critical = critical or v < cfg.critical_v
            assert mon.voltage == v  # exactly, not approximately
            assert mon._kf.P[0, 0] == ref.P[0, 0]
        assert (mon.low, mon.critical, mon.rejected) == (low, critical, rejected)
    assert mon.low and mon.critical  # the run went through both thresholds


def test_sample_is_immutable_and_reads_as_before():
    s = Sample(1.25, 42.0)
    assert (s.time_s, s.value) == (1.25, 42.0)
    assert s == Sample(1.25, 42.0) and hash(s) == hash(Sample(1.25, 42.0))
    assert repr(s) == "Sample(time_s=1.25, value=42.0)"
    with pytest.raises(AttributeError):
        s.value = 0.0  # type: ignore[misc]


def plain_range(config: RangeConfig, msg) -> tuple[float, float] | None:
    """Rangefinder.on_distance_sensor as first written: (time_s, value), None if ignored."""
    if msg.id != config.sensor_id:
        return None
    max_cm = config.max_range_cm
    cm = float(msg.current_distance)
    hw_max = float(msg.max_distance) if msg.max_distance > 0 else max_cm
    if cm <= 0 or cm >= UINT16_MAX or cm > hw_max:
        cm = max_cm
    return msg.time_boot_ms / _MS_PER_S, min(cm, max_cm)


@pytest.mark.parametrize("max_range_cm", [255.0, 255, 0.5, 70000.0])
def test_rangefinder_equals_the_plain_form(max_range_cm):
    config = RangeConfig(sensor_id=0, max_range_cm=max_range_cm)
    rf = Rangefinder(config)
    for sensor_id in (0, 1):
        for hw_max in (0, 1, 254, 255, 256, 700, UINT16_MAX):
            for cm in (0, 1, 42, 254, 255, 256, 700, UINT16_MAX - 1, UINT16_MAX):
                msg = roundtrip(AP.distance_sensor_encode(1234, 3, hw_max, cm, 1, sensor_id, 0, 0))
                before = rf.latest
                rf.on_distance_sensor(msg)
                want = plain_range(config, msg)
                if want is None:
                    assert rf.latest is before
                else:
                    got = rf.latest
                    assert (got.time_s, got.value) == want
                    assert type(got.value) is type(want[1])  # the very object min() picked


def plain_light(config: LightConfig, msg, counts: dict[str, int]) -> tuple[float, float] | None:
    """NamedValueFloatLight.on_message as first written: the new sample, None if none."""
    if msg.get_type() != "NAMED_VALUE_FLOAT":
        return None
    name = msg.name
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    if name.rstrip("\x00") != config.name:
        counts["other_names"] += 1
        return None
    value = float(msg.value)
    if not math.isfinite(value) or not 0.0 <= value <= config.max_value:
        counts["rejected"] += 1
        return None
    return msg.time_boot_ms / _MS_PER_S, value


class _FakeNamed:
    """A NAMED_VALUE_FLOAT as a decoder might hand it over (name as bytes, or NUL-padded)."""

    def __init__(self, name: str | bytes, value: float, time_boot_ms: int) -> None:
        self.name, self.value, self.time_boot_ms = name, value, time_boot_ms

    def get_type(self) -> str:
        return "NAMED_VALUE_FLOAT"


@pytest.mark.parametrize("our_name", ["LIGHT", "L", "LIGHT\x00", ""])
def test_light_equals_the_plain_form(our_name):
    base = load_config().sensors.light
    config = base.replace(name=our_name)
    light = NamedValueFloatLight(config)
    counts = {"other_names": 0, "rejected": 0}
    names: list[str | bytes] = ["LIGHT", "LIGHT\x00\x00", b"LIGHT", b"LIGHT\x00", "L", "LIGHTS"]
    names += ["", "\x00", "OTHER", b"\xffLIGHT", "LIGHT\x00"]
    values = [0.0, 1.5, config.max_value, config.max_value + 1, -0.5, math.nan, math.inf]
    msgs = [roundtrip(AP.named_value_float_encode(500, b"LIGHT", 7.0))]
    msgs += [_FakeNamed(n, v, 1000 + i) for i, n in enumerate(names) for v in values]
    msgs.append(roundtrip(AP.named_value_int_encode(600, b"LIGHT", 3)))  # another type
    for msg in msgs:
        before = light.latest(0.0)
        light.on_message(msg)
        want = plain_light(config, msg, counts)
        got = light.latest(0.0)
        if want is None:
            assert got is before
        else:
            assert (got.time_s, got.value) == want
        assert (light.other_names, light.rejected) == (counts["other_names"], counts["rejected"])
