"""The 2-D world: arena, obstacles and lamps, with the geometry queries the sensors need.

Frame: x north, y east (metres), headings clockwise from north — the same frame as ArduPilot's
LOCAL_POSITION_NED and yaw, so no conversion happens between world and telemetry.
Obstacles are kept as plain float tuples (circles and line segments): a world holds a dozen
of them, and every query is a loop over those few.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Circle:
    """A round obstacle (a post, a tree trunk, a rock)."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class Box:
    """A rectangular obstacle centred at (x, y), `length` along `yaw_deg`, `width` across."""

    x: float
    y: float
    length: float
    width: float
    yaw_deg: float = 0.0

    def corners(self) -> list[tuple[float, float]]:
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        hl, hw = self.length / 2.0, self.width / 2.0
        pts = [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)]
        return [(self.x + a * c - b * s, self.y + a * s + b * c) for a, b in pts]


@dataclass(frozen=True)
class Wall:
    """A thin straight wall from (x1, y1) to (x2, y2); a transparent one (glass, a mesh fence)
    stops the rover and the ultrasound but lets the light through."""

    x1: float
    y1: float
    x2: float
    y2: float
    transparent: bool = False


@dataclass(frozen=True)
class Lamp:
    """A point light: reading += intensity / distance² (sensor counts at 1 m, on axis)."""

    x: float
    y: float
    intensity: float


