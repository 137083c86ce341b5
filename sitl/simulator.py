"""The simulator core: world + rover + autopilot + links, advanced one physics tick at a time.

This is the single code path for MAVLink handling. The TCP server and the in-process virtual
endpoints only move bytes in and out of `Link` objects and decide when `step()` runs (real
time × speedup, or whenever the caller waits). Nothing here reads a clock or sleeps, so a
given seed and the same client bytes give the same run, bit for bit.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from mavwire import Outgoing
from sitl.autopilot import Autopilot
from sitl.config import FaultsSection, SimConfig, load_config
from sitl.faults import FaultInjector
from sitl.link import Link, make_link_rng
from sitl.missions import Mission
from sitl.protocol import Protocol
from sitl.sensors import LightSensor, Rangefinder
from sitl.state import VehicleState
from sitl.streams import default_streams
from sitl.telemetry import NAMED_VALUE_FLOAT, Telemetry

# PARAM_REQUEST_LIST answers are paced like ArduPilot's background sender
PARAMS_PER_TICK = 20
_DUE_SLACK_S = 1e-9  # a sensor reading is due this much before its time (float drift)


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


class Simulator(VehicleState):
    """The vehicle state (sitl.state) with the world, the autopilot and every link to it."""

    def __init__(
        self,
        mission: Mission,
        seed: int = 0,
        config: SimConfig | None = None,
        params: dict[str, float] | None = None,
    ) -> None:
        cfg = config if config is not None else load_config()
        super().__init__(cfg, mission, params)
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
        self.light_sensor = LightSensor(cfg.light_sensor)
        self.range_sensor = Rangefinder(cfg.rangefinder)
        self.links: list[Link] = []
        self.autopilot = Autopilot(self)
        self.telemetry = Telemetry(self, self.autopilot)
        self.protocol = Protocol(self, self.autopilot, self.telemetry, self.links)
        self._link_count = 0
        self._closed_rejected = 0
        self._faults = cfg.faults
        self._delays_possible = cfg.faults.delay_s > 0  # held-back incoming packets to check
        self._light_period = 1.0 / cfg.light_sensor.rate_hz
        self._light_name = cfg.light_sensor.name.encode("ascii")
        self._range_period = 1.0 / cfg.rangefinder.update_hz
        self._next_light = 0.0
        self._next_range = 0.0
        self._next_sense = -_DUE_SLACK_S  # the earlier of the two, less the slack
        self._sensor_pose: tuple[float, float, float, float] | None = None
        self._lamp_counts = 0.0
        self._echo_m = math.inf
        self._read_sensors(True, True)

    # --- links -------------------------------------------------------------------------------

    def open_link(self) -> Link:
        """A new client link with ArduPilot's default streams (sitl.streams)."""
        index = self._link_count
        self._link_count += 1
        faults = FaultInjector(self._faults, make_link_rng(self.seed, index))
        ident = self.cfg.identity
        link = Link(
            index, ident.sysid, ident.compid, self.time_s, faults, self.cfg.sim.tx_buffer_bytes,
            default_streams(self.params, self.cfg.streams.default_set),
        )  # fmt: skip
        if self.protocol.signing_key is not None:
            self.protocol.sign(link, self.protocol.signing_key)
        self.links.append(link)
        return link

    def close_link(self, link: Link) -> None:
        """Forget a link (its signing rejections stay counted)."""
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

    @property
    def signing_rejected(self) -> int:
        """Packets refused for a missing or bad signature, over all links so far."""
        return sum(link.signing_rejected for link in self.links) + self._closed_rejected

    # --- bytes in ----------------------------------------------------------------------------

    def receive(self, link: Link, data: bytes) -> None:
        """Client bytes on `link`: parsed and handled at once (ArduPilot's update loop)."""
        for msg in link.feed(data, self.time_s):
            self.protocol.handle(link, msg)
        self._flush_texts()

    # --- bytes out ---------------------------------------------------------------------------

    def _flush_texts(self) -> None:
        while self.texts:
            msg = self.texts.popleft()
            for link in self.links:
                if link.active and not link.closed:
                    link.send(msg, self.time_s)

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

    def _sense(self, now: float) -> Outgoing | None:
        """Read the sensors that are due; the light script's NAMED_VALUE_FLOAT if it sends."""
        light_due = now >= self._next_light - _DUE_SLACK_S
        range_due = now >= self._next_range - _DUE_SLACK_S
        self._read_sensors(light_due, range_due)
        if range_due:
            self._next_range += self._range_period
        light_msg = None
        if light_due:
            self._next_light += self._light_period
            if self.params.get("SCR_ENABLE"):
                light_msg = NAMED_VALUE_FLOAT(
                    round(now * 1000.0) & 0xFFFFFFFF, self._light_name, float(self.light_counts)
                )
        self._next_sense = min(self._next_light, self._next_range) - _DUE_SLACK_S
        return light_msg

    def _deliver_held(self, now: float) -> None:
        """Client packets held back by an injected delay whose time has come."""
        for link in self.links:
            if link.holds_incoming:
                for msg in link.due_incoming(now):
                    self.protocol.handle(link, msg)

    def _ekf_origin(self, now: float) -> None:
        """The position estimate becomes ready: home is set and announced."""
        self.ekf_ready = True
        self.autopilot.home_xy = (self.body.x, self.body.y)
        self.statustext(mav.MAV_SEVERITY_INFO, "EKF3 IMU0 origin set")
        home = self.telemetry.build(mav.MAVLINK_MSG_ID_HOME_POSITION)
        for link in self.links:  # ArduPilot announces a new home on every link
            if home is not None and not link.closed:
                link.send(home, now)

    def step(self) -> None:
        """Advance one physics tick and emit whatever is due on every link."""
        self.ticks += 1
        dt = self.dt
        now = self.time_s = self.ticks * dt
        if self._delays_possible:
            self._deliver_held(now)
        if not self.ekf_ready and now >= self.cfg.sim.ekf_warmup_s:
            self._ekf_origin(now)
        speed, rate = self.autopilot.demand(dt)
        body = self.body
        body.step(dt, speed, rate, self.terrain, self.world, self._rng_motion)
        head_moving = self.head.moving
        self.head.step(dt)
        self.battery.step(dt, body.speed, body.turn_rate, head_moving)
        light_msg = self._sense(now) if now >= self._next_sense else None
        if self.texts:
            self._flush_texts()
        for link in self.links:
            if not link.closed:
                self._serve(link, now, light_msg)

    def _serve(self, link: Link, now: float, light_msg: Outgoing | None) -> None:
        """One link's output this tick: light, due streams, requests, parameters, delays."""
        faults = link.faults
        if faults.active and faults.should_disconnect(now, link.opened_at):
            link.close()
            return
        if light_msg is not None and link.active:
            link.send(light_msg, now)
        if now >= link.next_stream_due:
            for msgid in link.due_streams(now):
                msg = self.telemetry.build(msgid)
                if msg is not None:
                    link.send(msg, now)
        while link.requested:
            msg = self.telemetry.build(link.requested.popleft())
            if msg is not None:
                link.send(msg, now)
        if link.param_queue:
            for _ in range(min(PARAMS_PER_TICK, len(link.param_queue))):
                self.protocol.send_param(link, link.param_queue.popleft())
        if self._delays_possible and link.holds_outgoing:
            link.flush_delayed(now)

    def run_for(self, seconds: float) -> None:
        """Advance `seconds` of simulated time (rounded to whole ticks)."""
        for _ in range(max(0, round(seconds / self.dt))):
            self.step()

    def truth(self) -> Truth:
        """Ground truth now: pose, distance to the lamp, goal, contacts, battery, mode."""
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
