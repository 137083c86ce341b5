"""The head sweep on the in-process simulator: order, calibration, freshness, keep-alive."""

from __future__ import annotations

import math

from companion.head import Head, sector_angle_deg
from sitl.virtual import VirtualSitl
from tests.unit.test_vehicle import ready_vehicle, sent


def in_control(seed: int = 1):
    sim = VirtualSitl("indoor", seed=seed)
    v, rec = ready_vehicle(sim)
    v.preflight()
    v.take_control()
    return sim, v, rec, Head(v, v.config.head)


def test_sweeps_alternate_with_calibrated_pwm_and_fresh_samples():
    sim, _v, rec, head = in_control()
    n0 = len(sent(rec, "COMMAND_LONG"))
    s1 = head.sweep()
    s2 = head.sweep()
    servo = [m for m in sent(rec, "COMMAND_LONG")[n0:] if m.command == 183]
    pwms = [int(m.param2) for m in servo]
    cal = list(head.config.pwm_us)
    assert pwms == cal + cal[::-1]  # 0..7 then 7..0: the head never swings back idle
    assert all(int(m.param1) == 9 for m in servo)
    for s in (s1, s2):
        assert len(s.light) == len(s.range_cm) == 8
        assert all(0 <= x <= 1023 for x in s.light)
        assert all(0 < r <= 255 for r in s.range_cm)
    # freshness: every sample used was measured after the modelled slew + settle
    settle = head.config.settle_s
    prev_t = None
    for _sector, settled, lux, rng in head.last_samples:
        assert lux.time_s >= settled and rng.time_s >= settled
        if prev_t is not None:
            assert settled - prev_t >= 45.0 / head.config.slew_deg_s + settle - 1e-9
        prev_t = max(lux.time_s, rng.time_s)
    assert sim.truth().head_angle_deg == sector_angle_deg(0)


def test_default_sweep_is_at_most_1_5_s_and_keeps_the_setpoint_alive():
    _sim, v, rec, head = in_control()
    head.sweep()  # from an unknown position: the first one may be longer
    n0 = len(sent(rec, "SET_ATTITUDE_TARGET"))
    t0 = v.time_s
    sweep = head.sweep()
    duration = sweep.time_s - t0
    assert duration <= 1.5
    keepalive = len(sent(rec, "SET_ATTITUDE_TARGET")) - n0
    assert keepalive >= math.floor(duration * 2.0)  # >= 2 Hz throughout the sweep
    assert v.setpoint_timeouts == 0


def test_slew_model():
    _sim, _v, _rec, head = in_control()
    assert head.slew_time_s(0, 7) == 315.0 / head.config.slew_deg_s
    assert head.slew_time_s(None, 0) == head.slew_time_s(0, 7)  # unknown start: worst case
    assert head.slew_time_s(3, 4) == 45.0 / head.config.slew_deg_s


def test_brightest_sector_points_at_the_lamp():
    """The indoor lamp is at (4.5, 1.0) m; the rover starts at (0, 0) facing east (90 deg)."""
    sim, _v, _rec, head = in_control()
    sweep = head.sweep()
    truth = sim.truth()
    bearing = math.degrees(math.atan2(1.0 - truth.y, 4.5 - truth.x)) % 360.0
    relative = (bearing - sweep.heading_deg) % 360.0
    expected = round(relative / 45.0) % 8
    best = max(range(8), key=lambda k: sweep.light[k])
    assert min((best - expected) % 8, (expected - best) % 8) <= 1
