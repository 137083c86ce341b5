"""The simulator core: world + rover + autopilot + links, advanced one physics tick at a time.

This is the single code path for MAVLink handling. The TCP server and the in-process virtual
endpoints only move bytes in and out of `Link` objects and decide when `step()` runs (real
time × speedup, or whenever the caller waits). Nothing here reads a clock or sleeps, so a
given seed and the same client bytes give the same run, bit for bit.
"""

from __future__ import annotations

import collections
import math
import random
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.autopilot import UNSIGNED_ACCEPT_LIST, Autopilot
from sitl.config import ConfigError, FaultsSection, SimConfig, load_config
from sitl.faults import FaultInjector
from sitl.link import Link, make_link_rng
from sitl.missions import Mission
from sitl.params import ParamStore
from sitl.sensors import LightSensor, Rangefinder
from sitl.telemetry import Geo, Telemetry
from sitl.vehicle import Battery, Head, RoverBody

SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink signing timestamps count from 2015-01-01
PARAMS_PER_TICK = 20  # PARAM_REQUEST_LIST answers are paced like ArduPilot's background sender
_THROTTLE_LEFT, _THROTTLE_RIGHT, _THROTTLE, _STEERING = 73, 74, 70, 26


@dataclass(frozen=True)
class Truth:
    """Ground truth for campaigns and tests (never sent over MAVLink)."""

    time_s: float
    x: float  # m north of the arena origin
    y: float  # m east
    heading_deg: float
    speed_mps: float
    lamp_distance_m: float  # to the nearest lamp
    goal_reached: bool  # lamp_distance_m <= the mission's goal radius
    contacts: int
    odometer_m: float
    battery_v: float
    battery_charge: float  # 0..1
    mode: str
    mode_number: int
    armed: bool
    head_angle_deg: float
    light_counts: int  # the light sensor's last reading
    range_cm: int | None  # the rangefinder's last reading (None = no echo)


