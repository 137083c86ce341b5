"""The sensor path's fast forms give exactly the plain computation's floats.

- Rangefinder.echo_m takes each ray's cos and sin itself (World.cone_distance_dirs): equal to
  World.cone_distance over the bearings, on every mission's world.
- The simulator's sensor bearing multiplies by pi/180 instead of calling math.radians.
"""

from __future__ import annotations

import math
import random

import pytest

from sitl.config import load_config
from sitl.missions import list_missions, load_mission
from sitl.sensors import Rangefinder
from sitl.simulator import _RAD_PER_DEG

POSES_PER_MISSION = 300
ANGLES = 2000


@pytest.mark.parametrize("name", list_missions())
def test_echo_m_equals_cone_distance_over_the_bearings(name: str) -> None:
    world = load_mission(name).build_world()
    rf = Rangefinder(load_config().rangefinder)
    a = world.arena
    rng = random.Random(name)
    hits = 0
    for i in range(POSES_PER_MISSION):
        x, y = rng.uniform(a.x_min, a.x_max), rng.uniform(a.y_min, a.y_max)
        bearing = (i % 4) * math.pi / 2 if i % 5 == 0 else rng.uniform(-10.0, 10.0)
        bearings = [bearing + o for o in rf._offsets]
        want = world.cone_distance(x, y, bearings, rf._max_m)
        got = rf.echo_m(world, x, y, bearing)
        assert got == want or (math.isinf(got) and math.isinf(want))
        hits += not math.isinf(want)
    assert hits > POSES_PER_MISSION // 10


def test_degrees_to_radians_product_is_math_radians() -> None:
    rng = random.Random(7)
    angles = [rng.uniform(-720.0, 720.0) for _ in range(ANGLES)] + [0.0, -0.0, 45.0, 315.0]
    angles += [k * 45.0 for k in range(9)] + [k / 2.7777777777777777 for k in range(0, 1000, 7)]
    for a in angles:
        assert a * _RAD_PER_DEG == math.radians(a)
