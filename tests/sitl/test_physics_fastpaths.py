"""The per-tick physics and sensing fast paths give exactly what the plain code gives.

Each oracle below is the straightforward computation (builtin clamps, math.radians,
math.degrees, wrap_pi, a fresh curve bisection) that the simulator's per-tick code writes
out; the fast path must match it bit for bit (floats compared by their bits, so -0.0 and
NaN count) and draw the same random numbers in the same order.
"""

from __future__ import annotations

import bisect
import math
import random
import struct

import pytest

import sitl.world as world_module
from sitl.autopilot import GUIDED, GuidedTarget, wrap_pi
from sitl.config import load_config
from sitl.environments import load_environment
from sitl.missions import list_missions, load_mission
from sitl.sensors import LightSensor, Rangefinder
from sitl.simulator import Simulator
from sitl.vehicle import _DEG_PER_RAD, _RAD_PER_DEG, Battery, RoverBody

SAMPLES = 20_000
TICK_S = 0.02
TERRAINS = ("indoor", "grassland", "sandy_river_bank")
DEMAND_SPEED_MPS = 2.0  # beyond max_speed_mps both ways: the clamps are exercised
DEMAND_RATE_RADPS = 3.0
NEAR_SURFACE_M = 0.2


def bits(x: float) -> bytes:
    """The float's IEEE-754 bits: equality that tells -0.0 from 0.0 and matches NaN."""
    return struct.pack("<d", x)


def _special_floats() -> list[float]:
    return [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e308, -1e308, math.inf, -math.inf, math.nan]


def test_radian_factors_equal_math_radians_and_degrees() -> None:
    rng = random.Random("factors")
    xs = [rng.uniform(-1e4, 1e4) for _ in range(SAMPLES)]
    xs += [rng.gauss(0.0, 1.0) for _ in range(SAMPLES)] + _special_floats()
    for x in xs:
        assert bits(x * _RAD_PER_DEG) == bits(math.radians(x))
        assert bits(x * _DEG_PER_RAD) == bits(math.degrees(x))


# --- rover body ---------------------------------------------------------------------------


def _plain_body_step(b: RoverBody, dt, speed, turn_rate, terrain, world, rng) -> None:
    """RoverBody.step with builtin clamps, math.radians and math.sqrt per tick."""
    cfg = b.cfg
    v = max(-cfg.max_speed_mps, min(cfg.max_speed_mps, speed)) * terrain.traction
    want = turn_rate * terrain.turn_traction
    if cfg.frame != "skid":
        limit = abs(v) * math.tan(math.radians(cfg.max_steer_deg)) / cfg.wheelbase_m
        want = max(-limit, min(limit, want))
    dw = math.radians(cfg.turn_accel_dps2) * dt
    b.turn_rate += max(-dw, min(dw, want - b.turn_rate))
    b.speed = v
    if v == 0.0 and b.turn_rate == 0.0:
        return
    h = b.heading + b.turn_rate * dt
    if terrain.heading_noise_dps > 0.0:
        h += math.radians(rng.gauss(0.0, terrain.heading_noise_dps)) * math.sqrt(dt)
    b.heading = h % math.tau
    if v == 0.0:
        return
    nx = b.x + v * math.cos(b.heading) * dt
    ny = b.y + v * math.sin(b.heading) * dt
    if world.collides(nx, ny, cfg.body_radius_m):
        b.speed = 0.0
        if not b.in_contact:
            b.contacts += 1
            b.in_contact = True
        return
    if b.in_contact and not world.collides(nx, ny, cfg.body_radius_m + cfg.contact_release_m):
        b.in_contact = False
    b.distance_m += abs(v) * dt
    b.x, b.y = nx, ny


def _body_state(b: RoverBody) -> tuple:
    floats = (b.x, b.y, b.heading, b.speed, b.turn_rate, b.distance_m)
    return (*map(bits, floats), b.contacts, b.in_contact)


