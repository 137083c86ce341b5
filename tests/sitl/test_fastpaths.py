"""The simulator's fast paths must give exactly what the plain computation gives: the
shared-term cone ray cast (World.cone_distance) against a plain per-ray cast, bit for bit.
"""

from __future__ import annotations

import math
import random

import pytest

from sitl.missions import list_missions, load_mission

POSES_PER_MISSION = 400
RANGE_M = 2.55
CONE_OFFSETS_RAD = (-math.radians(12.0), 0.0, math.radians(12.0))


def _plain_ray(world, ox: float, oy: float, bearing: float, max_m: float) -> float:
    """The straightforward per-ray cast (one ray, every obstacle, no shared terms)."""
    dx, dy = math.cos(bearing), math.sin(bearing)
    best, hit = max_m, False
    for cx, cy, r in world._circles:
        fx, fy = ox - cx, oy - cy
        b = fx * dx + fy * dy
        c = fx * fx + fy * fy - r * r
        disc = b * b - c
        if disc < 0.0:
            continue
        sq = math.sqrt(disc)
        t = -b - sq
        if t < 0.0:
            t = -b + sq if c < 0.0 else -1.0
        if 0.0 <= t < best:
            best, hit = t, True
    for sx, sy, ex, ey in world._segments:
        den = dx * ey - dy * ex
        if -1e-12 < den < 1e-12:
            continue
        qx, qy = sx - ox, sy - oy
        t = (qx * ey - qy * ex) / den
        if t < 0.0 or t >= best:
            continue
        u = (qx * dy - qy * dx) / den
        if 0.0 <= u <= 1.0:
            best, hit = t, True
    return best if hit else math.inf


@pytest.mark.parametrize("name", list_missions())
def test_cone_distance_is_the_minimum_of_plain_rays_exactly(name: str) -> None:
    mission = load_mission(name)
    world = mission.build_world()
    a = world.arena
    rng = random.Random(name)
    hits = 0
    for i in range(POSES_PER_MISSION):
        x, y = rng.uniform(a.x_min, a.x_max), rng.uniform(a.y_min, a.y_max)
        # every 8th pose looks exactly along an axis (parallel rays to the walls)
        bearing = (i // 8 % 4) * math.pi / 2 if i % 8 == 0 else rng.uniform(0.0, math.tau)
        bearings = [bearing + o for o in CONE_OFFSETS_RAD]
        want = min(_plain_ray(world, x, y, b, RANGE_M) for b in bearings)
        assert world.cone_distance(x, y, bearings, RANGE_M) == want
        assert world.ray_distance(x, y, bearing, RANGE_M) == _plain_ray(
            world, x, y, bearing, RANGE_M
        )
        hits += not math.isinf(want)
    assert hits > POSES_PER_MISSION // 10  # the poses did meet walls and obstacles
