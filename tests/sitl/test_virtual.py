"""The in-process virtual-clock mode: ByteTransport shape, determinism, physics, faults, signing.

A small pymavlink client drives `VirtualSitl` endpoints exactly as the companion's
VirtualLink would: write bytes, read bytes, wait when there is nothing to read.
"""

from __future__ import annotations

import hashlib
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.config import ConfigError
from sitl.virtual import VirtualSitl

KEY = bytes(range(32))


class Client:
    """pymavlink on a virtual endpoint; `run(seconds)` pumps messages on the sim clock."""

    def __init__(self, sitl: VirtualSitl, sysid: int = 1, compid: int = 191) -> None:
        self.sitl = sitl
        self.ep = sitl.connect()
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.got: list = []
        self.raw = bytearray()

    def send(self, msg: mav.MAVLink_message) -> None:
        self.ep.write(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def hello(self) -> None:
        self.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))

    def command(self, cmd: int, *p: float) -> None:
        p = tuple(p) + (0.0,) * (7 - len(p))
        self.send(mav.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def pump(self) -> None:
        data = self.ep.read()
        if data:
            self.raw += data
            self.got += [m for m in self.mav.parse_buffer(data) or [] if m is not None]
        else:
            self.ep.wait(self.sitl.tick_s)

    def run(self, seconds: float) -> None:
        end = self.sitl.time_s + seconds
        while self.sitl.time_s < end - 1e-9:
            self.pump()
        self.pump()

    def of(self, mtype: str) -> list:
        return [m for m in self.got if m.get_type() == mtype]


def heading_q(deg: float) -> list[float]:
    y = math.radians(deg)
    return [math.cos(y / 2), 0.0, 0.0, math.sin(y / 2)]


def drive(c: Client, heading_deg: float, thrust: float, seconds: float) -> None:
    """Hold a SET_ATTITUDE_TARGET at 4 Hz for `seconds` of vehicle time."""
    end = c.sitl.time_s + seconds
    while c.sitl.time_s < end:
        c.send(
            mav.MAVLink_set_attitude_target_message(
                0, 1, 1, 7, heading_q(heading_deg), 0, 0, 0, thrust
            )
        )
        c.run(0.25)


def guided_armed(sitl: VirtualSitl) -> Client:
    c = Client(sitl)
    c.hello()
    c.command(mav.MAV_CMD_DO_SET_MODE, 1, 15)
    c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.run(0.1)
    return c


def scripted_run(seed: int) -> bytes:
    sitl = VirtualSitl("grassland", seed=seed, config={"sim": {"ekf_warmup_s": 0.0}})
    c = guided_armed(sitl)
    for pwm in (1000, 1250, 1500, 1750):
        c.command(mav.MAV_CMD_DO_SET_SERVO, 9, pwm)
        drive(c, 300.0, 0.3, 1.0)
    return bytes(c.raw)


def test_endpoint_is_a_byte_transport_and_wait_advances_one_tick():
    sitl = VirtualSitl("indoor")
    ep = sitl.connect()
    assert ep.read() == b""  # nothing before the first tick
    ep.wait(0.5)
    assert sitl.time_s == pytest.approx(sitl.tick_s)
    first = ep.read()
    assert first[0] == 0xFD  # a MAVLink2 frame: the first HEARTBEAT
    ep.wait(0.5)  # bytes already waiting? none now, so one more tick
    assert sitl.time_s == pytest.approx(2 * sitl.tick_s)
    ep.wait(0.0)
    assert sitl.time_s == pytest.approx(2 * sitl.tick_s)
    ep.close()
    with pytest.raises(ConnectionError):
        ep.read()


def test_same_seed_same_bytes_other_seed_other_noise():
    a, b, c = scripted_run(7), scripted_run(7), scripted_run(8)
    assert len(a) > 3_000
    assert hashlib.sha256(a).digest() == hashlib.sha256(b).digest()
    assert a != c


def test_truth_has_what_campaigns_need():
    sitl = VirtualSitl("indoor", seed=3)
    t = sitl.truth()
    lamp = sitl.mission.lamps[0]
    assert (t.x, t.y, t.heading_deg) == (0.0, 0.0, 90.0)
    assert t.lamp_distance_m == pytest.approx(math.hypot(lamp.x, lamp.y))
    assert not t.goal_reached and t.contacts == 0 and not t.armed
    assert t.mode == "MANUAL" and 8.0 < t.battery_v <= 8.4 and t.time_s == 0.0


def test_goal_reached_by_radius():
    sitl = VirtualSitl("indoor")
    lamp = sitl.mission.lamps[0]
    sitl.sim.body.x, sitl.sim.body.y = lamp.x - 0.5, lamp.y
    assert sitl.truth().goal_reached  # 0.5 m < radius 0.7 m


def test_contact_stops_the_rover_and_is_counted_once():
    sitl = VirtualSitl("indoor", config={"sim": {"ekf_warmup_s": 0.0}})
    c = guided_armed(sitl)
    drive(c, 90.0, 0.5, 6.0)  # east into the arena wall 3 m away
    t = sitl.truth()
    assert t.contacts == 1
    assert t.speed_mps == 0.0
    assert 3.0 - 0.15 - 0.05 <= t.y <= 3.0 - 0.15
    drive(c, 90.0, 0.0, 1.0)  # stop pushing (the speed demand ramps down) ...
    drive(c, 270.0, 0.0, 2.0)  # ... turn round in place ...
    drive(c, 270.0, 0.5, 1.0)  # ... and drive away: free again
    assert sitl.truth().y < t.y - 0.2 and sitl.truth().contacts == 1


def test_skid_turns_in_place_ackermann_cannot():
    skid = VirtualSitl("concrete", config={"sim": {"ekf_warmup_s": 0.0}})
    c = guided_armed(skid)
    drive(c, 90.0, 0.0, 3.0)
    t = skid.truth()
    assert abs(t.heading_deg - 90.0) < 2.0 and (t.x, t.y) == (0.0, 0.0)

    car = VirtualSitl(
        "concrete", config={"sim": {"ekf_warmup_s": 0.0}, "rover": {"frame": "ackermann"}}
    )
    c = guided_armed(car)
    drive(c, 90.0, 0.0, 3.0)
    assert car.truth().heading_deg == pytest.approx(180.0, abs=1.0)  # no speed, no turn
    drive(c, 90.0, 0.4, 4.0)
    t = car.truth()
    assert t.heading_deg < 175.0 and math.hypot(t.x, t.y) > 0.5  # turns only while moving


def test_head_slews_at_the_configured_rate():
    sitl = VirtualSitl("indoor")
    c = Client(sitl)
    c.hello()
    c.command(mav.MAV_CMD_DO_SET_SERVO, 9, 1000 + 125 * 4)  # sector 4 = 180 deg
    c.run(0.1)  # 720 deg/s for 0.1 s (minus the tick the command arrived in)
    assert 50.0 <= sitl.sim.head.angle_deg <= 72.0
    c.run(0.2)
    assert sitl.sim.head.angle_deg == 180.0
    raw = c.of("SERVO_OUTPUT_RAW")[-1]
    assert raw.servo9_raw == 1500  # the command, not the position


def test_light_inverse_square_window_and_shadow():
    sitl = VirtualSitl("concrete_night")
    sim = sitl.sim
    lamp = sim.world.lamps[0]
    sensor = sim.light_sensor

    def lamp_counts(x: float, y: float, bearing_deg: float) -> float:
        return sensor.lamp_counts(sim.world, x, y, math.radians(bearing_deg))

    near = lamp_counts(lamp.x - 1.0, lamp.y, 0.0)
    far = lamp_counts(lamp.x - 2.0, lamp.y, 0.0)
    assert near == pytest.approx(lamp.intensity) and far == pytest.approx(lamp.intensity / 4)
    assert 0.0 < lamp_counts(lamp.x - 1.0, lamp.y, 30.0) < near  # off axis, inside the window
    assert lamp_counts(lamp.x - 1.0, lamp.y, 90.0) == 0.0  # outside the window
    box = sim.mission.obstacles[0]  # a pillar: stand behind it, looking at the lamp
    bx, by = box.x - 0.6, box.y + (box.y - lamp.y) * 0.6 / (lamp.x - box.x)
    bearing = math.degrees(math.atan2(lamp.y - by, lamp.x - bx))
    assert lamp_counts(bx, by, bearing) == 0.0


def test_battery_sags_under_load_and_drains():
    sitl = VirtualSitl("concrete", config={"sim": {"ekf_warmup_s": 0.0}})
    c = guided_armed(sitl)
    c.run(1.0)
    idle_v = sitl.sim.battery.voltage
    used_idle = sitl.sim.battery.consumed_mah
    drive(c, 180.0, 0.6, 1.0)  # 1.2 m/s south: the wall is 1.85 m away
    assert sitl.truth().speed_mps > 1.0
    assert sitl.sim.battery.voltage < idle_v - 0.1  # I·R sag while driving
    assert sitl.sim.battery.consumed_mah > used_idle
    drive(c, 180.0, 0.0, 2.0)
    assert sitl.sim.battery.voltage > idle_v - 0.05  # recovers at rest


def test_terrain_traction_loses_speed():
    speeds = {}
    for name in ("concrete", "sandy_river_bank"):
        sitl = VirtualSitl(name, seed=1, config={"sim": {"ekf_warmup_s": 0.0}})
        c = guided_armed(sitl)
        drive(c, sitl.truth().heading_deg, 0.5, 1.5)
        speeds[name] = sitl.truth().speed_mps
    assert speeds["concrete"] == pytest.approx(1.0)
    assert speeds["sandy_river_bank"] == pytest.approx(0.6)


def test_params_and_faults_through_the_constructor():
    sitl = VirtualSitl("indoor", params={"SERVO9_FUNCTION": 1.0}, faults={"drop_out": 1.0})
    assert sitl.sim.params.get("SERVO9_FUNCTION") == 1.0
    c = Client(sitl)
    c.run(2.0)
    assert c.got == []  # every outgoing packet dropped
    with pytest.raises(ConfigError, match="SERVO99_FUNCTION"):
        VirtualSitl("indoor", params={"SERVO99_FUNCTION": 1.0})
    with pytest.raises(ConfigError, match=r"faults\.drop_in: expected a number <= 1\.0, got 1\.5"):
        VirtualSitl("indoor", faults={"drop_in": 1.5})
    with pytest.raises(ConfigError, match=r"faults\.loss: unknown key \(known: drop_out, "):
        VirtualSitl("indoor", faults={"loss": 0.5})


def test_fault_drop_and_corrupt_are_seeded():
    def received(seed: int, faults: dict) -> tuple[int, int]:
        sitl = VirtualSitl("indoor", seed=seed, faults=faults)
        c = Client(sitl)
        c.run(20.0)
        return len(c.of("HEARTBEAT")), c.mav.total_receive_errors

    clean, _ = received(1, {})
    lossy, _ = received(1, {"drop_out": 0.5})
    assert clean >= 20 and 3 <= lossy <= clean - 3
    assert received(1, {"drop_out": 0.5}) == received(1, {"drop_out": 0.5})
    beats, errors = received(1, {"corrupt_out": 0.3})
    assert errors > 0 and beats < clean


def test_fault_delay_and_incoming_drop():
    sitl = VirtualSitl("indoor", faults={"delay_s": 0.5})
    c = Client(sitl)
    c.hello()
    c.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)  # arrives 0.5 s late, answered 0.5 s later
    c.run(0.9)
    assert sitl.sim.autopilot.mode == 4 and not c.of("COMMAND_ACK")
    c.run(0.3)
    assert c.of("COMMAND_ACK")[0].result == mav.MAV_RESULT_ACCEPTED

    deaf = VirtualSitl("indoor", faults={"drop_in": 1.0})
    d = Client(deaf)
    d.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    d.run(1.0)
    assert deaf.sim.autopilot.mode == 0 and not d.of("COMMAND_ACK")
    assert d.ep.link.faults.counters.dropped_in == 1


