"""The world's geometry against figures worked out by hand: echoes, shadows and contacts."""

from __future__ import annotations

import math

import pytest

from sitl.world import Arena, Box, Circle, Lamp, Wall, World

ARENA = Arena(0.0, 10.0, -5.0, 5.0)
NORTH, EAST = 0.0, math.pi / 2  # bearings: x north, y east


@pytest.fixture
def world() -> World:
    return World(
        ARENA,
        [
            Circle(5.0, 0.0, 1.0),
            Box(2.0, 3.0, 1.0, 1.0),  # corners at x 1.5..2.5, y 2.5..3.5
            Wall(8.0, -4.0, 8.0, -2.0, transparent=True),
        ],
        [Lamp(9.0, 0.0, 100.0)],
    )


def test_a_ray_stops_at_the_nearest_surface(world: World) -> None:
    assert world.ray_distance(1.0, 0.0, NORTH, 20.0) == pytest.approx(3.0)  # the circle
    assert world.ray_distance(5.0, 0.0, NORTH, 20.0) == pytest.approx(1.0)  # inside: far side
    assert world.ray_distance(2.0, 0.0, EAST, 20.0) == pytest.approx(2.5)  # the box's face
    assert world.ray_distance(2.0, 4.0, NORTH, 20.0) == pytest.approx(8.0)  # the arena wall
    assert world.ray_distance(7.0, -3.0, NORTH, 20.0) == pytest.approx(1.0)  # glass echoes
    assert world.ray_distance(2.0, 4.0, NORTH, 5.0) == math.inf  # beyond the range


def test_a_cone_echoes_from_its_nearest_ray(world: World) -> None:
    # from (1, 1.5): straight north misses the circle, the ray 0.3 rad to the west meets it
    rays = [NORTH - 0.3, NORTH, NORTH + 0.3]
    nearest = world.ray_distance(1.0, 1.5, NORTH - 0.3, 20.0)
    assert nearest < world.ray_distance(1.0, 1.5, NORTH, 20.0)
    assert world.cone_distance(1.0, 1.5, rays, 20.0) == nearest


def test_light_is_blocked_by_solid_obstacles_only(world: World) -> None:
    assert world.line_blocked(1.0, 0.0, 9.0, 0.0)  # the circle
    assert world.line_blocked(2.0, 1.0, 2.0, 4.8)  # the box
    assert not world.line_blocked(7.0, -3.0, 9.0, -3.0)  # through the glass
    assert not world.line_blocked(1.0, -3.0, 9.0, -3.0)  # beside everything
    assert not world.line_blocked(3.0, 3.0, 3.0, 3.0)  # no distance at all


@pytest.mark.parametrize(
    ("x", "y", "touches"),
    [
        (3.9, 0.0, True),  # 1.1 m from the circle's centre: within 1 m + 0.2 m
        (3.7, 0.0, False),
        (2.0, 2.35, True),  # 0.15 m from the box's west face
        (2.0, 2.25, False),
        (7.85, -3.0, True),  # the glass wall stops the rover
        (0.1, 0.0, True),  # leaving the arena
        (1.0, -4.0, False),
    ],
)
def test_a_disc_touches_what_is_within_its_radius(
    world: World, x: float, y: float, touches: bool
) -> None:
    assert world.collides(x, y, 0.2) is touches
