"""The environment's settings: mission/gym/defaults.toml, a user file, then keyword arguments.

Every number lives in the TOML file with its documented default; this module only loads and
checks it, so a wrong value fails at `gymnasium.make` with the field, what was expected and
what was given, not later inside a run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

import tomlconf
from tomlconf import Section, check

VIRTUAL = "virtual"
DEFAULTS = ("mission.gym", "defaults.toml")
Name = Annotated[str, Meta(min_length=1)]
Pixels = Annotated[int, Meta(ge=16)]


class GymConfigError(tomlconf.ConfigError):
    """A setting of the environment is unknown or has a wrong value."""


class _Env(Section):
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


class _Reward(Section):
    goal_reached: float


class _Render(Section):
    width_px: Pixels
    height_px: Pixels
    fps: Annotated[int, Meta(ge=1)]


class _GymFile(Section):
    """The tables of mission/gym/defaults.toml ([humaq], [companion], [sim]: handed on to the
    loaders of the core, the companion and the simulator, which check them)."""

    env: _Env
    reward: _Reward
    render: _Render
    humaq: dict[str, Any]
    companion: dict[str, Any]
    sim: dict[str, Any]

    def __post_init__(self) -> None:
        only = f"no overrides over link {self.env.link!r} (the in-process simulator's only)"
        check(not self.sim or self.env.link == VIRTUAL, "sim", only, self.sim)


class GymConfig(_Env):
    """One validated set of the environment's settings: [env], and the rest by name."""

    sparse_goal_reward: float
    render_width_px: int
    render_height_px: int
    render_fps: int
    humaq: dict[str, Any]
    companion: dict[str, Any]
    sim: dict[str, Any]
    source: str = "defaults"

    @property
    def in_process(self) -> bool:
        return self.link == VIRTUAL

    @property
    def goal_by_truth(self) -> bool:
        """Whether the goal is judged by ground truth ("auto" means: where there is one)."""
        return self.goal == "truth" or (self.goal == "auto" and self.in_process)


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
    opened = {k: given.pop(k) for k in ("humaq", "companion", "sim") if k in given}
    layers.append(("keyword arguments", {"env": given, **opened}))
    f = tomlconf.build(_GymFile, layers, GymConfigError)
    render = {f"render_{k}": v for k, v in msgspec.structs.asdict(f.render).items()}
    handed = {"humaq": f.humaq, "companion": f.companion, "sim": f.sim}
    source = "defaults" if path is None else str(path)
    flat = {**msgspec.structs.asdict(f.env), **render, **handed}
    return GymConfig(**flat, sparse_goal_reward=f.reward.goal_reached, source=source)