def test_fault_outage_window_and_disconnect():
    sitl = VirtualSitl("indoor", faults={"outage_start_s": 2.0, "outage_s": 3.0})
    c = Client(sitl)
    c.run(8.0)
    assert len(c.of("HEARTBEAT")) == 6  # t = 0, 1, 5, 6, 7, 8 s: those at 2, 3, 4 s lost

    gone = VirtualSitl("indoor", faults={"disconnect_after_s": 1.0})
    g = Client(gone)
    with pytest.raises(ConnectionResetError):
        g.run(2.0)
    sitl.set_faults(drop_out=1.0)  # and at run time, from a test
    c.got.clear()
    c.run(2.0)
    assert c.got == []


def test_guided_timeout_on_the_virtual_clock():
    sitl = VirtualSitl("indoor", config={"sim": {"ekf_warmup_s": 0.0}})
    c = guided_armed(sitl)
    c.send(mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, heading_q(90.0), 0, 0, 0, 0.2))
    sent_at = sitl.time_s
    c.run(4.0)
    texts = [m for m in c.of("STATUSTEXT") if "target not received" in m.text]
    assert len(texts) == 1
    assert sitl.truth().speed_mps == 0.0 and sitl.truth().mode == "GUIDED"
    assert sitl.time_s - sent_at > 3.0


