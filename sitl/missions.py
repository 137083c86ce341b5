"""Mission files (TOML): the world a run happens in, and what the companion must be told.

A mission names a terrain (or defines one), the arena, lamps, obstacles and start pose, plus
`[goal] light_threshold` (for the companion), `[goal] radius_m` (ground truth for campaigns)
and `[limits] max_updates`. Errors name the file, the field and what was expected, because
these files are written by hand. See docs/interfaces.md §4 and sitl/missions/*.toml.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import msgspec
from msgspec import Meta

import tomlconf
from sitl.environments import EnvironmentError_, Terrain, environment_table, load_environment
from sitl.world import Arena, Box, Circle, Lamp, Obstacle, Wall, World
from tomlconf import Fraction, NonNegative, Section, check

Size = Annotated[float, Meta(ge=0.01)]


class MissionError(tomlconf.ConfigError):
    """A mission file is missing, unreadable or has a wrong field."""


class StartPose(Section):
    """Where and facing which way the rover boots."""

    x: float
    y: float
    heading_deg: Annotated[float, Meta(ge=0.0, le=360.0)]


class Goal(Section):
    """When the run counts as done: for the companion and for ground truth."""

    # companion: brightest reading at which it considers the goal reached
    light_threshold: Annotated[float, Meta(ge=0.0, le=1023.0)]
    radius_m: Size  # campaigns: reached when the rover is this close to the nearest lamp


class Limits(Section):
    """Campaign limits of one run."""

    max_updates: Annotated[int, Meta(ge=1)]
    max_time_s: Annotated[float, Meta(ge=1.0)] = 3600.0


class _Arena(Section):
    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def __post_init__(self) -> None:
        ok = self.x_min < self.x_max and self.y_min < self.y_max
        check(ok, "", "x_min < x_max and y_min < y_max", tomlconf.to_table(self))


class _Lamp(Section):
    x: float
    y: float
    intensity: NonNegative  # counts at 1 m on axis


class _Circle(Section, tag="circle", tag_field="kind"):
    x: float
    y: float
    radius: Size


class _Box(Section, tag="box", tag_field="kind"):
    x: float
    y: float
    length: Size
    width: Size
    yaw_deg: Annotated[float, Meta(ge=-360.0, le=360.0)] = 0.0


class _Wall(Section, tag="wall", tag_field="kind"):
    x1: float
    y1: float
    x2: float
    y2: float
    transparent: bool = False


class _Battery(Section):
    initial_charge: Fraction


_SHAPES: dict[type, type] = {_Circle: Circle, _Box: Box, _Wall: Wall}


class _MissionFile(Section):
    """A mission file as written (docs/interfaces.md §4)."""

    name: Annotated[str, Meta(min_length=1)]
    environment: str | dict[str, Any]  # an embedded terrain's name, or a table (with `base`)
    arena: _Arena
    lamps: Annotated[list[_Lamp], Meta(min_length=1)]
    start: StartPose
    goal: Goal
    limits: Limits
    description: str = ""
    obstacles: list[_Circle | _Box | _Wall] = msgspec.field(default_factory=list)
    battery: _Battery | None = None

    def __post_init__(self) -> None:
        a = self.arena
        for i, lamp in enumerate(self.lamps):
            inside = a.x_min < lamp.x < a.x_max and a.y_min < lamp.y < a.y_max
            check(inside, f"lamps[{i}]", "a lamp inside the arena", tomlconf.to_table(lamp))
        # the rover must start free, or the first tick would count a contact
        clear = not self.world([]).collides(self.start.x, self.start.y, 0.05)
        expected = "a pose clear of obstacles and inside the arena"
        check(clear, "start", expected, tomlconf.to_table(self.start))

    def world(self, lamps: list[Lamp]) -> World:
        """The static world of this file, with `lamps` in it."""
        obstacles = [_SHAPES[type(o)](**msgspec.structs.asdict(o)) for o in self.obstacles]
        return World(Arena(**msgspec.structs.asdict(self.arena)), obstacles, lamps)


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


def _terrain(source: str, env: str | dict[str, Any]) -> Terrain:
    """The mission's `environment`: an embedded name, or a table laid on its `base`."""
    try:
        if isinstance(env, str):
            return load_environment(env)
        layers = [(source, {k: v for k, v in env.items() if k != "base"})]
        base = env.get("base")
        if base is not None:
            if not isinstance(base, str):
                raise EnvironmentError_(
                    f"environment.base: expected an embedded environment name, got {base!r}"
                )
            layers.insert(0, (f"{base}.toml", environment_table(base)))
        return tomlconf.build(Terrain, layers, MissionError, root="environment")
    except EnvironmentError_ as exc:
        raise MissionError(f"{source}: {exc}") from None


def parse_mission(data: dict[str, Any], source: str) -> Mission:
    """Validate a parsed mission table; `source` names it in errors."""
    f = tomlconf.build(_MissionFile, [(source, data)], MissionError)
    world = f.world([Lamp(**msgspec.structs.asdict(lamp)) for lamp in f.lamps])
    return Mission(
        name=f.name,
        description=f.description,
        source=source,
        environment=_terrain(source, f.environment),
        arena=world.arena,
        lamps=tuple(world.lamps),
        obstacles=tuple(world.obstacles),
        start=f.start,
        goal=f.goal,
        limits=f.limits,
        battery_initial_charge=None if f.battery is None else f.battery.initial_charge,
    )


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
        table = tomlconf.packaged("sitl", f"missions/{text_name}.toml")
        return parse_mission(table, f"{text_name}.toml (embedded)")
    path = Path(name_or_path)
    if not path.is_file():
        raise MissionError(
            f"{text_name}: no such mission file, and not an embedded mission; "
            f"expected a path or one of {list_missions()}"
        )
    return parse_mission(tomlconf.read(path, MissionError), str(path))
