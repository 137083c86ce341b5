"""Mission files (TOML): the world a run happens in, and what the companion must be told.

A mission names a terrain (or defines one), the arena, lamps, obstacles and start pose, plus
`[goal] light_threshold` (for the companion), `[goal] radius_m` (ground truth for campaigns)
and `[limits] max_updates`. Errors name the file, the field and what was expected, because
these files are written by hand. See docs/interfaces.md §4 and sitl/missions/*.toml.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from sitl.environments import EnvironmentError_, Terrain, load_environment, terrain_from_table
from sitl.world import Arena, Box, Circle, Lamp, Obstacle, Wall, World


class MissionError(ValueError):
    """A mission file is missing, unreadable or has a wrong field."""


@dataclass(frozen=True)
class StartPose:
    """Where and facing which way the rover boots."""

    x: float
    y: float
    heading_deg: float


@dataclass(frozen=True)
class Goal:
    """When the run counts as done: for the companion and for ground truth."""

    light_threshold: float  # companion: brightest reading at which it considers the goal reached
    radius_m: float  # campaigns: reached when the rover is this close to the nearest lamp


@dataclass(frozen=True)
class Limits:
    """Campaign limits of one run."""

    max_updates: int
    max_time_s: float


@dataclass(frozen=True)
class Mission:
    """One validated mission file."""

    name: str
    description: str
    source: str  # file the mission came from
    environment: Terrain
    arena: Arena
    lamps: tuple[Lamp, ...]
    obstacles: tuple[Obstacle, ...]
    start: StartPose
    goal: Goal
    limits: Limits
    # the pack's state of charge at boot (0..1); None = the simulator's [battery] default.
    # A mission that starts on a part-used pack makes the battery run low within the run,
    # so the Hunger agent and the Co-ordinator's Case I have something to decide.
    battery_initial_charge: float | None = None

    def build_world(self) -> World:
        """The static world the simulator runs in."""
        return World(self.arena, list(self.obstacles), list(self.lamps))


_MISSION_KEYS = {
    "name",
    "description",
    "environment",
    "arena",
    "lamps",
    "obstacles",
    "start",
    "goal",
    "limits",
    "battery",
}


class _Reader:
    """Field access that knows which file and field it is reading, for the error text."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, expected: str, got: Any) -> MissionError:
        return MissionError(f"{self.source}: field '{field}': expected {expected}, got {got!r}")

    def table(self, parent: dict[str, Any], key: str, field: str) -> dict[str, Any]:
        if key not in parent:
            raise MissionError(f"{self.source}: missing table [{field}]")
        value = parent[key]
        if not isinstance(value, dict):
            raise self.fail(field, "a table", value)
        return value

    def number(
        self,
        t: dict[str, Any],
        key: str,
        field: str,
        lo: float = -math.inf,
        hi: float = math.inf,
        default: float | None = None,
    ) -> float:
        if key not in t:
            if default is not None:
                return default
            raise MissionError(f"{self.source}: missing field '{field}.{key}'")
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(f"{field}.{key}", "a number", v)
        if not lo <= v <= hi:
            raise self.fail(f"{field}.{key}", f"a number in [{lo}, {hi}]", v)
        return float(v)

    def keys(self, t: dict[str, Any], allowed: set[str], field: str) -> None:
        unknown = sorted(set(t) - allowed)
        if unknown:
            raise MissionError(
                f"{self.source}: field '{field}': unknown key(s) {unknown}; "
                f"expected some of {sorted(allowed)}"
            )


def _environment(r: _Reader, raw: Any) -> Terrain:
    try:
        if isinstance(raw, str):
            return load_environment(raw)
        if isinstance(raw, dict):
            table = dict(raw)
            base = table.pop("base", None)
            if base is not None:
                if not isinstance(base, str):
                    raise r.fail("environment.base", "an embedded environment name", base)
                merged = load_environment(base).__dict__ | table
                return terrain_from_table(merged, f"{r.source}: environment")
            return terrain_from_table(table, f"{r.source}: environment")
    except EnvironmentError_ as exc:
        raise MissionError(f"{r.source}: field 'environment': {exc}") from exc
    raise r.fail("environment", "an environment name or a table", raw)


def _obstacle(r: _Reader, raw: Any, field: str) -> Obstacle:
    if not isinstance(raw, dict):
        raise r.fail(field, "a table", raw)
    kind = raw.get("kind")
    if kind == "circle":
        r.keys(raw, {"kind", "x", "y", "radius"}, field)
        return Circle(
            r.number(raw, "x", field),
            r.number(raw, "y", field),
            r.number(raw, "radius", field, 0.01),
        )
    if kind == "box":
        r.keys(raw, {"kind", "x", "y", "length", "width", "yaw_deg"}, field)
        return Box(
            r.number(raw, "x", field),
            r.number(raw, "y", field),
            r.number(raw, "length", field, 0.01),
            r.number(raw, "width", field, 0.01),
            r.number(raw, "yaw_deg", field, -360.0, 360.0, default=0.0),
        )
    if kind == "wall":
        r.keys(raw, {"kind", "x1", "y1", "x2", "y2", "transparent"}, field)
        transparent = raw.get("transparent", False)
        if not isinstance(transparent, bool):
            raise r.fail(f"{field}.transparent", "true or false", transparent)
        x1, y1, x2, y2 = (r.number(raw, k, field) for k in ("x1", "y1", "x2", "y2"))
        return Wall(x1, y1, x2, y2, transparent)
    raise r.fail(f"{field}.kind", "'circle', 'box' or 'wall'", kind)