def test_gcs_failsafe_only_from_sysid_mygcs():
    sitl = VirtualSitl("indoor", config={"sim": {"ekf_warmup_s": 0.0}}, params={"FS_GCS_ENABLE": 1})
    companion = guided_armed(sitl)
    gcs = Client(sitl, sysid=255, compid=190)
    gcs.hello()  # the GCS was there ...
    for _ in range(10):
        companion.hello()  # ... the companion's heartbeats do not count
        companion.run(1.0)
    assert sitl.truth().mode == "HOLD"  # FS_ACTION 2 after FS_GCS_TIMEOUT 5 s + FS_TIMEOUT
    assert any(m.text == "GCS Failsafe" for m in companion.of("STATUSTEXT"))


def signed_client(sitl: VirtualSitl) -> Client:
    c = Client(sitl)
    s = c.mav.signing
    s.secret_key, s.sign_outgoing, s.link_id = KEY, True, 1
    s.timestamp = (1767225600 + 60 - 1420070400) * 100_000  # a minute after the sim's epoch
    return c


def test_signing_required_rejects_unsigned_and_counts():
    sitl = VirtualSitl("indoor", config={"signing": {"require": True, "key_hex": KEY.hex()}})
    plain = Client(sitl)
    plain.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    plain.send(mav.MAVLink_radio_status_message(200, 200, 100, 0, 0, 0, 0))  # always accepted
    plain.run(1.0)
    assert sitl.sim.autopilot.mode == 0 and not plain.of("COMMAND_ACK")
    assert sitl.sim.signing_rejected == 1
    assert plain.ep.link.active  # the RADIO_STATUS got through
    good = signed_client(sitl)
    good.mav.signing.allow_unsigned_callback = lambda *_: False
    good.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    good.run(1.0)
    assert sitl.sim.autopilot.mode == 4
    acks = good.of("COMMAND_ACK")
    assert acks and acks[0].result == mav.MAV_RESULT_ACCEPTED
    assert good.mav.signing.goodsig_count > 0  # the simulator signs what it sends


