"""What a ground station sees of `humaq sitl` before it asks for anything: Rover 4.7's face.

Real Rover 4.7 SITL with default parameters, once its position estimate is ready: the
SYS_STATUS sensor bits below, these streams at 1 Hz (DISTANCE_SENSOR and RANGEFINDER with a
rangefinder), HOME_POSITION once, 4.7's parameter names, and MAVLink FTP that answers at once.
"""

from __future__ import annotations

import struct
from collections import Counter

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.sitl.helpers import recv

STREAMED = {
    "AHRS", "AHRS2", "ATTITUDE", "BATTERY_STATUS", "EKF_STATUS_REPORT", "GLOBAL_POSITION_INT",
    "GPS_RAW_INT", "HEARTBEAT", "LOCAL_POSITION_NED", "MEMINFO", "MISSION_CURRENT",
    "POWER_STATUS", "RAW_IMU", "RC_CHANNELS", "RC_CHANNELS_SCALED", "SCALED_IMU2",
    "SCALED_IMU3", "SCALED_PRESSURE", "SCALED_PRESSURE2", "SERVO_OUTPUT_RAW", "SIMSTATE",
    "SYSTEM_TIME", "SYS_STATUS", "VFR_HUD", "VIBRATION",
}  # fmt: skip
WITH_RANGEFINDER = {"DISTANCE_SENSOR", "RANGEFINDER"}
PRESENT, ENABLED, HEALTH = 0x1331DC2F, 0x1221802F, 0x1331812F  # measured on Rover 4.7 SITL
LASER = mav.MAV_SYS_STATUS_SENSOR_LASER_POSITION
COMING_UP = (  # not healthy until the position estimate is up
    mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_PREARM_CHECK
)
WINDOW_S = 4  # whole seconds of vehicle time counted, after the estimate is ready
FTP_OPEN_RO, FTP_NAK, FTP_FAIL_ERRNO, ENOENT = 4, 129, 2, 2


def _connect(server):
    conn = mavutil.mavlink_connection(server.url, source_system=255, source_component=190)
    conn.mav.robust_parsing = True
    return conn


def _stream_window(conn, start_s: float, seconds: int) -> tuple[Counter, list]:
    """Message counts over [start_s, start_s + seconds) of vehicle time (by the time_boot_ms
    of any message that has one), and every message seen before the window closed."""
    seen: list = []
    counts: Counter = Counter()
    now = 0.0
    while now < start_s + seconds:
        msg = recv(conn, list(STREAMED | WITH_RANGEFINDER | {"HOME_POSITION"}))
        seen.append(msg)
        now = max(now, getattr(msg, "time_boot_ms", 0) / 1000.0)
        if start_s <= now < start_s + seconds:
            counts[msg.get_type()] += 1
    return counts, seen


def test_default_streams_and_sensor_bits_before_any_request(sitl_server):
    server = sitl_server(mission="indoor", speedup=10.0, seed=1)
    conn = _connect(server)
    try:
        counts, seen = _stream_window(conn, start_s=3.0, seconds=WINDOW_S)
    finally:
        conn.close()
    assert set(counts) == STREAMED | WITH_RANGEFINDER
    for name, n in counts.items():
        assert WINDOW_S - 1 <= n <= WINDOW_S + 1, (name, n)  # 1 Hz on the vehicle clock
    assert [m.get_type() for m in seen].count("HOME_POSITION") == 1
    status = [m for m in seen if m.get_type() == "SYS_STATUS"]
    early, ready = status[0], status[-1]
    assert (
        ready.onboard_control_sensors_present,
        ready.onboard_control_sensors_enabled,
        ready.onboard_control_sensors_health,
    ) == (PRESENT | LASER, ENABLED | LASER, HEALTH)
    # before the estimate: GPS, AHRS and the pre-arm checks not healthy yet
    assert early.onboard_control_sensors_health == HEALTH & ~COMING_UP
    geofence = mav.MAV_SYS_STATUS_GEOFENCE  # present and healthy, not enabled: no "breach"
    assert ready.onboard_control_sensors_present & geofence
    assert ready.onboard_control_sensors_health & geofence
    assert not ready.onboard_control_sensors_enabled & geofence


def test_without_a_rangefinder_no_range_streams_and_no_laser_bit(sitl_server):
    server = sitl_server(extra_args=["--param", "RNGFND1_TYPE=0", "--param", "FENCE_ENABLE=1"])
    conn = _connect(server)
    try:
        counts, seen = _stream_window(conn, start_s=3.0, seconds=2)
    finally:
        conn.close()
    assert set(counts) == STREAMED
    ready = [m for m in seen if m.get_type() == "SYS_STATUS"][-1]
    assert ready.onboard_control_sensors_present == PRESENT
    assert ready.onboard_control_sensors_enabled == ENABLED | mav.MAV_SYS_STATUS_GEOFENCE
    assert ready.onboard_control_sensors_health == HEALTH


def test_47_parameter_names_and_ftp_refused_at_once(sitl_server):
    server = sitl_server()
    conn = _connect(server)
    try:
        recv(conn, "HEARTBEAT")
        name = b"@PARAM/param.pck?withdefaults=1"
        request = struct.pack("<HBBBBBxI", 7, 0, FTP_OPEN_RO, len(name), 0, 0, 0) + name
        conn.mav.file_transfer_protocol_send(0, 1, 1, list(request.ljust(251, b"\0")))
        answer = bytes(recv(conn, "FILE_TRANSFER_PROTOCOL").payload)
        seq, _session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", answer)
        assert (seq, opcode, req_opcode, size) == (8, FTP_NAK, FTP_OPEN_RO, 2)
        assert tuple(answer[12:14]) == (FTP_FAIL_ERRNO, ENOENT)
        conn.mav.param_request_list_send(1, 1)
        first = recv(conn, "PARAM_VALUE")
        names = {first.param_id}
        while len(names) < first.param_count:
            names.add(recv(conn, "PARAM_VALUE").param_id)
    finally:
        conn.close()
    assert {"MAV_SYSID", "MAV_GCS_SYSID", "MAV1_EXTRA1", "MAV1_EXT_STAT", "FENCE_ENABLE"} <= names
    assert not {"SYSID_THISMAV", "SYSID_MYGCS"} & names
    assert not any(n.startswith("SR0_") for n in names)


@pytest.mark.parametrize("group", ["EXTRA3", "RAW_SENS"])
def test_a_zero_mav1_rate_turns_its_group_off(sitl_server, group):
    server = sitl_server(extra_args=["--param", f"MAV1_{group}=0"])
    conn = _connect(server)
    try:
        counts, _ = _stream_window(conn, start_s=3.0, seconds=2)
    finally:
        conn.close()
    off = {"EXTRA3": {"AHRS", "VIBRATION", "BATTERY_STATUS"}, "RAW_SENS": {"RAW_IMU"}}[group]
    assert not off & set(counts) and "HEARTBEAT" in counts
