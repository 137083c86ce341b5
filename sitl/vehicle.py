"""The simulated rover's hardware: drive train, sensor head servo and battery.

The autopilot (sitl.autopilot) decides what speed and turn rate it wants; this module decides
what the machine actually does with them on a given terrain — traction loss, inertia of the
turn, Ackermann steering geometry, stopping on contact — so that the companion meets the same
imperfections a real rover has.
"""

from __future__ import annotations

import bisect
import math
import random

from sitl.config import BatterySection, HeadSection, RoverSection
from sitl.environments import Terrain
from sitl.world import World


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
        self._turn_accel = math.radians(cfg.turn_accel_dps2)  # rad/s²
        self._max_steer_tan = math.tan(math.radians(cfg.max_steer_deg))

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
        cfg = self.cfg
        v = _clamp(speed, cfg.max_speed_mps) * terrain.traction
        want = turn_rate * terrain.turn_traction
        if cfg.frame != "skid":
            # Ackermann: the turn rate follows from speed and steering lock; none when stopped
            limit = abs(v) * self._max_steer_tan / cfg.wheelbase_m
            want = _clamp(want, limit)
        # the turn rate follows the demand at the turn acceleration (inertia of the turn)
        self.turn_rate += _clamp(want - self.turn_rate, self._turn_accel * dt)
        self.speed = v
        if v == 0.0 and self.turn_rate == 0.0:
            return
        h = self.heading + self.turn_rate * dt
        if terrain.heading_noise_dps > 0.0:  # wheel slip: a random walk of the heading
            h += math.radians(rng.gauss(0.0, terrain.heading_noise_dps)) * math.sqrt(dt)
        self.heading = h % math.tau
        if v == 0.0:
            return
        nx = self.x + v * math.cos(self.heading) * dt
        ny = self.y + v * math.sin(self.heading) * dt
        if world.collides(nx, ny, cfg.body_radius_m):
            self.speed = 0.0
            if not self.in_contact:
                self.contacts += 1
                self.in_contact = True
            return
        release_m = cfg.body_radius_m + cfg.contact_release_m
        if self.in_contact and not world.collides(nx, ny, release_m):
            self.in_contact = False  # clear by a margin: grinding along a wall is one contact
        self.distance_m += abs(v) * dt
        self.x, self.y = nx, ny


def _clamp(x: float, limit: float) -> float:
    """x limited to [-limit, limit]."""
    return max(-limit, min(limit, x))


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
        self._ocv_charge = self.charge  # the charge the open-circuit voltage was taken at
        self._ocv_v = self._open_circuit()
        self.voltage = self._ocv_v - self.current_a * cfg.internal_resistance_ohm

    def _open_circuit(self) -> float:
        """The pack's open-circuit voltage at the present charge (the curve interpolated)."""
        soc, ocv = self._soc, self._ocv
        c = min(max(self.charge, soc[0]), soc[-1])
        i = min(max(bisect.bisect_right(soc, c), 1), len(soc) - 1)
        f = (c - soc[i - 1]) / (soc[i] - soc[i - 1])
        return (ocv[i - 1] + f * (ocv[i] - ocv[i - 1])) * self.cfg.cells

    @property
    def remaining_pct(self) -> int:
        return max(0, min(100, round(self.charge * 100.0)))

    def step(self, dt: float, speed: float, turn_rate: float, servo_moving: bool) -> None:
        """Draw this tick's current: drain the charge, sag the voltage."""
        cfg = self.cfg
        current = (
            cfg.idle_current_a
            + cfg.drive_current_a_per_mps * abs(speed)
            + cfg.turn_current_a_per_dps * abs(math.degrees(turn_rate))
            + (cfg.servo_current_a if servo_moving else 0.0)
        )
        used_mah = current * dt / 3.6  # A·s -> mAh
        self.consumed_mah += used_mah
        self.charge = max(0.0, self.charge - used_mah / cfg.capacity_mah)
        self.current_a = current
        if abs(self.charge - self._ocv_charge) > _OCV_RESOLUTION:
            self._ocv_charge = self.charge
            self._ocv_v = self._open_circuit()
        self.voltage = max(0.0, self._ocv_v - current * cfg.internal_resistance_ohm)