def test_setup_signing_enables_it_and_is_refused_while_armed():
    sitl = VirtualSitl("indoor", config={"sim": {"ekf_warmup_s": 0.0}})
    c = Client(sitl)
    c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.send(mav.MAVLink_setup_signing_message(1, 1, KEY, 1))
    c.run(0.5)
    c.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    c.run(0.5)
    assert sitl.sim.autopilot.mode == 4  # refused while armed: still unsigned
    c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    c.send(mav.MAVLink_setup_signing_message(1, 1, KEY, 1))
    c.run(0.5)
    c.command(mav.MAV_CMD_DO_SET_MODE, 1, 15)
    c.run(0.5)
    assert sitl.sim.autopilot.mode == 4 and sitl.sim.signing_rejected >= 1


def test_battery_failsafe_when_enabled():
    sitl = VirtualSitl(
        "indoor",
        config={"sim": {"ekf_warmup_s": 0.0}},
        params={"BATT_LOW_VOLT": 8.5, "BATT_FS_LOW_ACT": 2, "BATT_LOW_TIMER": 1},
    )
    c = guided_armed(sitl)
    c.run(2.0)
    assert sitl.truth().mode == "HOLD"  # the failsafe's mode change ends GUIDED control
    text = [m for m in c.of("STATUSTEXT") if m.text.startswith("Battery 1 is low")]
    assert text and text[0].severity == mav.MAV_SEVERITY_CRITICAL


def test_rtl_drives_home():
    sitl = VirtualSitl("concrete", config={"sim": {"ekf_warmup_s": 0.0}}, params={"WP_RADIUS": 0.3})
    c = guided_armed(sitl)
    drive(c, 180.0, 0.3, 2.0)
    away = math.hypot(sitl.truth().x, sitl.truth().y)
    c.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    c.run(8.0)
    t = sitl.truth()
    assert t.mode == "RTL" and away > 0.8 and math.hypot(t.x, t.y) <= 0.35


def test_do_reposition_and_position_target_drive_to_a_point():
    sitl = VirtualSitl("concrete", config={"sim": {"ekf_warmup_s": 0.0}}, params={"WP_RADIUS": 0.3})
    c = guided_armed(sitl)
    lat, lon = sitl.sim.geo.to_global(-1.0, 1.5)
    c.send(
        mav.MAVLink_command_int_message(
            1, 1, 0, mav.MAV_CMD_DO_REPOSITION, 0, 0, 0.5, 0, 0, 0, lat, lon, 0.0
        )
    )
    c.run(10.0)
    acks = [m for m in c.of("COMMAND_ACK") if m.command == mav.MAV_CMD_DO_REPOSITION]
    assert acks and acks[0].result == mav.MAV_RESULT_ACCEPTED
    t = sitl.truth()
    assert math.hypot(t.x + 1.0, t.y - 1.5) <= 0.35
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111111000, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    c.run(10.0)
    t = sitl.truth()
    assert math.hypot(t.x, t.y) <= 0.35  # back at the origin


def test_a_client_that_never_reads_loses_packets_without_stalling_others():
    sitl = VirtualSitl("indoor", config={"sim": {"tx_buffer_bytes": 2000}})
    sleeper = sitl.connect()  # never reads
    reader = Client(sitl)
    reader.run(20.0)
    assert len(reader.of("HEARTBEAT")) >= 20  # unaffected
    assert sleeper.link.tx_overflow > 0 and sleeper.link.pending() <= 2000
    assert sleeper.read()[0] == 0xFD  # what it kept are whole frames, oldest first
