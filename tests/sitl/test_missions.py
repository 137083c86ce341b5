"""Mission files and configuration: embedded set, layouts, and errors that say what is wrong."""

from __future__ import annotations

import math

import pytest

from sitl.config import ConfigError, load_config
from sitl.environments import list_environments
from sitl.missions import MissionError, list_missions, load_mission
from sitl.virtual import VirtualSitl

SIX = {
    "indoor",
    "grassland",
    "sandy_river_bank",
    "concrete",
    "laterite_tableland",
    "concrete_night",
}

GOOD = """
name = "tiny"
environment = "indoor"
[arena]
x_min = -1.0
x_max = 5.0
y_min = -2.0
y_max = 2.0
[start]
x = 0.0
y = 0.0
heading_deg = 0.0
[[lamps]]
x = 4.0
y = 0.0
intensity = 200.0
[[obstacles]]
kind = "circle"
x = 2.0
y = 1.0
radius = 0.3
[goal]
light_threshold = 600.0
radius_m = 0.6
[limits]
max_updates = 50
"""


def write(tmp_path, text: str):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


def test_embedded_missions_cover_the_six_environments_and_traps():
    names = set(list_missions())
    assert names >= SIX and {"trap_slit", "cul_de_sac"} <= names
    assert set(list_environments()) == SIX
    for name in names:
        m = load_mission(name)
        assert m.name == name
        lamp_d = math.hypot(m.lamps[0].x - m.start.x, m.lamps[0].y - m.start.y)
        assert 3.0 <= lamp_d <= 6.0, (name, lamp_d)  # tens of 0.2-0.6 m updates
        assert m.goal.radius_m < lamp_d and m.limits.max_updates >= 100


def test_environments_differ_as_the_paper_s_terrains():
    env = {n: load_mission(n).environment for n in SIX}
    assert env["concrete"].traction > env["grassland"].traction > env["sandy_river_bank"].traction
    assert env["concrete_night"].ambient_counts < env["indoor"].ambient_counts
    assert env["concrete_night"].ambient_counts < env["concrete"].ambient_counts
    assert env["laterite_tableland"].heading_noise_dps > env["concrete"].heading_noise_dps


def test_goal_threshold_is_reachable_inside_the_goal_radius():
    for name in SIX:
        sitl = VirtualSitl(name)
        m, sim = sitl.mission, sitl.sim
        lamp = m.lamps[0]
        inside = 0.9 * m.goal.radius_m  # a little inside the ground-truth radius
        near = sim.light_sensor.lamp_counts(sim.world, lamp.x - inside, lamp.y, 0.0)
        reading = m.environment.ambient_counts + near
        assert reading >= m.goal.light_threshold, name  # the companion can see the goal


NOISE_SIGMAS = 4.0  # a reading this many sigmas above its mean: about 1 in 30,000


@pytest.mark.parametrize("name", list_missions())
def test_goal_threshold_is_not_met_outside_the_goal_radius(name):
    """The companion stops where its light threshold is met; ground truth judges the run by
    the radius. A threshold met outside the radius (a noisy reading a few cm out) ends a run
    that then counts as failed at the update limit."""
    sitl = VirtualSitl(name)
    m, sim = sitl.mission, sitl.sim
    lamp = m.lamps[0]
    env = m.environment
    outside = 1.001 * m.goal.radius_m  # just outside, facing the lamp
    near = sim.light_sensor.lamp_counts(sim.world, lamp.x - outside, lamp.y, 0.0)
    highest = env.ambient_counts + near + NOISE_SIGMAS * env.light_noise_counts
    assert highest < m.goal.light_threshold, (
        f"{name}: at {outside:.3f} m a reading reaches {highest:.0f} counts "
        f"(mean + {NOISE_SIGMAS:g} sigma), above light_threshold {m.goal.light_threshold:g}"
    )


def test_trap_slit_shows_the_light_but_blocks_the_rover():
    sitl = VirtualSitl("trap_slit")
    world, lamp = sitl.sim.world, sitl.mission.lamps[0]
    assert not world.line_blocked(0.0, 0.0, lamp.x, lamp.y)  # light through the slit
    assert world.collides(2.5, 0.0, sitl.sim.cfg.rover.body_radius_m)  # rover does not fit
    assert not world.collides(2.5, 2.2, sitl.sim.cfg.rover.body_radius_m)  # round the end


def test_cul_de_sac_glass_passes_light_and_sound_stops():
    sitl = VirtualSitl("cul_de_sac")
    world, lamp = sitl.sim.world, sitl.mission.lamps[0]
    assert not world.line_blocked(2.5, 0.0, lamp.x, lamp.y)  # inside the pocket, light visible
    assert world.ray_distance(2.5, 0.0, 0.0, 2.55) == pytest.approx(0.5)  # glass echoes
    assert world.collides(2.95, 0.0, 0.15)