@dataclass(frozen=True)
class Arena:
    """The walled rectangle the rover lives in."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float


Obstacle = Circle | Box | Wall

_EPS = 1e-12


class World:
    """Static geometry with ray casting, line-of-sight and contact tests."""

    def __init__(self, arena: Arena, obstacles: list[Obstacle], lamps: list[Lamp]) -> None:
        self.arena = arena
        self.obstacles = list(obstacles)
        self.lamps = list(lamps)
        self._circles: list[tuple[float, float, float]] = []
        # segments as (x1, y1, dx, dy): the arena's four walls, the opaque obstacles' edges,
        # then the transparent walls (solid for contact and ultrasound, skipped for light)
        a = arena
        corners = [(a.x_min, a.y_min), (a.x_max, a.y_min), (a.x_max, a.y_max), (a.x_min, a.y_max)]
        self._segments: list[tuple[float, float, float, float]] = []
        self._add_polygon(corners)
        self._opaque_from = len(self._segments)
        self._boxes: list[list[tuple[float, float]]] = []
        for ob in obstacles:
            if isinstance(ob, Circle):
                self._circles.append((ob.x, ob.y, ob.radius))
            elif isinstance(ob, Box):
                self._boxes.append(ob.corners())
                self._add_polygon(ob.corners())
            elif isinstance(ob, Wall):
                if not ob.transparent:
                    self._segments.append((ob.x1, ob.y1, ob.x2 - ob.x1, ob.y2 - ob.y1))
            else:
                raise TypeError(f"unknown obstacle {ob!r}; expected Circle, Box or Wall")
        n_opaque = len(self._segments)
        for ob in obstacles:
            if isinstance(ob, Wall) and ob.transparent:
                self._segments.append((ob.x1, ob.y1, ob.x2 - ob.x1, ob.y2 - ob.y1))
        # what can touch the rover inside the arena (its walls are tested as bounds)
        self._obstacle_segments = self._segments[self._opaque_from :]
        # what can cast a lamp's shadow: the arena walls never sit between two points inside
        # it, and transparent walls pass light
        self._shadow_segments = self._segments[self._opaque_from : n_opaque]

    def _add_polygon(self, pts: list[tuple[float, float]]) -> None:
        for i, (x1, y1) in enumerate(pts):
            x2, y2 = pts[(i + 1) % len(pts)]
            self._segments.append((x1, y1, x2 - x1, y2 - y1))

    # --- queries --------------------------------------------------------------------------

    def ray_distance(self, ox: float, oy: float, bearing_rad: float, max_m: float) -> float:
        """Distance from (ox, oy) along `bearing_rad` to the first surface; inf beyond max_m."""
        dx, dy = math.cos(bearing_rad), math.sin(bearing_rad)
        best, hit = max_m, False
        for cx, cy, r in self._circles:
            # |f + t d|^2 = r^2 with |d| = 1: t^2 + 2bt + c = 0
            fx, fy = ox - cx, oy - cy
            b = fx * dx + fy * dy
            c = fx * fx + fy * fy - r * r
            disc = b * b - c
            if disc < 0.0:
                continue
            sq = math.sqrt(disc)
            t = -b - sq
            if t < 0.0:
                t = -b + sq if c < 0.0 else -1.0  # inside the circle: hit the far side
            if 0.0 <= t < best:
                best, hit = t, True
        for sx, sy, ex, ey in self._segments:
            den = dx * ey - dy * ex
            if -_EPS < den < _EPS:
                continue  # parallel to the ray
            qx, qy = sx - ox, sy - oy
            t = (qx * ey - qy * ex) / den  # along the ray
            if t < 0.0 or t >= best:
                continue
            u = (qx * dy - qy * dx) / den  # along the segment
            if 0.0 <= u <= 1.0:
                best, hit = t, True
        return best if hit else math.inf

    def cone_distance(
        self, ox: float, oy: float, bearings_rad: Sequence[float], max_m: float
    ) -> float:
        """The nearest surface along any of the rays from (ox, oy); inf beyond max_m."""
        return min(self.ray_distance(ox, oy, b, max_m) for b in bearings_rad)

    def line_blocked(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """True when an obstacle lies between the two points (lamp shadows)."""
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        if length < _EPS:
            return False
        for cx, cy, r in self._circles:
            t = ((cx - ax) * dx + (cy - ay) * dy) / (length * length)
            t = min(1.0, max(0.0, t))
            px, py = ax + t * dx - cx, ay + t * dy - cy
            if px * px + py * py < r * r:
                return True
        for sx, sy, ex, ey in self._shadow_segments:
            den = dx * ey - dy * ex
            if -_EPS < den < _EPS:
                continue
            qx, qy = sx - ax, sy - ay
            t = (qx * ey - qy * ex) / den
            if not 0.0 < t < 1.0:
                continue
            u = (qx * dy - qy * dx) / den
            if 0.0 <= u <= 1.0:
                return True
        return False

    def collides(self, x: float, y: float, radius: float) -> bool:
        """True when a disc of `radius` at (x, y) touches an obstacle or leaves the arena."""
        a = self.arena
        if x - radius < a.x_min or x + radius > a.x_max:
            return True
        if y - radius < a.y_min or y + radius > a.y_max:
            return True
        for cx, cy, r in self._circles:
            dx, dy, lim = x - cx, y - cy, r + radius
            if dx * dx + dy * dy < lim * lim:
                return True
        for sx, sy, ex, ey in self._obstacle_segments:
            # the segment's nearest point to (x, y)
            seg2 = ex * ex + ey * ey
            t = 0.0 if seg2 < _EPS else ((x - sx) * ex + (y - sy) * ey) / seg2
            t = min(1.0, max(0.0, t))
            px, py = sx + t * ex - x, sy + t * ey - y
            if px * px + py * py < radius * radius:
                return True
        return any(_inside_polygon(x, y, corners) for corners in self._boxes)

    def nearest_lamp(self, x: float, y: float) -> tuple[Lamp | None, float]:
        """The closest lamp and its distance (None, inf when the world has none)."""
        best: Lamp | None = None
        best_d = math.inf
        for lamp in self.lamps:
            d = math.hypot(lamp.x - x, lamp.y - y)
            if d < best_d:
                best, best_d = lamp, d
        return best, best_d


def _inside_polygon(x: float, y: float, pts: list[tuple[float, float]]) -> bool:
    inside = False
    n = len(pts)
    for i in range(n):
        x1, y1 = pts[i]
        x2, y2 = pts[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < (x2 - x1) * (y - y1) / (y2 - y1 + _EPS) + x1:
            inside = not inside
    return inside
