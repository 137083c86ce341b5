"""The simulator over a real TCP socket with pymavlink: every MAVLink item of issue 2.

Each test acts like a client would and waits for the observable effect (ArduPilot autotest
style). Rates are counted on the vehicle clock (time_boot_ms), never the wall clock.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.sitl.helpers import (
    arm,
    collect,
    command,
    count_between_heartbeats,
    hello,
    recv,
    set_interval,
    set_mode,
    statustext,
    yaw_speed,
)

GUIDED, HOLD, MANUAL = 15, 4, 0


def guided_armed(served, client, **serve_kw):
    """A served simulator with its EKF ready at once, and a client that has it armed in GUIDED."""
    s = served(overrides={"sim": {"ekf_warmup_s": 0.0}}, **serve_kw)
    c = client(s.port)
    hello(c)
    set_mode(c, GUIDED)
    arm(c)
    return s, c


def test_heartbeat_identity_and_base_mode_flags(served, client):
    s = served()
    c = client(s.port)
    hb = recv(c, "HEARTBEAT")
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_GROUND_ROVER, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.custom_mode == MANUAL
    assert (
        hb.base_mode
        == mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    )
    hello(c)
    assert set_mode(c, GUIDED).result == mav.MAV_RESULT_ACCEPTED
    assert arm(c).result == mav.MAV_RESULT_ACCEPTED
    hb = recv(c, "HEARTBEAT", lambda m: m.custom_mode == GUIDED and m.base_mode & 128)
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_GUIDED_ENABLED
    assert hb.base_mode == flags | mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.mavlink_version == 3


def test_heartbeat_is_1hz_and_default_streams_are_1hz(served, client):
    s = served()
    c = client(s.port)
    beats = collect(c, "HEARTBEAT", 5.0)
    assert 4 <= len(beats) <= 6
    c2 = client(s.port)
    for mtype in ("SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "DISTANCE_SENSOR"):
        got = collect(c2, mtype, 3.0)
        assert 2 <= len(got) <= 4, (mtype, len(got))


def test_set_message_interval_is_per_link(served, client):
    s = served()
    a, b = client(s.port), client(s.port)
    assert set_interval(a, mav.MAVLINK_MSG_ID_ATTITUDE, 20.0).result == mav.MAV_RESULT_ACCEPTED
    fast = collect(a, "ATTITUDE", 2.0)
    slow = collect(b, "ATTITUDE", 2.0)
    assert 36 <= len(fast) <= 44
    assert 1 <= len(slow) <= 3
    # -1 stops the stream on that link only
    assert set_interval(a, mav.MAVLINK_MSG_ID_ATTITUDE, 0).result == mav.MAV_RESULT_ACCEPTED
    recv(a, "HEARTBEAT")  # anything already on the wire has arrived
    assert collect(a, "ATTITUDE", 2.0) == []
    assert len(collect(b, "ATTITUDE", 2.0)) >= 1


def test_named_value_float_cannot_be_requested_and_flows_only_to_active_links(served, client):
    s = served()
    quiet, talker = client(s.port), client(s.port)
    ack = set_interval(talker, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 50.0)
    assert ack.result == mav.MAV_RESULT_DENIED
    light = collect(talker, "NAMED_VALUE_FLOAT", 2.0)
    assert 36 <= len(light) <= 44  # the script's 20 Hz, not the requested 50 Hz
    assert all(m.name == "LIGHT" and 0 <= m.value <= 1023 for m in light)
    assert collect(quiet, "NAMED_VALUE_FLOAT", 1.0) == []  # never sent anything


def test_request_message_and_request_data_stream(served, client):
    s = served()
    c = client(s.port)
    ack = command(c, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ver = recv(c, "AUTOPILOT_VERSION")
    assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert ver.flight_sw_version >> 24 == 4
    ack = command(c, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
    assert ack.result == mav.MAV_RESULT_FAILED
    c.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 10, 1)
    att = collect(c, "ATTITUDE", 2.0)
    assert 17 <= len(att) <= 23
    c.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 0)
    recv(c, "HEARTBEAT")  # heartbeats are not a stream group: they go on
    assert count_between_heartbeats(c, "VFR_HUD", 3) == 0


def test_several_clients_at_once_each_get_heartbeats(served, client):
    s = served()
    conns = [client(s.port) for _ in range(4)]
    for c in conns:
        assert recv(c, "HEARTBEAT").type == mav.MAV_TYPE_GROUND_ROVER


def test_do_set_mode_results(served, client):
    s = served()
    c = client(s.port)
    assert recv(c, "HEARTBEAT").system_status == mav.MAV_STATE_ACTIVE  # Rover: ACTIVE unless...
    assert set_mode(c, HOLD).result == mav.MAV_RESULT_ACCEPTED
    hb = recv(c, "HEARTBEAT", lambda m: m.custom_mode == HOLD)
    assert hb.system_status == mav.MAV_STATE_STANDBY  # ... in HOLD
    assert set_mode(c, 99).result == mav.MAV_RESULT_FAILED  # no such Rover mode
    ack = command(c, mav.MAV_CMD_DO_SET_MODE, 0, GUIDED)  # no CUSTOM_MODE_ENABLED flag
    assert ack.result == mav.MAV_RESULT_DENIED
    c.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)  # no ACK for SET_MODE
    recv(c, "HEARTBEAT", lambda m: m.custom_mode == GUIDED)


def test_position_modes_fail_until_the_ekf_is_ready(served, client):
    s = served(overrides={"sim": {"ekf_warmup_s": 30.0}}, speedup=1.0)
    c = client(s.port)
    hello(c)
    assert set_mode(c, 11).result == mav.MAV_RESULT_FAILED  # RTL needs a position
    assert set_mode(c, GUIDED).result == mav.MAV_RESULT_ACCEPTED  # GUIDED does not
    assert arm(c).result == mav.MAV_RESULT_ACCEPTED
    ekf = recv(c, "EKF_STATUS_REPORT")
    assert not ekf.flags & mav.EKF_POS_HORIZ_ABS
    gpi = recv(c, "GLOBAL_POSITION_INT")
    assert (gpi.lat, gpi.lon) == (0, 0)


def test_ekf_warmup_then_position(served, client):
    s = served(overrides={"sim": {"ekf_warmup_s": 2.0}})
    c = client(s.port)
    hello(c)
    statustext(c, "origin set")
    ekf = recv(c, "EKF_STATUS_REPORT", lambda m: m.flags & mav.EKF_POS_HORIZ_ABS)
    assert ekf.flags & mav.EKF_ATTITUDE
    gpi = recv(c, "GLOBAL_POSITION_INT", lambda m: m.lat != 0)
    assert abs(gpi.lat * 1e-7 - (-35.363262)) < 1e-3
    assert recv(c, "LOCAL_POSITION_NED").z == 0.0


def test_arming_prearm_failure_text(served, client):
    s = served(overrides={"arming": {"prearm_failure": "Hardware safety switch"}})
    c = client(s.port)
    hello(c)
    assert arm(c).result == mav.MAV_RESULT_FAILED
    text = statustext(c, "PreArm:")
    assert text.text == "PreArm: Hardware safety switch"
    assert text.severity == mav.MAV_SEVERITY_CRITICAL
    assert not s.sim.autopilot.armed
    forced = command(c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert forced.result == mav.MAV_RESULT_ACCEPTED
    assert arm(c, False).result == mav.MAV_RESULT_ACCEPTED


def test_arming_voltage_check(served, client):
    s = served(params={"BATT_ARM_VOLT": 9.0})
    c = client(s.port)
    hello(c)
    assert arm(c).result == mav.MAV_RESULT_FAILED
    assert "below minimum arming voltage" in statustext(c, "PreArm").text


def test_do_set_servo_head_and_function_rule(served, client):
    s = served()
    c = client(s.port)
    hello(c)
    assert command(c, mav.MAV_CMD_DO_SET_SERVO, 9, 1375).result == mav.MAV_RESULT_ACCEPTED
    raw = recv(c, "SERVO_OUTPUT_RAW", lambda m: m.servo9_raw == 1375)
    assert raw.servo10_raw == 0  # never commanded
    assert recv(c, "SERVO_OUTPUT_RAW", lambda m: m.servo9_raw == 1375)
    # the head really turned: 1375 us = sector 3 = 135 deg
    assert abs(s.sim.head.target_deg - 135.0) < 1e-6
    assert command(c, mav.MAV_CMD_DO_SET_SERVO, 9, 2400).result == mav.MAV_RESULT_ACCEPTED
    recv(c, "SERVO_OUTPUT_RAW", lambda m: m.servo9_raw == 2400)  # PWM is not clamped
    ack = command(c, mav.MAV_CMD_DO_SET_SERVO, 1, 1500)  # SERVO1 drives the left wheels
    assert ack.result == mav.MAV_RESULT_FAILED
    assert statustext(c, "ServoRelayEvent").text == "ServoRelayEvent: Channel 1 is already in use"


def test_servo_function_changed_by_param_set_blocks_the_head(served, client):
    s = served()
    c = client(s.port)
    hello(c)
    c.mav.param_set_send(1, 1, b"SERVO9_FUNCTION", 1.0, mav.MAV_PARAM_TYPE_INT32)
    recv(c, "PARAM_VALUE", lambda m: m.param_id == "SERVO9_FUNCTION" and m.param_value == 1)
    assert command(c, mav.MAV_CMD_DO_SET_SERVO, 9, 1250).result == mav.MAV_RESULT_ACCEPTED
    c.mav.param_set_send(1, 1, b"SERVO9_FUNCTION", 33.0, mav.MAV_PARAM_TYPE_INT32)  # a motor
    recv(c, "PARAM_VALUE", lambda m: m.param_id == "SERVO9_FUNCTION" and m.param_value == 33)
    assert command(c, mav.MAV_CMD_DO_SET_SERVO, 9, 1250).result == mav.MAV_RESULT_FAILED


def test_unsupported_commands(served, client):
    s = served()
    c = client(s.port)
    for use_int in (False, True):
        ack = command(c, mav.MAV_CMD_NAV_SET_YAW_SPEED, 90, 0.5, 0, use_int=use_int)
        assert ack.result == mav.MAV_RESULT_UNSUPPORTED  # compiled out of Rover 4.6+
        ack = command(c, 31999, use_int=use_int)
        assert ack.result == mav.MAV_RESULT_UNSUPPORTED


def test_commands_for_another_system_are_not_answered(served, client):
    s = served()
    c = client(s.port)
    c.mav.command_long_send(7, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, HOLD, 0, 0, 0, 0, 0)
    c.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    ack = recv(c, "COMMAND_ACK")
    assert ack.command == mav.MAV_CMD_REQUEST_MESSAGE  # the first one was not for us
    assert s.sim.autopilot.mode == MANUAL


def test_set_attitude_target_ignored_outside_guided_and_drives_in_guided(served, client):
    s = served(overrides={"sim": {"ekf_warmup_s": 0.0}})
    c = client(s.port)
    hello(c)
    arm(c)
    yaw_speed(c, 0.0, 0.5)
    recv(c, "HEARTBEAT")
    recv(c, "HEARTBEAT")
    assert s.sim.truth().odometer_m == 0.0  # MANUAL: silently ignored, no ACK
    set_mode(c, GUIDED)
    set_interval(c, mav.MAVLINK_MSG_ID_VFR_HUD, 10.0)
    start = s.sim.truth()
    for _ in range(20):  # 2 s of vehicle time
        yaw_speed(c, 0.0, 0.5)  # heading north at 0.5 x WP_SPEED (2.0) = 1 m/s
        hud = recv(c, "VFR_HUD")
    assert 0.5 < hud.groundspeed <= 1.0  # 1 m/s less the indoor floor's traction loss
    t = s.sim.truth()
    assert t.x > start.x + 0.3
    assert min(t.heading_deg, 360.0 - t.heading_deg) < 5.0


def test_turn_in_place_to_quaternion_heading(served, client):
    s, c = guided_armed(served, client)
    set_interval(c, mav.MAVLINK_MSG_ID_VFR_HUD, 10)
    x0, y0 = s.sim.body.x, s.sim.body.y
    for _ in range(40):
        yaw_speed(c, 225.0, 0.0)
        hud = recv(c, "VFR_HUD")
        if abs(hud.heading - 225) <= 2:
            break
    assert abs(hud.heading - 225) <= 2
    assert (s.sim.body.x, s.sim.body.y) == (x0, y0)  # skid steer: turned without moving


def test_guided_setpoint_timeout(served, client):
    _, c = guided_armed(served, client)
    yaw_speed(c, 90.0, 0.2)
    recv(c, "VFR_HUD", lambda m: m.groundspeed > 0.1)
    text = statustext(c, "target not received")
    assert text.text == "target not received last 3secs, stopping"
    assert text.severity == mav.MAV_SEVERITY_WARNING
    recv(c, "VFR_HUD", lambda m: m.groundspeed == 0.0)
    hb = recv(c, "HEARTBEAT")
    assert hb.custom_mode == GUIDED  # stays in GUIDED


def test_set_position_target_local_ned_velocity_yaw_and_reverse(served, client):
    s, c = guided_armed(served, client)
    set_interval(c, mav.MAVLINK_MSG_ID_ATTITUDE, 10.0)
    body = s.sim.body
    body.heading = 0.0  # face north, so reversing moves south (x decreases)
    x0 = body.x
    for _ in range(15):  # 1.5 s of vehicle time at 0.5 m/s: short of the wall 1 m behind
        c.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 2535, 0, 0, 0, -0.5, 0, 0, 0, 0, 0, 0.0, 0
        )
        recv(c, "ATTITUDE")
    t = s.sim.truth()
    assert t.speed_mps < -0.3 and t.x < x0 - 0.2
    assert min(t.heading_deg, 360.0 - t.heading_deg) < 5.0  # the nose still points north


def test_params_read_list_set(served, client):
    s = served()
    c = client(s.port)
    c.mav.param_request_read_send(1, 1, b"WP_SPEED", -1)
    pv = recv(c, "PARAM_VALUE", lambda m: m.param_id == "WP_SPEED")
    assert pv.param_value == 2.0 and pv.param_type == mav.MAV_PARAM_TYPE_REAL32
    c.mav.param_request_read_send(1, 1, b"", pv.param_index)
    assert recv(c, "PARAM_VALUE", lambda m: m.param_index == pv.param_index).param_id == "WP_SPEED"
    for name, value in (("RNGFND1_MIN", 0.03), ("RNGFND1_MAX", 2.55), ("SERVO9_FUNCTION", 0)):
        c.mav.param_request_read_send(1, 1, name.encode(), -1)
        got = recv(c, "PARAM_VALUE", lambda m, n=name: m.param_id == n)
        assert abs(got.param_value - value) < 1e-6
    c.mav.param_request_list_send(1, 1)
    names = set()
    count = None
    while count is None or len(names) < count:
        m = recv(c, "PARAM_VALUE")
        count = m.param_count
        names.add(m.param_id)
    assert {"MAV_GCS_SYSID", "MAV1_EXTRA3", "FS_ACTION", "BATT_LOW_VOLT", "SERVO9_MIN"} <= names
    assert "RNGFND1_MAX_CM" not in names  # 4.5's name; 4.6+ serves metres


def test_gcs_on_second_link_sets_params_and_mode(served, client):
    s = served()
    companion = client(s.port)
    gcs = client(s.port, sysid=255, compid=190)
    hello(companion)
    gcs.mav.param_set_send(1, 1, b"WP_SPEED", 4.0, mav.MAV_PARAM_TYPE_REAL32)
    for conn in (gcs, companion):  # the change is announced on every link
        recv(conn, "PARAM_VALUE", lambda m: m.param_id == "WP_SPEED" and m.param_value == 4.0)
    assert set_mode(gcs, HOLD).result == mav.MAV_RESULT_ACCEPTED
    recv(companion, "HEARTBEAT", lambda m: m.custom_mode == HOLD)
    gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32)
    gcs.mav.param_request_read_send(1, 1, b"WP_SPEED", -1)
    assert recv(gcs, "PARAM_VALUE").param_id == "WP_SPEED"  # nothing for the unknown name


def test_wp_speed_scales_thrust(served, client):
    s, c = guided_armed(served, client, params={"WP_SPEED": 1.0})
    for _ in range(10):
        yaw_speed(c, s.sim.body.heading_deg, 0.5)
        recv(c, "ATTITUDE")
    assert abs(s.sim.autopilot.speed_demand - 0.5) < 1e-6  # 0.5 x WP_SPEED 1.0


def test_distance_sensor_fields_and_no_echo(served, client):
    s = served()
    c = client(s.port)
    ds = recv(c, "DISTANCE_SENSOR")
    assert (ds.min_distance, ds.max_distance) == (3, 255)
    assert (ds.type, ds.id, ds.orientation) == (mav.MAV_DISTANCE_SENSOR_ULTRASOUND, 0, 0)
    # the indoor start faces east with nothing within 2.55 m: no echo
    assert ds.current_distance == 65535
    assert recv(c, "RANGEFINDER").distance > 2.55
    s.sim.body.heading = 0.0  # face north: the box at 2.2 m is out of the cone, arena wall 7 m
    s.sim.head.command_pwm(1000 + 125 * 2)  # head to sector 2: 90 deg right = east
    s.sim.body.y = 1.5  # 1.5 m from the east arena wall at y = 3
    ds = recv(c, "DISTANCE_SENSOR", lambda m: m.current_distance < 255)
    assert 140 <= ds.current_distance <= 160
    assert ds.orientation == 0  # RNGFND1_ORIENT is fixed: the autopilot doesn't know the head


def test_battery_messages(served, client):
    s = served()
    c = client(s.port)
    ss = recv(c, "SYS_STATUS")
    assert 8000 < ss.voltage_battery <= 8400
    assert ss.current_battery > 0 and 0 < ss.battery_remaining <= 100
    bs = recv(c, "BATTERY_STATUS")
    assert abs(bs.voltages[0] - ss.voltage_battery) < 50
    assert bs.voltages[1] == 65535 and bs.battery_remaining == ss.battery_remaining


def test_system_time_and_attitude(served, client):
    s = served()
    c = client(s.port)
    st = recv(c, "SYSTEM_TIME")
    assert st.time_unix_usec > 1_700_000_000 * 10**6
    att = recv(c, "ATTITUDE")
    assert abs(att.yaw - 1.5708) < 0.1  # the indoor start faces east


def test_garbage_bytes_are_counted_and_the_link_survives(served, client):
    s = served()
    c = client(s.port)
    recv(c, "HEARTBEAT")
    good = mav.MAVLink_command_long_message(
        1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, HOLD, 0, 0, 0, 0, 0
    )
    packet = bytearray(good.pack(mav.MAVLink(None, 1, 191)))
    packet[-1] ^= 0xFF  # bad CRC
    c.write(b"\x00\x01garbage\xfe\x02" + bytes(packet))
    assert set_mode(c, HOLD).result == mav.MAV_RESULT_ACCEPTED
    assert s.sim.links[0].bad_packets >= 1


def test_timesync_is_answered(served, client):
    s = served()
    c = client(s.port)
    c.mav.timesync_send(0, 123456789)
    ts = recv(c, "TIMESYNC", lambda m: m.ts1 == 123456789)
    assert ts.tc1 > 0  # the vehicle's clock in ns


def test_host_stall_is_not_made_up_in_one_silent_burst(served, client):
    """A 1 s freeze of the simulator's host (here: one physics tick that takes 1 s) leaves
    5 s of vehicle time due at 5x. As in ArduPilot SITL, at most sim.max_catchup_wall_s of it
    is made up, the rest is dropped, and the catch-up serves the socket as it goes: a client
    that keeps its setpoint alive on the vehicle clock never sees GUIDED's 3 s timeout."""
    s, c = guided_armed(served, client, speedup=5.0)
    set_interval(c, mav.MAVLINK_MSG_ID_ATTITUDE, 20)
    tick = s.sim.step
    stall = {"at_s": s.sim.time_s + 2.0, "done": False}

    def step_with_one_stall() -> None:
        if not stall["done"] and s.sim.time_s >= stall["at_s"]:
            stall["done"] = True
            time.sleep(1.0)
        tick()

    s.sim.step = step_with_one_stall  # type: ignore[method-assign]
    yaw_speed(c, 90.0, 0.0)
    sent_ms = start_ms = recv(c, "ATTITUDE").time_boot_ms
    texts = []
    while True:
        msg = recv(c, ["ATTITUDE", "STATUSTEXT"])
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
            continue
        if msg.time_boot_ms - sent_ms >= 250:  # the companion's 4 Hz keep-alive
            yaw_speed(c, 90.0, 0.0)
            sent_ms = msg.time_boot_ms
        if msg.time_boot_ms - start_ms >= 8000:
            break
    assert stall["done"]
    assert not [t for t in texts if "target not received" in t], texts
    max_lag = s.sim.cfg.sim.max_catchup_wall_s * 5.0
    assert s.server.stats.dropped_s >= 5.0 - max_lag - 0.5  # most of the stall was let go