def parse_mission(data: dict[str, Any], source: str) -> Mission:
    """Validate a parsed mission table; `source` names it in errors."""
    r = _Reader(source)
    r.keys(data, _MISSION_KEYS, "(top level)")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise r.fail("name", "a non-empty string", name)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", "a string", description)
    if "environment" not in data:
        raise MissionError(f"{source}: missing field 'environment'")
    terrain = _environment(r, data["environment"])

    a = r.table(data, "arena", "arena")
    r.keys(a, {"x_min", "x_max", "y_min", "y_max"}, "arena")
    arena = Arena(*(r.number(a, k, "arena") for k in ("x_min", "x_max", "y_min", "y_max")))
    if arena.x_max <= arena.x_min or arena.y_max <= arena.y_min:
        raise r.fail("arena", "x_min < x_max and y_min < y_max", a)

    raw_lamps = data.get("lamps")
    if not isinstance(raw_lamps, list) or not raw_lamps:
        raise r.fail("lamps", "a non-empty array of tables [[lamps]]", raw_lamps)
    lamps = []
    for i, lt in enumerate(raw_lamps):
        f = f"lamps[{i}]"
        if not isinstance(lt, dict):
            raise r.fail(f, "a table", lt)
        r.keys(lt, {"x", "y", "intensity"}, f)
        lamp = Lamp(r.number(lt, "x", f), r.number(lt, "y", f), r.number(lt, "intensity", f, 0.0))
        if not (arena.x_min < lamp.x < arena.x_max and arena.y_min < lamp.y < arena.y_max):
            raise r.fail(f, "a lamp inside the arena", lt)
        lamps.append(lamp)

    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise r.fail("obstacles", "an array of tables [[obstacles]]", raw_obs)
    obstacles = [_obstacle(r, ob, f"obstacles[{i}]") for i, ob in enumerate(raw_obs)]

    s = r.table(data, "start", "start")
    r.keys(s, {"x", "y", "heading_deg"}, "start")
    start = StartPose(
        r.number(s, "x", "start"),
        r.number(s, "y", "start"),
        r.number(s, "heading_deg", "start", 0.0, 360.0),
    )
    g = r.table(data, "goal", "goal")
    r.keys(g, {"light_threshold", "radius_m"}, "goal")
    goal = Goal(
        r.number(g, "light_threshold", "goal", 0.0, 1023.0), r.number(g, "radius_m", "goal", 0.01)
    )
    lim = r.table(data, "limits", "limits")
    r.keys(lim, {"max_updates", "max_time_s"}, "limits")
    max_updates = lim.get("max_updates")
    if isinstance(max_updates, bool) or not isinstance(max_updates, int) or max_updates < 1:
        raise r.fail("limits.max_updates", "a positive integer", max_updates)
    limits = Limits(max_updates, r.number(lim, "max_time_s", "limits", 1.0, default=3600.0))

    charge = None
    if "battery" in data:
        b = r.table(data, "battery", "battery")
        r.keys(b, {"initial_charge"}, "battery")
        charge = r.number(b, "initial_charge", "battery", 0.0, 1.0)
    mission = Mission(
        name=name,
        description=description,
        source=source,
        environment=terrain,
        arena=arena,
        lamps=tuple(lamps),
        obstacles=tuple(obstacles),
        start=start,
        goal=goal,
        limits=limits,
        battery_initial_charge=charge,
    )
    # the rover must start free, or the first tick would count a contact
    if mission.build_world().collides(start.x, start.y, 0.05):
        raise r.fail("start", "a pose clear of obstacles and inside the arena", s)
    return mission


def _embedded_folder() -> Any:
    return resources.files("sitl").joinpath("missions")


def list_missions() -> list[str]:
    """Names of the embedded missions (sitl/missions/*.toml)."""
    return sorted(p.name[:-5] for p in _embedded_folder().iterdir() if p.name.endswith(".toml"))


def load_mission(name_or_path: str | Path) -> Mission:
    """An embedded mission by name, or a mission file by path."""
    text_name = str(name_or_path)
    res = _embedded_folder().joinpath(f"{text_name}.toml")
    if "/" not in text_name and not text_name.endswith(".toml") and res.is_file():
        source, text = f"{text_name}.toml (embedded)", res.read_text(encoding="utf-8")
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise MissionError(
                f"{text_name}: no such mission file, and not an embedded mission; "
                f"expected a path or one of {list_missions()}"
            )
        source, text = str(path), path.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{source}: not valid TOML ({exc})") from exc
    return parse_mission(data, source)
