"""The two sensors on the head: a 10-bit light sensor and an ultrasonic rangefinder.

Both look where the head points (vehicle heading + head angle) and are computed only for that
one direction, and only at their own update rates.
"""

from __future__ import annotations

import math
import random

from sitl.config import LightSensorSection, RangefinderSection
from sitl.environments import Terrain
from sitl.world import World


class LightSensor:
    """Point lamps: ambient + Σ intensity·window(angle)/d², unlit when an obstacle is between."""

    def __init__(self, cfg: LightSensorSection) -> None:
        self.cfg = cfg

    def lamp_counts(self, world: World, x: float, y: float, bearing_rad: float) -> float:
        """The lamps' noise-free contribution looking along `bearing_rad` (cacheable)."""
        total = 0.0
        half = math.radians(self.cfg.window_half_angle_deg)
        for lamp in world.lamps:
            dx, dy = lamp.x - x, lamp.y - y
            off = abs((math.atan2(dy, dx) - bearing_rad + math.pi) % math.tau - math.pi)
            if off >= half or world.line_blocked(x, y, lamp.x, lamp.y):
                continue
            gain = 0.5 * (1.0 + math.cos(math.pi * off / half))  # raised-cosine window
            total += lamp.intensity * gain / max(dx * dx + dy * dy, self.cfg.min_distance_m**2)
        return total

    def measure(self, lamp_counts: float, terrain: Terrain, rng: random.Random) -> int:
        """One reading in counts (0..max_counts): ambient + lamps + noise, quantised."""
        total = terrain.ambient_counts + lamp_counts
        if terrain.light_noise_counts > 0.0:
            total += rng.gauss(0.0, terrain.light_noise_counts)
        return max(0, min(self.cfg.max_counts, round(total)))


class Rangefinder:
    """Ultrasonic cone: nearest echo over a few rays; None when nothing is in range."""

    def __init__(self, cfg: RangefinderSection) -> None:
        self.cfg = cfg
        half = math.radians(cfg.beam_half_angle_deg)
        n = cfg.beam_rays
        self._offsets = [0.0] if n <= 1 else [-half + 2.0 * half * i / (n - 1) for i in range(n)]

    def echo_m(self, world: World, x: float, y: float, bearing_rad: float) -> float:
        """Nearest surface in the cone (m), inf when nothing within max_cm (cacheable)."""
        bearings = [bearing_rad + o for o in self._offsets]
        return world.cone_distance(x, y, bearings, self.cfg.max_cm / 100.0)

    def measure(self, echo_m: float, terrain: Terrain, rng: random.Random) -> int | None:
        """Distance in cm (min_cm..max_cm) with noise and dropouts, or None for no echo."""
        if terrain.range_dropout > 0.0 and rng.random() < terrain.range_dropout:
            return None
        if math.isinf(echo_m):
            return None
        cm = echo_m * 100.0
        if terrain.range_noise_cm > 0.0:
            cm += rng.gauss(0.0, terrain.range_noise_cm)
        if cm > self.cfg.max_cm:
            return None
        return max(self.cfg.min_cm, round(cm))
