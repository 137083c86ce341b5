"""The environment's settings: mission/gym/defaults.toml, a user file, then keyword arguments.

Every number lives in the TOML file with its documented default; this module only loads and
checks it, so a wrong value fails at `gymnasium.make` with the field, what was expected and
what was given, not later inside a run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from msgspec import Meta

import tomlconf
from tomlconf import Section, check

VIRTUAL = "virtual"
DEFAULTS = ("mission.gym", "defaults.toml")
OPEN_TABLES = ("humaq", "companion", "sim")  # handed on to the core's, companion's, sim's loaders
Name = Annotated[str, Meta(min_length=1)]
Pixels = Annotated[int, Meta(ge=16)]


class GymConfigError(tomlconf.ConfigError):
    """A setting of the environment is unknown or has a wrong value."""


class EnvSettings(Section):
    mission: Name
    link: Name
    reward: Literal["goal", "obstacle", "hunger", "weighted", "sparse"]
    observation: Literal["dict", "box"]
    goal: Literal["auto", "truth", "light"]
    shutdown_action: bool

    def __post_init__(self) -> None:
        expected = (
            "'light' or 'auto' over a link ('truth' needs the in-process simulator, link 'virtual')"
        )
        check(self.goal != "truth" or self.link == VIRTUAL, "goal", expected, self.goal)


class RewardSettings(Section):
    goal_reached: float


class RenderSettings(Section):
    width_px: Pixels
    height_px: Pixels
    fps: Annotated[int, Meta(ge=1)]


class GymConfig(Section):
    """The tables of mission/gym/defaults.toml, validated ([humaq], [companion] and [sim] are
    checked by the loaders they are handed to)."""

    env: EnvSettings
    reward: RewardSettings
    render: RenderSettings
    humaq: dict[str, Any]
    companion: dict[str, Any]
    sim: dict[str, Any]

    def __post_init__(self) -> None:
        only = f"no overrides over link {self.env.link!r} (the in-process simulator's only)"
        check(not self.sim or self.in_process, "sim", only, self.sim)

    @property
    def in_process(self) -> bool:
        return self.env.link == VIRTUAL

    @property
    def goal_by_truth(self) -> bool:
        """Whether the goal is judged by ground truth ("auto" means: where there is one)."""
        return self.env.goal == "truth" or (self.env.goal == "auto" and self.in_process)


def default_table() -> dict[str, Any]:
    """The parsed mission/gym/defaults.toml."""
    return tomlconf.packaged(*DEFAULTS)


def load_gym_config(path: str | Path | None = None, **env: Any) -> GymConfig:
    """Defaults, overlaid by the TOML file at `path`, overlaid by `env` ([env] keys and the
    open tables humaq / companion / sim; None means "not given")."""
    layers = [("/".join(DEFAULTS), default_table())]
    if path is not None:
        layers.append((str(path), tomlconf.read(path, GymConfigError)))
    given = {k: v for k, v in env.items() if v is not None}
    opened = {k: given.pop(k) for k in OPEN_TABLES if k in given}
    layers.append(("keyword arguments", {"env": given, **opened}))
    return tomlconf.build(GymConfig, layers, GymConfigError)