class Simulator:
    """Owns the simulated vehicle and every link to it."""

    def __init__(
        self,
        mission: Mission,
        seed: int = 0,
        config: SimConfig | None = None,
        params: dict[str, float] | None = None,
    ) -> None:
        self.cfg = cfg = config if config is not None else load_config()
        self.mission = mission
        self.seed = seed
        self.world = mission.build_world()
        self.terrain = mission.environment
        # independent seeded streams: what one sensor draws never shifts another's noise
        self._rng_motion = random.Random(f"motion:{seed}")
        self._rng_light = random.Random(f"light:{seed}")
        self._rng_range = random.Random(f"range:{seed}")
        self.dt = cfg.sim.tick_s
        self.ticks = 0
        self.time_s = 0.0
        self.ekf_ready = cfg.sim.ekf_warmup_s <= 0.0
        s = mission.start
        self.body = RoverBody(cfg.rover, s.x, s.y, s.heading_deg)
        self.head = Head(cfg.head)
        self.battery = Battery(cfg.battery)
        self.light_sensor = LightSensor(cfg.light_sensor)
        self.range_sensor = Rangefinder(cfg.rangefinder)
        self.params = ParamStore(cfg)
        for name, value in (params or {}).items():
            if not self.params.set(name, float(value)):
                raise ConfigError(
                    f"param {name}: not a parameter of this simulator; expected one of "
                    f"{', '.join(self.params.names()[:8])}, ... (see sitl/defaults.toml [params])"
                )
        self.geo = Geo(cfg.sim.home_lat_deg, cfg.sim.home_lon_deg, cfg.sim.home_alt_m)
        self.autopilot = Autopilot(self)
        self.telemetry = Telemetry(self)
        self.links: list[Link] = []
        self._link_count = 0
        self._closed_rejected = 0
        self._texts: collections.deque[mav.MAVLink_message] = collections.deque()
        self._motor_map_rev = -1
        self._motor_map_cache: list[tuple[int, int, float, float, float]] = []
        self._faults = cfg.faults
        self._delays_possible = cfg.faults.delay_s > 0  # held-back incoming packets to check
        self._signing_key: bytes | None = (
            bytes.fromhex(cfg.signing.key_hex) if cfg.signing.require else None
        )
        self._light_period = 1.0 / cfg.light_sensor.rate_hz
        self._light_name = cfg.light_sensor.name.encode("ascii")
        self._range_period = 1.0 / cfg.rangefinder.update_hz
        self._next_light = 0.0
        self._next_range = 0.0
        self.light_counts = 0
        self.range_cm: int | None = None
        self._sensor_pose: tuple[float, float, float, float] | None = None
        self._lamp_counts = 0.0
        self._echo_m = math.inf
        self._read_sensors(True, True)

    # --- links -------------------------------------------------------------------------------

    def open_link(self) -> Link:
        """A new client link with ArduPilot's default streams."""
        index = self._link_count
        self._link_count += 1
        faults = FaultInjector(self._faults, make_link_rng(self.seed, index))
        ident = self.cfg.identity
        link = Link(
            index, ident.sysid, ident.compid, self.time_s, faults, self.cfg.sim.tx_buffer_bytes
        )
        if self._signing_key is not None:
            self._sign(link, self._signing_key)
        self.links.append(link)
        return link

    def close_link(self, link: Link) -> None:
        link.close()
        if link in self.links:
            self._closed_rejected += link.signing_rejected
            self.links.remove(link)

    @property
    def faults(self) -> FaultsSection:
        """The link faults in force (for links opened from now on, and the open ones)."""
        return self._faults

    def set_faults(self, faults: FaultsSection) -> None:
        """Change fault injection now, on every open link and on links opened later."""
        self._faults = faults
        self._delays_possible = self._delays_possible or faults.delay_s > 0
        for link in self.links:
            link.faults.cfg = faults

    def _signing_timestamp(self) -> int:
        unix = self.cfg.sim.epoch_unix_s + self.time_s
        return round((unix - SIGNING_EPOCH_UNIX_S) * 100_000)  # 10 µs units

    def _sign(self, link: Link, key: bytes) -> None:
        trust = self.cfg.signing.link0_accepts_unsigned and link.index == 0
        link.enable_signing(key, self._signing_timestamp(), UNSIGNED_ACCEPT_LIST, trust)

    @property
    def signing_rejected(self) -> int:
        """Packets refused for a missing or bad signature, over all links so far."""
        return sum(link.signing_rejected for link in self.links) + self._closed_rejected

    # --- bytes in ----------------------------------------------------------------------------

    def receive(self, link: Link, data: bytes) -> None:
        """Client bytes on `link`: parsed and handled at once (ArduPilot's update loop)."""
        for msg in link.feed(data, self.time_s):
            self._handle(link, msg)
        self._flush_texts()

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ident = self.cfg.identity
        if target_system not in (0, ident.sysid):
            return False
        return target_component is None or target_component in (0, ident.compid)

    def _handle(self, link: Link, m: mav.MAVLink_message) -> None:
        mid = m.get_msgId()
        ap = self.autopilot
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            ap.heartbeat_from(m.get_srcSystem())
        elif mid in (mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT):
            if not self._for_us(m.target_system, m.target_component):
                return
            is_int = mid == mav.MAVLINK_MSG_ID_COMMAND_INT
            if is_int:
                p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
            else:
                p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            result = ap.command(link, m.command, p, is_int)
            ack = mav.MAVLink_command_ack_message(
                m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
            )
            link.send(ack, self.time_s)
        elif mid == mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            if self._for_us(m.target_system):
                ap.set_attitude_target(m)
        elif mid == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if self._for_us(m.target_system):
                ap.set_position_target_local_ned(m)
        elif mid == mav.MAVLINK_MSG_ID_SET_MODE:
            if (
                self._for_us(m.target_system)
                and m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            ):
                ap.set_mode(m.custom_mode)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._for_us(m.target_system, m.target_component):
                key = m.param_index if m.param_index >= 0 else _text(m.param_id)
                self._send_param(link, key)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._for_us(m.target_system, m.target_component):
                link.param_queue.clear()
                link.param_queue.extend(range(len(self.params)))
        elif mid == mav.MAVLINK_MSG_ID_PARAM_SET:
            if self._for_us(m.target_system, m.target_component):
                name = _text(m.param_id)
                if self.params.set(name, m.param_value):
                    for other in self.links:  # ArduPilot announces a change on every link
                        self._send_param(other, name)
        elif mid == mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            if self._for_us(m.target_system, m.target_component):
                rate = m.req_message_rate if m.start_stop else 0
                link.set_group_rate(m.req_stream_id, rate, self.time_s)
        elif mid == mav.MAVLINK_MSG_ID_TIMESYNC:
            if m.tc1 == 0:
                now_ns = max(1, round(self.time_s * 1e9))  # tc1 = 0 would read as a request
                link.send(mav.MAVLink_timesync_message(now_ns, m.ts1), self.time_s)
        elif mid == mav.MAVLINK_MSG_ID_SETUP_SIGNING:
            self._setup_signing(m)

    def _setup_signing(self, m: mav.MAVLink_setup_signing_message) -> None:
        """SETUP_SIGNING: refused while armed; an all-zero key and timestamp turns it off."""
        if self.autopilot.armed or not self._for_us(m.target_system, m.target_component):
            return
        key = bytes(m.secret_key)
        if m.initial_timestamp == 0 and not any(key):
            self._signing_key = None
            for link in self.links:
                link.disable_signing()
            return
        self._signing_key = key
        for link in self.links:
            self._sign(link, key)
            link.mav.signing.timestamp = max(link.mav.signing.timestamp, m.initial_timestamp)

    def _send_param(self, link: Link, key: str | int) -> None:
        entry = self.params.entry(key)
        if entry is None:
            return  # ArduPilot stays silent about names it does not have
        name, value, ptype, index = entry
        msg = mav.MAVLink_param_value_message(
            name.encode("ascii"), value, ptype, len(self.params), index
        )
        link.send(msg, self.time_s)

    # --- requests from commands --------------------------------------------------------------

    def set_message_interval(self, link: Link, msgid: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, else microseconds."""
        if msgid not in self.telemetry.builders:
            return mav.MAV_RESULT_DENIED  # no ap_message for it (e.g. NAMED_VALUE_FLOAT)
        if interval_us < 0:
            interval = 0.0
        elif interval_us == 0:
            interval = 1.0
        else:
            interval = interval_us / 1e6
        link.set_interval(msgid, interval, self.time_s)
        return mav.MAV_RESULT_ACCEPTED

    def request_message(self, link: Link, msgid: int) -> int:
        """MAV_CMD_REQUEST_MESSAGE: one copy now; FAILED for messages ArduPilot cannot send."""
        if msgid == mav.MAVLINK_MSG_ID_PARAM_VALUE or msgid not in self.telemetry.builders:
            return mav.MAV_RESULT_FAILED
        if self.telemetry.build(msgid) is None:
            return mav.MAV_RESULT_FAILED
        link.requested.append(msgid)  # sent on the next tick, after the COMMAND_ACK
        return mav.MAV_RESULT_ACCEPTED

    # --- bytes out ---------------------------------------------------------------------------

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT for every link that has sent something (ArduPilot's active
        channels). Like ArduPilot's statustext queue it goes out after the COMMAND_ACK of
        the command that caused it."""
        self._texts.append(
            mav.MAVLink_statustext_message(severity, text.encode("ascii")[:50], 0, 0)
        )

    def _flush_texts(self) -> None:
        while self._texts:
            msg = self._texts.popleft()
            for link in self.links:
                if link.active and not link.closed:
                    link.send(msg, self.time_s)

    def _motor_map(self) -> list[tuple[int, int, float, float, float]]:
        """(output index, function, trim, +span, -span) of motor outputs, per param revision."""
        p = self.params
        if self._motor_map_rev != p.revision:
            self._motor_map_rev = p.revision
            outputs = []
            for i in range(len(self.autopilot.servo_pwm)):
                n = i + 1
                function = int(p.get(f"SERVO{n}_FUNCTION"))
                if function in (_THROTTLE_LEFT, _THROTTLE_RIGHT, _THROTTLE, _STEERING):
                    trim = p.get(f"SERVO{n}_TRIM")
                    up, down = p.get(f"SERVO{n}_MAX") - trim, trim - p.get(f"SERVO{n}_MIN")
                    outputs.append((i, function, trim, up, down))
            self._motor_map_cache = outputs
        return self._motor_map_cache

    def motor_pwm(self) -> list[int]:
        """SERVO_OUTPUT_RAW values: motors from the demands, others as last commanded."""
        ap = self.autopilot
        out = list(ap.servo_pwm)
        throttle = ap.speed_demand / self.cfg.rover.max_speed_mps if ap.armed else 0.0
        max_rate = ap._max_rate
        steer = self.body.turn_rate / max_rate if ap.armed and max_rate > 0 else 0.0
        mix = {
            _THROTTLE_LEFT: throttle + steer,
            _THROTTLE_RIGHT: throttle - steer,
            _THROTTLE: throttle,
            _STEERING: steer,
        }
        for i, function, trim, up, down in self._motor_map():
            x = max(-1.0, min(1.0, mix[function]))
            out[i] = round(trim + x * (up if x > 0 else down))
        return out

    # --- time --------------------------------------------------------------------------------

    def _read_sensors(self, light: bool, rng: bool) -> None:
        body = self.body
        key = (body.x, body.y, body.heading, self.head.angle_deg)
        if key != self._sensor_pose:
            # geometry only changes when the rover or the head moves: cache it, not the noise
            bearing = body.heading + math.radians(self.head.angle_deg)
            self._sensor_pose = key
            self._lamp_counts = self.light_sensor.lamp_counts(self.world, body.x, body.y, bearing)
            self._echo_m = self.range_sensor.echo_m(self.world, body.x, body.y, bearing)
        if light:
            self.light_counts = self.light_sensor.measure(
                self._lamp_counts, self.terrain, self._rng_light
            )
        if rng:
            self.range_cm = self.range_sensor.measure(self._echo_m, self.terrain, self._rng_range)

    def step(self) -> None:
        """Advance one physics tick and emit whatever is due on every link."""
        self.ticks += 1
        now = self.time_s = self.ticks * self.dt
        dt = self.dt
        if self._delays_possible:
            for link in self.links:
                if link.holds_incoming:
                    for msg in link.due_incoming(now):
                        self._handle(link, msg)
        if not self.ekf_ready and now >= self.cfg.sim.ekf_warmup_s:
            self.ekf_ready = True
            self.autopilot.home_xy = (self.body.x, self.body.y)
            self.statustext(mav.MAV_SEVERITY_INFO, "EKF3 IMU0 origin set")
            home = self.telemetry.build(mav.MAVLINK_MSG_ID_HOME_POSITION)
            for link in self.links:  # ArduPilot announces a new home on every link
                if home is not None and not link.closed:
                    link.send(home, now)
        speed, rate = self.autopilot.demand(dt)
        body = self.body
        body.step(dt, speed, rate, self.terrain, self.world, self._rng_motion)
        head_moving = self.head.moving
        self.head.step(dt)
        self.battery.step(dt, body.speed, body.turn_rate, head_moving)

        light_due = now >= self._next_light - 1e-9
        range_due = now >= self._next_range - 1e-9
        if light_due or range_due:
            self._read_sensors(light_due, range_due)
        if range_due:
            self._next_range += self._range_period
        light_msg = None
        if light_due:
            self._next_light += self._light_period
            if self.params.get("SCR_ENABLE"):
                light_msg = mav.MAVLink_named_value_float_message(
                    round(now * 1000.0) & 0xFFFFFFFF, self._light_name, float(self.light_counts)
                )

        if self._texts:
            self._flush_texts()
        build = self.telemetry.build
        for link in self.links:
            if link.closed:
                continue
            if link.faults.active and link.faults.should_disconnect(now, link.opened_at):
                link.close()
                continue
            if light_msg is not None and link.active:
                link.send(light_msg, now)
            if now >= link.next_stream_due:
                for msgid in link.due_streams(now):
                    msg = build(msgid)
                    if msg is not None:
                        link.send(msg, now)
            while link.requested:
                msg = build(link.requested.popleft())
                if msg is not None:
                    link.send(msg, now)
            if link.param_queue:
                for _ in range(min(PARAMS_PER_TICK, len(link.param_queue))):
                    self._send_param(link, link.param_queue.popleft())
            if link.holds_outgoing:
                link.flush_delayed(now)

    def run_for(self, seconds: float) -> None:
        """Advance `seconds` of simulated time (rounded to whole ticks)."""
        for _ in range(max(0, round(seconds / self.dt))):
            self.step()

    def truth(self) -> Truth:
        body = self.body
        _, d = self.world.nearest_lamp(body.x, body.y)
        ap = self.autopilot
        return Truth(
            time_s=self.time_s,
            x=body.x,
            y=body.y,
            heading_deg=body.heading_deg,
            speed_mps=body.speed,
            lamp_distance_m=d,
            goal_reached=d <= self.mission.goal.radius_m,
            contacts=body.contacts,
            odometer_m=body.distance_m,
            battery_v=self.battery.voltage,
            battery_charge=self.battery.charge,
            mode=ap.mode_name,
            mode_number=ap.mode,
            armed=ap.armed,
            head_angle_deg=self.head.angle_deg,
            light_counts=self.light_counts,
            range_cm=self.range_cm,
        )


def _text(field: str | bytes) -> str:
    """A MAVLink char[] field as str (pymavlink gives str or bytes depending on the path)."""
    if isinstance(field, bytes):
        field = field.decode("ascii", errors="replace")
    return field.split("\x00", 1)[0]
