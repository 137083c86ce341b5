"""The two sensors on the head: a 10-bit light sensor and an ultrasonic rangefinder.

Both look where the head points (vehicle heading + head angle) and are computed only for that
one direction, and only at their own update rates — the simulator's hot path.
"""

from __future__ import annotations

import math
import random

from sitl.config import LightSensorSection, RangefinderSection
from sitl.environments import Terrain
from sitl.world import World

_PI = math.pi  # module constants: no lookup of math's in the per-reading code
_TAU = math.tau


class LightSensor:
    """Point lamps: ambient + Σ intensity·window(angle)/d², unlit when an obstacle is between."""

    def __init__(self, cfg: LightSensorSection) -> None:
        self.cfg = cfg
        self._half = math.radians(cfg.window_half_angle_deg)
        self._min_d2 = cfg.min_distance_m**2
        self._max_counts = cfg.max_counts

    def lamp_counts(self, world: World, x: float, y: float, bearing_rad: float) -> float:
        """The lamps' noise-free contribution looking along `bearing_rad` (cacheable)."""
        total = 0.0
        half = self._half
        for lamp in world.lamps:
            lx, ly = lamp.x, lamp.y
            dx, dy = lx - x, ly - y
            off = abs((math.atan2(dy, dx) - bearing_rad + _PI) % _TAU - _PI)
            if off >= half or world.line_blocked(x, y, lx, ly):
                continue
            gain = 0.5 * (1.0 + math.cos(_PI * off / half))
            d2, min_d2 = dx * dx + dy * dy, self._min_d2
            total += lamp.intensity * gain / (min_d2 if min_d2 > d2 else d2)  # max(d2, min_d2)
        return total

    def measure(self, lamp_counts: float, terrain: Terrain, rng: random.Random) -> int:
        """One reading in counts (0..max_counts): ambient + lamps + noise, quantised."""
        total = terrain.ambient_counts + lamp_counts
        sigma = terrain.light_noise_counts
        if sigma > 0.0:
            total += rng.gauss(0.0, sigma)
        # max(0, min(max_counts, counts)), written out: the same value, no builtin calls
        counts, top = round(total), self._max_counts
        counts = counts if counts < top else top
        return counts if counts > 0 else 0


class Rangefinder:
    """Ultrasonic cone: nearest echo over a few rays; None when nothing is in range."""

    def __init__(self, cfg: RangefinderSection) -> None:
        self.cfg = cfg
        half = math.radians(cfg.beam_half_angle_deg)
        n = cfg.beam_rays
        self._offsets = [0.0] if n <= 1 else [-half + 2.0 * half * i / (n - 1) for i in range(n)]
        self._max_m = cfg.max_cm / 100.0
        self._min_cm, self._max_cm = cfg.min_cm, cfg.max_cm

    def echo_m(self, world: World, x: float, y: float, bearing_rad: float) -> float:
        """Nearest surface in the cone (m), inf when nothing within max_cm (cacheable)."""
        cos, sin = math.cos, math.sin
        # cone_distance(x, y, [bearing_rad + o for o in offsets], ...) with its rays' cos and
        # sin taken here: one list instead of two, the same floats
        dirs = [(cos(b := bearing_rad + o), sin(b)) for o in self._offsets]
        return world.cone_distance_dirs(x, y, dirs, self._max_m)

    def measure(self, echo_m: float, terrain: Terrain, rng: random.Random) -> int | None:
        """Distance in cm (min_cm..max_cm) with noise and dropouts, or None for no echo."""
        dropout = terrain.range_dropout
        if dropout > 0.0 and rng.random() < dropout:
            return None
        if math.isinf(echo_m):
            return None
        cm = echo_m * 100.0
        sigma = terrain.range_noise_cm
        if sigma > 0.0:
            cm += rng.gauss(0.0, sigma)
        if cm > self._max_cm:
            return None
        reading, least = round(cm), self._min_cm
        return reading if reading > least else least  # max(min_cm, reading), written out