@pytest.mark.parametrize("frame", ["skid", "ackermann"])
@pytest.mark.parametrize("terrain_name", TERRAINS)
def test_body_step_equals_the_plain_step(frame: str, terrain_name: str) -> None:
    cfg = load_config(overrides={"rover": {"frame": frame}}).rover
    terrain = load_environment(terrain_name)
    world = load_mission("indoor").build_world()
    fast, plain = RoverBody(cfg, 0.0, 0.0, 90.0), RoverBody(cfg, 0.0, 0.0, 90.0)
    rng_fast, rng_plain = random.Random(terrain_name), random.Random(terrain_name)
    script = random.Random(frame)
    speed = rate = 0.0
    for i in range(SAMPLES // 4):
        if i % 25 == 0:  # a new command every half second; some stop, some only turn
            speed = script.choice([0.0, -0.0, script.uniform(-1, 1) * DEMAND_SPEED_MPS])
            rate = script.choice([0.0, script.uniform(-1, 1) * DEMAND_RATE_RADPS])
        fast.step(TICK_S, speed, rate, terrain, world, rng_fast)
        _plain_body_step(plain, TICK_S, speed, rate, terrain, world, rng_plain)
        assert _body_state(fast) == _body_state(plain)
    assert rng_fast.random() == rng_plain.random()  # the same draws were made
    assert fast.contacts > 0  # the walk did reach the walls and obstacles


# --- battery ------------------------------------------------------------------------------


def _plain_open_circuit(b: Battery, charge: float) -> float:
    soc = [p[0] for p in b.cfg.ocv_curve]
    ocv = [p[1] for p in b.cfg.ocv_curve]
    c = min(max(charge, soc[0]), soc[-1])
    i = min(max(bisect.bisect_right(soc, c), 1), len(soc) - 1)
    f = (c - soc[i - 1]) / (soc[i] - soc[i - 1])
    return (ocv[i - 1] + f * (ocv[i] - ocv[i - 1])) * b.cfg.cells


def test_open_circuit_on_the_cached_segment_equals_a_fresh_lookup() -> None:
    battery = Battery(load_config().battery)
    soc = [p[0] for p in battery.cfg.ocv_curve]
    rng = random.Random("ocv")
    falling = [1.0 - i / SAMPLES for i in range(SAMPLES + 1)]  # a whole discharge
    jumps = [rng.uniform(-0.1, 1.1) for _ in range(SAMPLES)]  # any order, beyond the ends
    edges = [s + d for s in soc for d in (-1e-12, -0.0, 0.0, 1e-12)]
    for charge in falling + jumps + edges + [-0.0, 5e-324, math.inf, -math.inf, math.nan]:
        battery.charge = charge
        assert bits(battery._open_circuit()) == bits(_plain_open_circuit(battery, charge))


def _plain_current(b: Battery, speed: float, turn_rate: float, servo: bool) -> float:
    return (
        b.cfg.idle_current_a
        + b.cfg.drive_current_a_per_mps * abs(speed)
        + b.cfg.turn_current_a_per_dps * abs(math.degrees(turn_rate))
        + (b.cfg.servo_current_a if servo else 0.0)
    )


def test_battery_step_equals_the_plain_drain() -> None:
    battery = Battery(load_config().battery)
    rng = random.Random("drain")
    charge = battery.charge
    for i in range(SAMPLES):
        speed = rng.choice([0.0, -0.0, rng.uniform(-1.5, 1.5)])
        rate = rng.choice([0.0, -0.0, rng.uniform(-2.0, 2.0)])
        servo = i % 7 == 0
        battery.step(TICK_S, speed, rate, servo)
        current = _plain_current(battery, speed, rate, servo)
        charge = max(0.0, charge - current * TICK_S / 3.6 / battery.cfg.capacity_mah)
        assert bits(battery.current_a) == bits(current)
        assert bits(battery.charge) == bits(charge)


# --- sensors and guidance -----------------------------------------------------------------


def _plain_lamp_counts(sensor: LightSensor, world, x: float, y: float, bearing: float) -> float:
    total = 0.0
    half = math.radians(sensor.cfg.window_half_angle_deg)
    for lamp in world.lamps:
        dx, dy = lamp.x - x, lamp.y - y
        off = abs((math.atan2(dy, dx) - bearing + math.pi) % math.tau - math.pi)
        if off >= half or world.line_blocked(x, y, lamp.x, lamp.y):
            continue
        gain = 0.5 * (1.0 + math.cos(math.pi * off / half))
        total += lamp.intensity * gain / max(dx * dx + dy * dy, sensor.cfg.min_distance_m**2)
    return total


@pytest.mark.parametrize("name", list_missions())
def test_lamp_counts_equal_the_plain_sum(name: str) -> None:
    world = load_mission(name).build_world()
    sensor = LightSensor(load_config().light_sensor)
    a, rng = world.arena, random.Random(name)
    for _ in range(SAMPLES // 10):
        x, y = rng.uniform(a.x_min, a.x_max), rng.uniform(a.y_min, a.y_max)
        if rng.random() < 0.1 and world.lamps:  # right at a lamp: the distance clip
            lamp = rng.choice(world.lamps)
            x, y = lamp.x + rng.uniform(-0.2, 0.2), lamp.y + rng.uniform(-0.2, 0.2)
        b = rng.uniform(-math.tau, 2 * math.tau)
        assert bits(sensor.lamp_counts(world, x, y, b)) == bits(
            _plain_lamp_counts(sensor, world, x, y, b)
        )


def test_light_measure_equals_the_builtin_clamp() -> None:
    sensor = LightSensor(load_config().light_sensor)
    top = sensor.cfg.max_counts
    for name in TERRAINS:
        terrain = load_environment(name)
        rng_fast, rng_plain, rng = random.Random(name), random.Random(name), random.Random(1)
        for _ in range(SAMPLES // 4):
            lamps = rng.choice([0.0, rng.uniform(-100.0, 1.5 * top), top - terrain.ambient_counts])
            total = terrain.ambient_counts + lamps
            if terrain.light_noise_counts > 0.0:
                total += rng_plain.gauss(0.0, terrain.light_noise_counts)
            want = max(0, min(top, round(total)))
            got = sensor.measure(lamps, terrain, rng_fast)
            assert (type(got), got) == (type(want), want)


def test_heading_guidance_equals_wrap_pi_and_the_deadband() -> None:
    sim = Simulator(load_mission("indoor"), seed=0)
    ap = sim.autopilot
    ap.mode = GUIDED
    rng = random.Random("guidance")
    deadband = ap._deadband
    for _ in range(SAMPLES):
        sim.body.heading = rng.uniform(0.0, math.tau)
        target = rng.choice([rng.uniform(-4 * math.pi, 4 * math.pi), sim.body.heading])
        if rng.random() < 0.1:  # just at the deadband's edges
            target = sim.body.heading + rng.choice([-1, 1]) * deadband * rng.choice([1, 1 + 1e-15])
        t = GuidedTarget("heading", speed=0.5, heading=target)
        err = wrap_pi(target - sim.body.heading)
        want = 0.0 if -deadband < err < deadband else ap._gain * err
        speed, rate = ap._guidance(t)
        assert speed == 0.5 and bits(rate) == bits(want)


def test_range_measure_equals_the_builtin_clamp() -> None:
    cfg = load_config().rangefinder
    sensor = Rangefinder(cfg)
    for name in (*TERRAINS, "concrete_night"):
        terrain = load_environment(name)
        rng_fast, rng_plain, rng = random.Random(name), random.Random(name), random.Random(2)
        for _ in range(SAMPLES // 4):
            echo = rng.choice([math.inf, 0.0, 0.02, rng.uniform(0.0, 2.6), cfg.max_cm / 100.0])
            want: int | None = None
            dropped = terrain.range_dropout > 0.0 and rng_plain.random() < terrain.range_dropout
            if not dropped and not math.isinf(echo):
                cm = echo * 100.0
                if terrain.range_noise_cm > 0.0:
                    cm += rng_plain.gauss(0.0, terrain.range_noise_cm)
                want = None if cm > cfg.max_cm else max(cfg.min_cm, round(cm))
            got = sensor.measure(echo, terrain, rng_fast)
            assert (type(got), got) == (type(want), want)


# --- world geometry -----------------------------------------------------------------------


def _plain_collides(world, x: float, y: float, radius: float) -> bool:
    """World.collides with its limits squared per call and builtin clamps."""
    a = world.arena
    if x - radius < a.x_min or x + radius > a.x_max:
        return True
    if y - radius < a.y_min or y + radius > a.y_max:
        return True
    for cx, cy, r in world._circles:
        dx, dy, lim = x - cx, y - cy, r + radius
        if dx * dx + dy * dy < lim * lim:
            return True
    for sx, sy, ex, ey, mx, my, reach, seg2 in world._contact_segments:
        dx, dy, lim = x - mx, y - my, reach + radius
        if dx * dx + dy * dy > lim * lim:
            continue
        t = 0.0 if seg2 < 1e-12 else ((x - sx) * ex + (y - sy) * ey) / seg2
        t = min(1.0, max(0.0, t))
        px, py = sx + t * ex - x, sy + t * ey - y
        if px * px + py * py < radius * radius:
            return True
    for mx, my, reach, poly in world._box_polygons:
        dx, dy = x - mx, y - my
        if dx * dx + dy * dy < reach * reach and world_module._inside_polygon(x, y, poly):
            return True
    return False


def _plain_line_blocked(world, ax: float, ay: float, bx: float, by: float) -> bool:
    dx, dy = bx - ax, by - ay
    length = math.hypot(dx, dy)
    if length < 1e-12:
        return False
    for cx, cy, r in world._circles:
        t = ((cx - ax) * dx + (cy - ay) * dy) / (length * length)
        t = min(1.0, max(0.0, t))
        px, py = ax + t * dx - cx, ay + t * dy - cy
        if px * px + py * py < r * r:
            return True
    for sx, sy, ex, ey in world._segments[world._opaque_from : world._n_opaque]:
        den = dx * ey - dy * ex
        if -1e-12 < den < 1e-12:
            continue
        qx, qy = sx - ax, sy - ay
        t = (qx * ey - qy * ex) / den
        if not 0.0 < t < 1.0:
            continue
        u = (qx * dy - qy * dx) / den
        if 0.0 <= u <= 1.0:
            return True
    return False


def _near_obstacle_points(world, rng: random.Random, n: int) -> list[tuple[float, float]]:
    """Points over the arena and a little beyond, a third of them within 20 cm of a surface."""
    a, near = world.arena, NEAR_SURFACE_M
    surfaces = []
    for sx, sy, ex, ey in world._segments:
        f = rng.random()
        surfaces.append((sx + f * ex, sy + f * ey))
    surfaces += [(cx + r, cy) for cx, cy, r in world._circles]
    pts = []
    for i in range(n):
        if i % 3 == 0:
            sx, sy = rng.choice(surfaces)
            pts.append((sx + rng.uniform(-near, near), sy + rng.uniform(-near, near)))
        else:
            x = rng.uniform(a.x_min - near, a.x_max + near)
            pts.append((x, rng.uniform(a.y_min - near, a.y_max + near)))
    return pts


@pytest.mark.parametrize("name", list_missions())
def test_collides_equals_the_plain_test(name: str) -> None:
    world = load_mission(name).build_world()
    rng = random.Random(name)
    radii = [0.15, 0.17, 0.0, rng.uniform(0.0, 0.5)] + [rng.uniform(0.0, 0.5) for _ in range(10)]
    contacts = 0
    for x, y in _near_obstacle_points(world, rng, SAMPLES // 4):
        for radius in rng.sample(radii, 3):  # more radii than the table keeps: it is rebuilt
            want = _plain_collides(world, x, y, radius)
            assert world.collides(x, y, radius) is want
            contacts += want
    assert contacts > SAMPLES // 40


@pytest.mark.parametrize("name", list_missions())
def test_line_blocked_equals_the_plain_test(name: str) -> None:
    world = load_mission(name).build_world()
    rng = random.Random(name)
    pts = _near_obstacle_points(world, rng, SAMPLES // 4)
    blocked = 0
    for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1], strict=True):
        if rng.random() < 0.05:  # a zero-length and an axis-parallel sight line
            bx, by = rng.choice([(ax, ay), (ax, by), (bx, ay)])
        want = _plain_line_blocked(world, ax, ay, bx, by)
        assert world.line_blocked(ax, ay, bx, by) is want
        blocked += want
    assert blocked > 0
