"""The simulated rover's hardware: drive train, sensor head servo and battery.

The autopilot (sitl.autopilot) decides what speed and turn rate it wants; this module decides
what the machine actually does with them on a given terrain — traction loss, inertia of the
turn, Ackermann steering geometry, stopping on contact — so that the companion meets the same
imperfections a real rover has.
"""

from __future__ import annotations

import bisect
import itertools
import math
import random

from sitl.config import BatterySection, HeadSection, RoverSection
from sitl.environments import Terrain
from sitl.world import World

# CPython's math.radians / math.degrees factors (Modules/mathmodule.c: x * degToRad)
_RAD_PER_DEG = math.pi / 180.0
_DEG_PER_RAD = 180.0 / math.pi
_TAU = math.tau


class RoverBody:
    """Planar kinematics of a skid-steer (turns in place) or Ackermann rover."""

    def __init__(self, cfg: RoverSection, x: float, y: float, heading_deg: float) -> None:
        self.cfg = cfg
        self.x = x
        self.y = y
        self.heading = math.radians(heading_deg) % math.tau  # rad, clockwise from north
        self.speed = 0.0  # m/s along the heading (negative = reversing)
        self.turn_rate = 0.0  # rad/s, clockwise positive
        self.contacts = 0  # obstacle contacts (rising edges)
        self.in_contact = False
        self.distance_m = 0.0  # odometer
        self._skid = cfg.frame == "skid"
        self._turn_accel = math.radians(cfg.turn_accel_dps2)
        self._max_steer_tan = math.tan(math.radians(cfg.max_steer_deg))
        # the per-tick figures, read as plain attributes
        self._top_speed = cfg.max_speed_mps
        self._radius = cfg.body_radius_m
        self._release_radius = cfg.body_radius_m + cfg.contact_release_m
        self._noise_dt = self._noise_root_dt = math.nan  # sqrt(dt), worked out on first use

    @property
    def heading_deg(self) -> float:
        return math.degrees(self.heading) % 360.0

    def step(
        self,
        dt: float,
        speed: float,
        turn_rate: float,
        terrain: Terrain,
        world: World,
        rng: random.Random,
    ) -> None:
        """Advance by dt under the autopilot's (already rate-limited) speed/turn demands."""
        # clamps written out, exactly max(lo, min(hi, x)): builtin calls cost per tick
        top = self._top_speed
        v = speed if speed < top else top
        v = (v if v > -top else -top) * terrain.traction
        want = turn_rate * terrain.turn_traction
        if not self._skid:
            # Ackermann: the turn rate follows from speed and steering lock; none when stopped
            limit = abs(v) * self._max_steer_tan / self.cfg.wheelbase_m
            want = max(-limit, min(limit, want))
        dw = self._turn_accel * dt
        dr = want - self.turn_rate
        dr = dr if dr < dw else dw
        self.turn_rate += dr if dr > -dw else -dw
        self.speed = v
        moving = v != 0.0 or self.turn_rate != 0.0
        if not moving:
            return
        h = self.heading + self.turn_rate * dt
        noise = terrain.heading_noise_dps
        if noise > 0.0:
            if dt != self._noise_dt:
                self._noise_dt, self._noise_root_dt = dt, math.sqrt(dt)
            # math.radians(x) is x * (pi / 180) in CPython: the same product, no call
            h += rng.gauss(0.0, noise) * _RAD_PER_DEG * self._noise_root_dt
        self.heading = h = h % _TAU
        if v == 0.0:
            return
        nx = self.x + v * math.cos(h) * dt
        ny = self.y + v * math.sin(h) * dt
        if world.collides(nx, ny, self._radius):
            self.speed = 0.0
            if not self.in_contact:
                self.contacts += 1
                self.in_contact = True
            return
        if self.in_contact and not world.collides(nx, ny, self._release_radius):
            self.in_contact = False  # clear by a margin: grinding along a wall is one contact
        self.distance_m += abs(v) * dt
        self.x, self.y = nx, ny


class Head:
    """The servo-driven sensor head: commanded PWM -> target angle -> slewed actual angle."""

    def __init__(self, cfg: HeadSection) -> None:
        self.cfg = cfg
        self.angle_deg = cfg.min_angle_deg  # actual mechanical angle, clockwise from the bow
        self.target_deg = cfg.min_angle_deg

    def command_pwm(self, pwm_us: float) -> None:
        """DO_SET_SERVO on the head's output (PWM not clamped by ArduPilot: the stops are)."""
        cfg = self.cfg
        angle = (pwm_us - cfg.pwm_at_zero_deg_us) / cfg.us_per_deg
        self.target_deg = max(cfg.min_angle_deg, min(cfg.max_angle_deg, angle))

    @property
    def moving(self) -> bool:
        return self.angle_deg != self.target_deg

    def step(self, dt: float) -> None:
        """Move toward the commanded angle at the slew rate."""
        err = self.target_deg - self.angle_deg
        if err == 0.0:
            return
        step = self.cfg.slew_dps * dt
        self.angle_deg = (
            self.target_deg if abs(err) <= step else self.angle_deg + math.copysign(step, err)
        )


