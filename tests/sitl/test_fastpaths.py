"""The simulator's fast paths must give exactly what the plain computation gives.

Packing from constructor arguments (sitl.link.Packer) against pymavlink's own pack(), and the
shared-term cone ray cast (World.cone_distance) against a plain per-ray cast, bit for bit.
"""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.link import Packer, frame_v2
from sitl.missions import list_missions, load_mission

POSES_PER_MISSION = 400
RANGE_M = 2.55
CONE_OFFSETS_RAD = (-math.radians(12.0), 0.0, math.radians(12.0))

MESSAGES = [
    (mav.MAVLink_attitude_message, (123, 0.0, -0.0, 1.5, 0.0, 0.0, -0.25)),
    (mav.MAVLink_named_value_float_message, (77, b"LIGHT", 612.0)),
    (mav.MAVLink_distance_sensor_message, (5, 3, 255, 100, 1, 0, 0, 0, 0.0, 0.0, [0.0] * 4, 0)),
    (mav.MAVLink_distance_sensor_message, (5, 3, 255, 0, 1, 0, 0, 0)),  # extensions defaulted
    (
        mav.MAVLink_battery_status_message,
        (0, 0, 0, 32767, [8300] + [65535] * 9, 40, 12, -1, 99),
    ),
    (mav.MAVLink_sys_status_message, (1, 2, 3, 100, 8300, 40, 99, 0, 0, 0, 0, 0, 0)),
    (mav.MAVLink_servo_output_raw_message, (10**9, 0, *range(1000, 1016))),
    (mav.MAVLink_statustext_message, (4, b"target not received last 3secs, stopping", 0, 0)),
]


@pytest.mark.parametrize(("cls", "args"), MESSAGES, ids=lambda v: getattr(v, "msgname", ""))
def test_packer_frames_equal_pymavlink_pack(cls: type, args: tuple) -> None:
    out = Packer(cls)(*args)
    for seq in (0, 200):
        encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        encoder.seq = seq
        assert frame_v2(out, seq, 1, 1) == cls(*args).pack(encoder)
    assert out.message().get_type() == cls.msgname


def test_packer_rejects_a_wrong_argument_count() -> None:
    with pytest.raises(TypeError):
        Packer(mav.MAVLink_attitude_message)(1, 2.0)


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
