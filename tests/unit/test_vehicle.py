"""The Rover facade against the in-process simulator (real MAVLink bytes, virtual clock) and,
for the connect diagnostics, against scripted TCP peers on 127.0.0.1."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import load_config, with_overrides
from companion.link import VirtualLink, open_link
from companion.sensors import Sensors
from companion.vehicle import (
    GUIDED,
    HOLD,
    CommandFailed,
    ConnectError,
    ControlLost,
    PreflightError,
    Vehicle,
    WatchdogStall,
    heading_error_deg,
)
from sitl.virtual import VirtualSitl

# wall-clock bound on waiting for a scripted peer's reader thread (never reached normally)
PEER_CATCH_UP_S = 5.0

FAST = {"watchdog": {"stall_timeout_s": 0.0}, "link": {"connect_timeout_s": 2.0}}


class Recorder:
    def __init__(self) -> None:
        self.out: list = []
        self._parser = mavlink.MAVLink(None)

    def write_packet(self, data: bytes) -> None:
        msg = self._parser.decode(bytearray(data))
        self.out.append(msg)


def make_vehicle(sim: VirtualSitl, overrides: dict | None = None) -> tuple[Vehicle, Recorder]:
    cfg = with_overrides(load_config(), {**FAST, **(overrides or {})})
    rec = Recorder()
    link = VirtualLink(sim.connect(), recorder=rec)
    return Vehicle(link, cfg, Sensors(cfg.sensors)), rec


def ready_vehicle(sim: VirtualSitl, overrides: dict | None = None) -> tuple[Vehicle, Recorder]:
    v, rec = make_vehicle(sim, overrides)
    v.connect()
    assert v.request_streams() == []
    v.wait_ready()
    return v, rec


def sent(rec: Recorder, mtype: str) -> list:
    return [m for m in rec.out if m.get_type() == mtype and m.get_srcComponent() == 191]


def test_take_control_keepalive_and_hold():
    sim = VirtualSitl("indoor", seed=1)
    v, rec = ready_vehicle(sim)
    found = v.preflight()
    assert found["SERVO9_FUNCTION"] == 0 and found["WP_SPEED"] == v.wp_speed_m_s
    v.take_control()
    assert v.mode == GUIDED and v.armed and v.in_control
    target = (v.heading_deg() + 90.0) % 360.0
    v.set_target(target, 0.5)
    n0 = len(sent(rec, "SET_ATTITUDE_TARGET"))
    t0 = v.time_s
    v.sleep(10.0)  # the keep-alive re-sends the absolute target; GUIDED never times out
    sps = sent(rec, "SET_ATTITUDE_TARGET")[n0:]
    rate = len(sps) / (v.time_s - t0)
    assert 2.0 <= rate <= 5.0
    last = sps[-1]
    assert last.type_mask == 7
    assert math.isclose(math.degrees(2 * math.atan2(last.q[3], last.q[0])) % 360, target,
                        abs_tol=1e-3)  # fmt: skip
    assert math.isclose(last.thrust, 0.5 / v.wp_speed_m_s, rel_tol=1e-6)
    assert v.setpoint_timeouts == 0
    assert abs(heading_error_deg(target, v.heading_deg())) < 15.0  # it really turned
    v.finish()
    assert v.mode == HOLD and not v.in_control


def test_position_target_alternative_uses_velocity_and_yaw():
    sim = VirtualSitl("indoor", seed=1)
    v, rec = ready_vehicle(sim, {"steering": {"method": "position"}})
    v.preflight()
    v.take_control()
    v.set_target(45.0, 0.3)
    (msg,) = sent(rec, "SET_POSITION_TARGET_LOCAL_NED")[-1:]
    assert (msg.type_mask, msg.coordinate_frame) == (2535, mavlink.MAV_FRAME_LOCAL_NED)
    assert math.isclose(msg.vx, 0.3, rel_tol=1e-6) and msg.vy == 0.0
    assert math.isclose(msg.yaw, math.radians(45.0), rel_tol=1e-6)


def test_pilot_mode_change_is_control_lost_and_stops_setpoints():
    sim = VirtualSitl("indoor", seed=1)
    v, rec = ready_vehicle(sim)
    v.preflight()
    v.take_control()
    v.set_target(v.heading_deg(), 0.4)
    gcs = VirtualLink(sim.connect())
    gcs.mav.srcSystem, gcs.mav.srcComponent = 255, 190
    gcs.send(gcs.mav.command_long_encode(1, 1, 176, 0, 1, HOLD, 0, 0, 0, 0, 0))
    with pytest.raises(ControlLost, match="HOLD"):
        v.sleep(5.0)
    n = len(sent(rec, "SET_ATTITUDE_TARGET"))
    for _ in range(200):
        v.pump()  # keeps reading; never commands again
    assert len(sent(rec, "SET_ATTITUDE_TARGET")) == n
    with pytest.raises(ControlLost):
        v.set_target(0.0, 0.1)
    v.finish()  # not in control: must not send a mode change back
    assert v.mode == HOLD
    assert not [m for m in sent(rec, "COMMAND_LONG") if m.command == 176 and m.param2 == HOLD]


def test_prearm_failure_text_reaches_the_error():
    sim = VirtualSitl(
        "indoor", seed=1, config={"arming": {"prearm_failure": "Hardware safety switch"}}
    )
    v, _ = ready_vehicle(sim)
    v.set_mode(GUIDED)
    with pytest.raises(CommandFailed, match="PreArm: Hardware safety switch"):
        v.arm()


def test_servo_on_a_used_output_fails_with_the_vehicle_text():
    sim = VirtualSitl("indoor", seed=1, params={"SERVO9_FUNCTION": 26})
    v, _ = ready_vehicle(sim)
    with pytest.raises(CommandFailed, match="Channel 9 is already in use"):
        v.set_servo(9, 1500)
    with pytest.raises(PreflightError, match="SERVO9_FUNCTION is 26: output 9 is assigned"):
        v.preflight()


def test_rc_passthrough_head_output_is_refused_in_preflight():
    sim = VirtualSitl("indoor", seed=1, params={"SERVO9_FUNCTION": 1})
    v, _ = ready_vehicle(sim)
    with pytest.raises(PreflightError, match=r"RC pass-through.*Set SERVO9_FUNCTION=0"):
        v.preflight()


def test_missing_light_source_is_an_actionable_preflight_error():
    sim = VirtualSitl("indoor", seed=1)
    v, _ = ready_vehicle(sim, {"sensors": {"light": {"name": "LUX", "presence_timeout_s": 2.0}}})
    with pytest.raises(PreflightError, match=r"no NAMED_VALUE_FLOAT 'LUX'.*Lua script"):
        v.preflight()


def test_wait_ready_waits_for_the_position_estimate():
    sim = VirtualSitl("indoor", seed=1, config={"sim": {"ekf_warmup_s": 8.0}})
    v, _ = make_vehicle(sim)
    v.connect()
    v.request_streams()
    v.wait_ready()
    assert sim.time_s >= 8.0
    ekf = v.last["EKF_STATUS_REPORT"]
    assert ekf.flags & mavlink.EKF_POS_HORIZ_ABS


def test_connect_errors_say_what_was_seen(tcp_peer):
    cfg = with_overrides(load_config(), {**FAST, "link": {"connect_timeout_s": 0.5}})

    def attempt(peer, payload: bytes | None) -> str:
        link = open_link(peer.url)
        try:
            if payload is not None:
                peer.send_bytes(payload)
            with pytest.raises(ConnectError) as err:
                Vehicle(link, cfg, Sensors(cfg.sensors)).connect()
            return str(err.value)
        finally:
            link.close()

    assert "no bytes at all" in attempt(tcp_peer(), None)
    assert "no valid MAVLink frame" in attempt(tcp_peer(), b"\x55" * 64)
    peer = tcp_peer()
    text = attempt(peer, bytes(peer.mav.system_time_encode(0, 1).pack(peer.mav)))
    assert "but no HEARTBEAT" in text
    other = tcp_peer(sysid=42)
    text = attempt(other, bytes(other.mav.heartbeat_encode(10, 3, 0, 0, 4).pack(other.mav)))
    assert "sysid 42 compid 1 type 10" in text and "SYSID_THISMAV" in text
    copter = tcp_peer()
    payload = bytes(copter.mav.heartbeat_encode(2, 3, 0, 0, 4).pack(copter.mav))
    link = open_link(copter.url)
    try:
        copter.send_bytes(payload)
        with pytest.raises(
            ConnectError, match=r"vehicle type 2, autopilot 3, mode 0; expected vehicle type 10"
        ):
            Vehicle(link, cfg, Sensors(cfg.sensors)).connect()
    finally:
        link.close()


def test_reads_4_5_rangefinder_names_when_4_6_names_are_absent(tcp_peer):
    """A scripted Rover 4.5: RNGFND1_MAX_CM instead of RNGFND1_MAX (metres)."""
    cfg = with_overrides(load_config(), {**FAST, "command": {"param_timeout_s": 0.2}})
    peer = tcp_peer()
    link = open_link(peer.url)
    v = Vehicle(link, cfg, Sensors(cfg.sensors))
    params = {"RNGFND1_MAX_CM": 700.0}
    t = [0]

    def serve() -> None:
        """Answer parameter reads like the 4.5 autopilot, then move the vehicle clock on.

        The clock moves only once the peer has seen every request sent so far, and the
        answer goes out before the time step: the outcome does not depend on how fast the
        peer's reader thread runs on a loaded machine."""
        deadline = time.monotonic() + PEER_CATCH_UP_S
        while len(peer.messages("PARAM_REQUEST_READ")) < sent[0]:
            if time.monotonic() > deadline:
                break
            time.sleep(0.001)
        for req in peer.messages("PARAM_REQUEST_READ")[served[0] :]:
            served[0] += 1
            name = req.param_id
            if name in params:
                peer.send(peer.mav.param_value_encode(name.encode(), params[name], 9, 1, 0))
        t[0] += 50
        peer.send(peer.mav.system_time_encode(0, t[0]))

    served = [0]
    sent = [0]
    original_send = link.send

    def send(msg) -> None:
        if msg.get_type() == "PARAM_REQUEST_READ":
            sent[0] += 1
        original_send(msg)

    link.send = send
    original = link.recv

    def recv(timeout_s):
        serve()
        return original(min(timeout_s, 0.02))

    link.recv = recv
    try:
        assert v.read_param("RNGFND1_MAX") is None
        assert v.read_param("RNGFND1_MAX_CM") == 700.0
    finally:
        link.close()


def test_watchdog_withholds_setpoints_after_a_stalled_loop():
    sim = VirtualSitl("indoor", seed=1)
    cfg = with_overrides(load_config(), {"watchdog": {"stall_timeout_s": 3.0}})
    wall = [0.0]
    rec = Recorder()
    link = VirtualLink(sim.connect(), recorder=rec)
    v = Vehicle(link, cfg, Sensors(cfg.sensors), wall_clock=lambda: wall[0])
    v.connect()
    v.request_streams()
    v.wait_ready()
    v.preflight()
    v.take_control()
    v.set_target(v.heading_deg(), 0.3)
    v.sleep(1.0)
    n = len(sent(rec, "SET_ATTITUDE_TARGET"))
    wall[0] += 10.0  # the loop was stuck (e.g. a blocked disk) for 10 s of wall time
    with pytest.raises(WatchdogStall, match=r"stalled 10\.0 s"):
        v.pump()
    assert not v.in_control and v.stalls == 1
    for _ in range(100):
        v.pump()
    assert len(sent(rec, "SET_ATTITUDE_TARGET")) == n  # nothing more: failsafes act
