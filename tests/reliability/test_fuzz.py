"""Fuzzing through a real socket, plus the two faults the fuzzer found, pinned one by one."""

from __future__ import annotations

import math
import os

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.cli.run import identity_of
from companion.config import load_config, with_overrides
from companion.link import open_link
from companion.sensors import Sensors
from companion.vehicle import Vehicle
from tests.reliability.fuzz import run_fuzz

# 100k frames take ~15 s on an idle core; HUMAQ_FUZZ_FRAMES lowers it on a crowded machine
FRAMES = int(os.environ.get("HUMAQ_FUZZ_FRAMES", "100000"))


def test_fuzzed_telemetry_never_crashes_hangs_or_reaches_learning() -> None:
    res = run_fuzz(FRAMES, seed=0)
    assert res.frames_fuzzed == FRAMES
    assert not res.hung and res.crashes == 0, res.invalid_values[:5]
    assert res.invalid_values == []
    assert res.updates > FRAMES // 2000  # learning went on throughout the garbage
    assert all(n > FRAMES // 10 for n in res.kinds.values()), res.kinds
    c = res.counters
    # the garbage was seen and counted by the layer that stops it
    assert c["bad_frames"] > 0 and c["foreign_ignored"] > 0 and c["unknown_ignored"] > 0
    assert c["light_rejected"] > 0 and c["battery_rejected"] > 0 and c["telemetry_rejected"] > 0
    assert c["light_other_names"] > 0  # unknown NAMED_VALUE_FLOAT names: ignored and counted


def _vehicle(tcp_peer) -> tuple[Vehicle, object]:
    peer = tcp_peer()
    cfg = with_overrides(load_config(), {"watchdog": {"stall_timeout_s": 0.0}})
    link = open_link(peer.url, identity_of(cfg))
    peer.wait_client()
    return Vehicle(link, cfg, Sensors(cfg.sensors)), peer


def _pump_until(vehicle: Vehicle, predicate, limit: int = 400) -> None:
    for _ in range(limit):
        vehicle.pump()
        if predicate():
            return


def test_one_crc_valid_frame_with_a_far_future_clock_does_not_freeze_vehicle_time(tcp_peer):
    vehicle, peer = _vehicle(tcp_peer)
    try:
        for t in (1000, 1050):
            peer.send(mavlink.MAVLink_system_time_message(0, t))
        peer.send(mavlink.MAVLink_system_time_message(0, 0xFFFFFFFF))  # garbage, CRC valid
        peer.send(mavlink.MAVLink_system_time_message(0, 1100))
        _pump_until(vehicle, lambda: vehicle.time_s == 1.1)
        assert vehicle.time_s == 1.1  # honest time goes on; the leap was dropped
        assert vehicle.telemetry_rejected == 1
        # a real leap (the link was out while the vehicle ran on) is taken once confirmed
        for t in range(60_000, 60_500, 50):
            peer.send(mavlink.MAVLink_system_time_message(0, t))
        _pump_until(vehicle, lambda: (vehicle.time_s or 0) >= 60.45)
        assert vehicle.time_s == 60.45
    finally:
        vehicle.link.close()


def test_a_garbage_first_clock_is_re_based_once_honest_time_agrees(tcp_peer):
    vehicle, peer = _vehicle(tcp_peer)
    try:
        peer.send(mavlink.MAVLink_system_time_message(0, 0xFFFFFFFF))  # the very first clock
        for t in range(1000, 1500, 50):
            peer.send(mavlink.MAVLink_system_time_message(0, t))
        _pump_until(vehicle, lambda: vehicle.time_s == 1.45)
        # five agreeing messages far behind move the clock back; it then runs on
        assert vehicle.clock_rebases == 1 and vehicle.time_s == 1.45
        assert vehicle.telemetry_rejected == 0  # nothing honest was dropped
    finally:
        vehicle.link.close()


def test_a_sleep_across_an_autopilot_reboot_ends_instead_of_hanging(tcp_peer):
    vehicle, peer = _vehicle(tcp_peer)
    try:
        for t in (100_000, 100_050):
            peer.send(mavlink.MAVLink_system_time_message(0, t))
        _pump_until(vehicle, lambda: vehicle.time_s == 100.05)
        for t in range(500, 3000, 50):  # rebooted: time_boot_ms starts again near 0
            peer.send(mavlink.MAVLink_system_time_message(0, t))
        vehicle.sleep(1.0)  # was 100.05 -> 101.05: would wait for a time that never comes
        assert vehicle.clock_rebases == 1
        assert vehicle.time_s == 0.7  # the fifth message of the new clock re-based it
        # a vehicle-time timeout after the reboot counts on the new clock
        assert not vehicle.wait_until(lambda: False, 1.0)
        assert 1.7 <= vehicle.time_s < 1.8
    finally:
        vehicle.link.close()


def test_non_finite_attitude_never_becomes_the_heading(tcp_peer):
    vehicle, peer = _vehicle(tcp_peer)
    try:
        peer.send(mavlink.MAVLink_attitude_message(1000, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
        peer.send(mavlink.MAVLink_attitude_message(1020, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0))
        peer.send(mavlink.MAVLink_attitude_message(1040, 0.0, 0.0, math.inf, 0.0, 0.0, 0.0))
        _pump_until(vehicle, lambda: vehicle.telemetry_rejected == 2)
        assert vehicle.heading_deg() == math.degrees(0.5)
    finally:
        vehicle.link.close()