def test_mission_file_by_path_with_environment_override(tmp_path):
    text = GOOD.replace('environment = "indoor"', "")
    text += '[environment]\nbase = "grassland"\nambient_counts = 10.0\n'
    m = load_mission(write(tmp_path, text))
    assert m.environment.traction == load_mission("grassland").environment.traction
    assert m.environment.ambient_counts == 10.0


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        (("radius = 0.3", 'radius = "big"'), "obstacles[0].radius", "expected a number, got 'big'"),
        (
            ('kind = "circle"', 'kind = "blob"'),
            "obstacles[0].kind",
            "one of 'circle', 'box', 'wall', got 'blob'",
        ),
        (
            ("max_updates = 50", "max_updates = 0"),
            "limits.max_updates",
            "expected an integer >= 1, got 0",
        ),
        (
            ("heading_deg = 0.0", "heading_deg = 400.0"),
            "start.heading_deg",
            "expected a number <= 360.0, got 400.0",
        ),
        (
            ("x = 4.0\ny = 0.0\nintensity", "x = 40.0\ny = 0.0\nintensity"),
            "lamps[0]",
            "expected a lamp inside the arena, got {'x': 40.0",
        ),
        (
            ("light_threshold = 600.0", "light_threshold = 600.0\ncolour = 1"),
            "goal.colour",
            "unknown key (known: light_threshold, radius_m)",
        ),
        (('environment = "indoor"', 'environment = "moon"'), "environment", "one of 'concrete', "),
        (
            ('environment = "indoor"', 'environment = {base = "indoor", traction = 3}'),
            "environment.traction",
            "expected a number <= 1.0, got 3",
        ),
        (('kind = "circle"', 'kinds = "circle"'), "obstacles[0].kind", "missing (expected one of"),
        (
            ("x = 0.0\ny = 0.0\nheading", "x = 2.0\ny = 1.0\nheading"),
            "start",
            "expected a pose clear of obstacles",
        ),
    ],
)
def test_mission_errors_name_file_field_and_expectation(tmp_path, change, field, expected):
    path = write(tmp_path, GOOD.replace(*change, 1))
    with pytest.raises(MissionError) as err:
        load_mission(path)
    text = str(err.value)
    assert str(path) in text and field in text and expected in text


def test_mission_missing_table_bad_toml_and_unknown_name(tmp_path):
    with pytest.raises(MissionError, match=r"goal: missing \(expected a table\)"):
        load_mission(write(tmp_path, GOOD.split("[goal]")[0]))
    with pytest.raises(MissionError, match="not valid TOML"):
        load_mission(write(tmp_path, "name = "))
    with pytest.raises(MissionError, match="expected a path or one of"):
        load_mission("atlantis")


def test_config_overrides_and_errors(tmp_path):
    cfg = load_config(overrides={"rover": {"frame": "ackermann"}, "params": {"WP_SPEED": 3.0}})
    assert cfg.rover.frame == "ackermann" and cfg.params["WP_SPEED"] == 3.0
    with pytest.raises(ConfigError, match=r"rover\.frame"):
        load_config(overrides={"rover": {"frame": "tank"}})
    with pytest.raises(ConfigError, match=r"rover\.wheels: unknown key \(known: frame, "):
        load_config(overrides={"rover": {"wheels": 6}})
    with pytest.raises(ConfigError, match=r"sim\.tick_s: expected a number, got 'fast'"):
        load_config(overrides={"sim": {"tick_s": "fast"}})
    with pytest.raises(ConfigError, match=r"signing\.key_hex: expected 64 hex digits"):
        load_config(overrides={"signing": {"key_hex": "abc"}})
    bad = tmp_path / "c.toml"
    bad.write_text("[battery]\nocv_curve = [[0.5, 3.0], [0.1, 4.0]]\n")
    with pytest.raises(
        ConfigError,
        match=r"battery\.ocv_curve: expected strictly increasing values, got \[0\.5, 0\.1\]",
    ):
        load_config(bad)


def test_a_mission_may_start_on_a_part_used_pack(tmp_path):
    m = load_mission("low_battery")
    assert m.battery_initial_charge == pytest.approx(0.28)
    assert VirtualSitl(m).sim.battery.charge == pytest.approx(0.28)
    assert load_mission("indoor").battery_initial_charge is None
    assert VirtualSitl("indoor").sim.battery.charge == pytest.approx(1.0)
    bad = write(tmp_path, GOOD + "[battery]\ninitial_charge = 1.5\n")
    with pytest.raises(
        MissionError, match=r"battery.initial_charge: expected a number <= 1.0, got 1.5"
    ):
        load_mission(bad)
    unknown = write(tmp_path, GOOD + "[battery]\ncapacity = 3\n")
    with pytest.raises(
        MissionError, match=r"battery.capacity: unknown key \(known: initial_charge\)"
    ):
        load_mission(unknown)