_OCV_RESOLUTION = 1e-5  # re-interpolate the OCV curve after this much charge (~0.02 mAh)


class Battery:
    """A LiPo pack: open-circuit voltage from charge, sag I·R under load, coulomb counting."""

    def __init__(self, cfg: BatterySection) -> None:
        self.cfg = cfg
        self.charge = cfg.initial_charge  # state of charge 0..1
        self.consumed_mah = 0.0
        self.current_a = cfg.idle_current_a
        self._soc = [p[0] for p in cfg.ocv_curve]
        self._ocv = [p[1] for p in cfg.ocv_curve]
        # the curve segment last interpolated on: [lo, hi) in charge, and its terms (only
        # for a curve in increasing charge, where the segment holding c is bisect's answer)
        self._curve_increasing = all(a < b for a, b in itertools.pairwise(self._soc))
        self._seg_lo = self._seg_hi = math.nan  # none yet: the first lookup bisects
        self._seg_ocv = self._seg_dsoc = self._seg_docv = 0.0
        self._ocv_charge = self.charge
        self._ocv_v = self._open_circuit()
        self.voltage = self._ocv_v - self.current_a * cfg.internal_resistance_ohm
        # the per-tick figures, read as plain attributes
        self._idle_a = cfg.idle_current_a
        self._a_per_mps = cfg.drive_current_a_per_mps
        self._a_per_dps = cfg.turn_current_a_per_dps
        self._servo_a = cfg.servo_current_a
        self._rest_a = self._idle_a + self._a_per_mps * 0.0 + self._a_per_dps * 0.0
        self._resistance = cfg.internal_resistance_ohm
        self._drain_current = self._drain_dt = math.nan  # no tick yet: worked out on the first
        self._used_mah = 0.0
        self._used_charge = 0.0

    def _open_circuit(self) -> float:
        """The pack's open-circuit voltage at the present charge (the curve interpolated)."""
        c = self.charge
        lo = self._seg_lo
        if not lo <= c < self._seg_hi:
            return self._open_circuit_bisect()
        # soc[i-1] <= c < soc[i]: the clamps below leave c alone and bisect_right gives i,
        # so this is the same interpolation on the same segment (the charge only falls,
        # and a segment spans thousands of ticks)
        f = (c - lo) / self._seg_dsoc
        return (self._seg_ocv + f * self._seg_docv) * self.cfg.cells

    def _open_circuit_bisect(self) -> float:
        """The curve lookup from scratch; remembers the segment for `_open_circuit`."""
        soc, ocv = self._soc, self._ocv
        c = min(max(self.charge, soc[0]), soc[-1])
        i = min(max(bisect.bisect_right(soc, c), 1), len(soc) - 1)
        if self._curve_increasing:
            self._seg_lo, self._seg_hi = soc[i - 1], soc[i]
        self._seg_dsoc = soc[i] - soc[i - 1]
        self._seg_ocv, self._seg_docv = ocv[i - 1], ocv[i] - ocv[i - 1]
        f = (c - soc[i - 1]) / (soc[i] - soc[i - 1])
        return (ocv[i - 1] + f * (ocv[i] - ocv[i - 1])) * self.cfg.cells

    @property
    def remaining_pct(self) -> int:
        return max(0, min(100, round(self.charge * 100.0)))

    def step(self, dt: float, speed: float, turn_rate: float, servo_moving: bool) -> None:
        """Draw this tick's current: drain the charge, sag the voltage."""
        if speed == 0.0 and turn_rate == 0.0:  # at rest: the same sum, its motor terms zero
            current = self._rest_a + (self._servo_a if servo_moving else 0.0)
        else:
            current = (
                self._idle_a
                + self._a_per_mps * abs(speed)
                + self._a_per_dps * abs(turn_rate * _DEG_PER_RAD)  # math.degrees, no call
                + (self._servo_a if servo_moving else 0.0)
            )
        if current != self._drain_current or dt != self._drain_dt:
            # the same current as last tick drains the same charge: worked out once
            self._drain_current, self._drain_dt = current, dt
            self._used_mah = current * dt / 3.6
            self._used_charge = self._used_mah / self.cfg.capacity_mah
        self.consumed_mah += self._used_mah
        charge = self.charge - self._used_charge
        self.charge = charge = charge if charge > 0.0 else 0.0  # max(0.0, charge), exactly
        self.current_a = current
        if abs(charge - self._ocv_charge) > _OCV_RESOLUTION:
            self._ocv_charge = charge
            self._ocv_v = self._open_circuit()
        voltage = self._ocv_v - current * self._resistance
        self.voltage = voltage if voltage > 0.0 else 0.0
