"""The 2-D world: arena, obstacles and lamps, with the geometry queries the sensors need.

Frame: x north, y east (metres), headings clockwise from north — the same frame as ArduPilot's
LOCAL_POSITION_NED and yaw, so no conversion happens between world and telemetry.
Everything is plain floats in tuples: the sensors query this every few ticks and a campaign
runs the world thousands of times faster than real time, so per-call allocation matters more
than vectorisation for a dozen obstacles.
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
# collides()'s per-radius tables: circles (x, y, lim²), obstacle segments (x1, y1, dx, dy,
# mid x, mid y, lim², length²) and boxes (x, y, half diagonal², corners)
ContactLimits = tuple[
    list[tuple[float, float, float]],
    list[tuple[float, float, float, float, float, float, float, float]],
    list[tuple[float, float, float, list[tuple[float, float]]]],
]
_MAX_CONTACT_RADII = 8  # distinct radii whose tables are kept (the rover uses two)

_EPS = 1e-12
_NEG_EPS = -_EPS
# far above the few ulps by which |den| can exceed a segment's length
_REACH_SLACK = 1.0 + 1e-9


class World:
    """Static geometry with ray casting, line-of-sight and contact tests."""

    def __init__(self, arena: Arena, obstacles: list[Obstacle], lamps: list[Lamp]) -> None:
        self.arena = arena
        self.obstacles = list(obstacles)
        self.lamps = list(lamps)
        self._circles: list[tuple[float, float, float]] = []
        # segments as (x1, y1, dx, dy); the arena's four walls come first
        a = arena
        corners = [(a.x_min, a.y_min), (a.x_max, a.y_min), (a.x_max, a.y_max), (a.x_min, a.y_max)]
        self._segments: list[tuple[float, float, float, float]] = []
        self._add_polygon(corners)
        self._opaque_from = len(self._segments)
        for ob in obstacles:
            if isinstance(ob, Circle):
                self._circles.append((ob.x, ob.y, ob.radius))
            elif isinstance(ob, Box):
                self._add_polygon(ob.corners())
            elif isinstance(ob, Wall):
                if not ob.transparent:
                    self._segments.append((ob.x1, ob.y1, ob.x2 - ob.x1, ob.y2 - ob.y1))
            else:
                raise TypeError(f"unknown obstacle {ob!r}; expected Circle, Box or Wall")
        # transparent walls go last: solid for contact and ultrasound, skipped for light
        self._n_opaque = len(self._segments)
        for ob in obstacles:
            if isinstance(ob, Wall) and ob.transparent:
                self._segments.append((ob.x1, ob.y1, ob.x2 - ob.x1, ob.y2 - ob.y1))
        # the segments that can cast a lamp's shadow: the arena walls never sit between two
        # points inside it, and transparent walls pass light
        self._shadow_segments = self._segments[self._opaque_from : self._n_opaque]
        # the ray cast's circles with their radius squared (x, y, r * r)
        self._ray_circles = [(cx, cy, r * r) for cx, cy, r in self._circles]
        # the ray cast's segments: (x1, y1, dx, dy, reach), reach being the length enlarged
        # past any rounding of the ray tests' denominators (one tuple read per segment)
        self._ray_segments = [
            (sx, sy, ex, ey, math.hypot(ex, ey) * _REACH_SLACK) for sx, sy, ex, ey in self._segments
        ]
        # contact tests: obstacle segments with a bounding circle (mid x, mid y, half length)
        self._contact_segments = [
            (sx, sy, ex, ey, sx + ex / 2, sy + ey / 2, math.hypot(ex, ey) / 2, ex * ex + ey * ey)
            for sx, sy, ex, ey in self._segments[self._opaque_from :]
        ]
        self._box_polygons = [
            (ob.x, ob.y, math.hypot(ob.length, ob.width) / 2, ob.corners())
            for ob in obstacles
            if isinstance(ob, Box)
        ]
        # collides()'s squared contact limits per disc radius (the rover asks with two)
        self._contact_limits: dict[float, ContactLimits] = {}

    def _add_polygon(self, pts: list[tuple[float, float]]) -> None:
        for i, (x1, y1) in enumerate(pts):
            x2, y2 = pts[(i + 1) % len(pts)]
            self._segments.append((x1, y1, x2 - x1, y2 - y1))

    # --- queries --------------------------------------------------------------------------

    def ray_distance(self, ox: float, oy: float, bearing_rad: float, max_m: float) -> float:
        """Distance from (ox, oy) along `bearing_rad` to the first surface; inf beyond max_m."""
        return self.cone_distance(ox, oy, (bearing_rad,), max_m)

    def cone_distance(
        self, ox: float, oy: float, bearings_rad: Sequence[float], max_m: float
    ) -> float:
        """The nearest surface along any of the rays from (ox, oy); inf beyond max_m.

        Exactly min(ray_distance(...) for each bearing): every ray's hit is computed with the
        same float operations; what the rays share (the offsets to each obstacle) is computed
        once, and one running best serves them all, since only the minimum is wanted."""
        cos, sin = math.cos, math.sin
        return self.cone_distance_dirs(ox, oy, [(cos(b), sin(b)) for b in bearings_rad], max_m)

    def cone_distance_dirs(
        self, ox: float, oy: float, dirs: Sequence[tuple[float, float]], max_m: float
    ) -> float:
        """cone_distance with each ray given as (cos bearing, sin bearing), for a caller that
        works the bearings out as it makes them."""
        best = max_m
        hit = False
        neg_eps, eps = _NEG_EPS, _EPS
        for cx, cy, r2 in self._ray_circles:
            fx, fy = ox - cx, oy - cy
            c = fx * fx + fy * fy - r2
            for dx, dy in dirs:
                b = fx * dx + fy * dy
                disc = b * b - c
                if disc < 0.0:
                    continue
                sq = math.sqrt(disc)
                t = -b - sq
                if t < 0.0:
                    t = -b + sq if c < 0.0 else -1.0  # inside the circle: hit the far side
                if 0.0 <= t < best:
                    best, hit = t, True
        for sx, sy, ex, ey, reach in self._ray_segments:
            qx, qy = sx - ox, sy - oy
            along = qx * ey - qy * ex  # t's numerator: the same for every ray
            lim = best * reach  # (-best) * reach is exactly -lim: rounding is sign-symmetric
            if not -lim < along < lim:
                # the segment's line is at least `best` away (|along| = distance x length, and
                # |den| <= length): every ray's |t| >= best, so none could be accepted below
                continue
            for dx, dy in dirs:
                den = dx * ey - dy * ex
                if neg_eps < den < eps:
                    continue
                t = along / den
                if t < 0.0 or t >= best:
                    continue
                u = (qx * dy - qy * dx) / den
                if 0.0 <= u <= 1.0:
                    best, hit = t, True
        return best if hit else math.inf

    def line_blocked(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """True when an obstacle lies between the two points (lamp shadows)."""
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        if length < _EPS:
            return False
        length2 = length * length
        for cx, cy, r2 in self._ray_circles:
            t = ((cx - ax) * dx + (cy - ay) * dy) / length2
            t = t if t > 0.0 else 0.0  # min(1.0, max(0.0, t)), written out
            t = t if t < 1.0 else 1.0
            px, py = ax + t * dx - cx, ay + t * dy - cy
            if px * px + py * py < r2:
                return True
        for sx, sy, ex, ey in self._shadow_segments:
            den = dx * ey - dy * ex
            if _NEG_EPS < den < _EPS:
                continue
            qx, qy = sx - ax, sy - ay
            t = (qx * ey - qy * ex) / den
            if not 0.0 < t < 1.0:
                continue  # u is only needed when t is inside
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
        limits = self._contact_limits.get(radius)
        if limits is None:
            limits = self._limits_for(radius)
        circles, segments, boxes = limits
        for cx, cy, lim2 in circles:
            dx, dy = x - cx, y - cy
            if dx * dx + dy * dy < lim2:
                return True
        r2 = radius * radius
        for sx, sy, ex, ey, mx, my, lim2, seg2 in segments:
            dx, dy = x - mx, y - my
            if dx * dx + dy * dy > lim2:
                continue  # bounding-circle reject: the common case, and cheap
            t = 0.0 if seg2 < _EPS else ((x - sx) * ex + (y - sy) * ey) / seg2
            t = 1.0 if t > 1.0 else (0.0 if t < 0.0 else t)
            px, py = sx + t * ex - x, sy + t * ey - y
            if px * px + py * py < r2:
                return True
        for mx, my, reach2, poly in boxes:
            dx, dy = x - mx, y - my
            if dx * dx + dy * dy < reach2 and _inside_polygon(x, y, poly):
                return True
        return False

    def _limits_for(self, radius: float) -> ContactLimits:
        """collides()'s tables for one disc radius: each limit squared as the plain test
        squares it, lim = reach + radius then lim * lim (the same floats, worked out once)."""
        circles = [(cx, cy, (r + radius) * (r + radius)) for cx, cy, r in self._circles]
        segments = [
            (sx, sy, ex, ey, mx, my, (reach + radius) * (reach + radius), seg2)
            for sx, sy, ex, ey, mx, my, reach, seg2 in self._contact_segments
        ]
        boxes = [(mx, my, reach * reach, poly) for mx, my, reach, poly in self._box_polygons]
        limits = (circles, segments, boxes)
        if len(self._contact_limits) >= _MAX_CONTACT_RADII:
            self._contact_limits.clear()  # a caller sweeping radii: keep the table bounded
        self._contact_limits[radius] = limits
        return limits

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
