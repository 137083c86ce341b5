"""The environment's settings: mission/gym/defaults.toml, a user file, then keyword arguments.

Every number lives in the TOML file with its documented default; this module only loads and
checks it, so a wrong value fails at `gymnasium.make` with the field, what was expected and
what was given, not later inside a run.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

VIRTUAL = "virtual"
REWARDS = ("goal", "obstacle", "hunger", "weighted", "sparse")
OBSERVATIONS = ("dict", "box")
GOALS = ("auto", "truth", "light")
# tables handed on to the loaders of the core, the companion and the simulator as they are
OPEN_TABLES = ("humaq", "companion", "sim")


class GymConfigError(ValueError):
    """A setting of the environment is unknown or has a wrong value."""


@dataclass(frozen=True)
class GymConfig:
    """One validated set of the environment's settings."""

    mission: str
    link: str
    reward: str
    observation: str
    goal: str
    shutdown_action: bool
    sparse_goal_reward: float
    render_width_px: int
    render_height_px: int
    render_fps: int
    humaq: dict[str, Any] = field(default_factory=dict)
    companion: dict[str, Any] = field(default_factory=dict)
    sim: dict[str, Any] = field(default_factory=dict)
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
    text = resources.files("mission.gym").joinpath("defaults.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def load_gym_config(path: str | Path | None = None, **env: Any) -> GymConfig:
    """Defaults, overlaid by the TOML file at `path`, overlaid by `env` ([env] keys and the
    open tables humaq / companion / sim; None means "not given")."""
    table = default_table()
    source = "defaults"
    if path is not None:
        p = Path(path)
        try:
            user = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise GymConfigError(f"{p}: cannot read the environment's settings: {exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise GymConfigError(f"{p}: not valid TOML ({exc})") from exc
        _overlay(table, user, str(p), "")
        source = str(p)
    given = {k: v for k, v in env.items() if v is not None}
    opened = {k: given.pop(k) for k in OPEN_TABLES if k in given}
    _overlay(table, {"env": given, **opened}, "keyword arguments", "")
    return _build(table, source)


def _overlay(base: dict[str, Any], user: dict[str, Any], source: str, prefix: str) -> None:
    for key, value in user.items():
        name = f"{prefix}{key}"
        if prefix.split(".")[0] in OPEN_TABLES:  # checked by the loader it is handed to
            base[key] = copy.deepcopy(value)
            continue
        if key not in base:
            known = ", ".join(sorted(base)) or "none"
            raise GymConfigError(f"{source}: unknown setting {name!r} (known here: {known})")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise GymConfigError(f"{source}: {name!r} expected a table, got {value!r}")
            _overlay(base[key], value, source, f"{name}.")
        else:
            base[key] = value


def _choice(table: dict[str, Any], key: str, allowed: tuple[str, ...], source: str) -> str:
    value = table[key]
    if value not in allowed:
        raise GymConfigError(f"{source}: env.{key} expected one of {list(allowed)}, got {value!r}")
    return str(value)


def _typed(value: Any, kind: type, name: str, source: str, low: float | None = None) -> Any:
    ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok or (low is not None and value < low):
        bound = f" >= {low}" if low is not None else ""
        raise GymConfigError(f"{source}: {name} expected {kind.__name__}{bound}, got {value!r}")
    return value


def _build(table: dict[str, Any], source: str) -> GymConfig:
    env, render = table["env"], table["render"]
    for key in ("mission", "link"):
        if not isinstance(env[key], str) or not env[key]:
            raise GymConfigError(
                f"{source}: env.{key} expected a non-empty string, got {env[key]!r}"
            )
    for name in OPEN_TABLES:
        if not isinstance(table.get(name, {}), dict):
            raise GymConfigError(f"{source}: [{name}] expected a table, got {table[name]!r}")
    cfg = GymConfig(
        mission=str(env["mission"]),
        link=str(env["link"]),
        reward=_choice(env, "reward", REWARDS, source),
        observation=_choice(env, "observation", OBSERVATIONS, source),
        goal=_choice(env, "goal", GOALS, source),
        shutdown_action=_typed(env["shutdown_action"], bool, "env.shutdown_action", source),
        sparse_goal_reward=_typed(
            table["reward"]["goal_reached"], float, "reward.goal_reached", source
        ),
        render_width_px=_typed(render["width_px"], int, "render.width_px", source, 16),
        render_height_px=_typed(render["height_px"], int, "render.height_px", source, 16),
        render_fps=_typed(render["fps"], int, "render.fps", source, 1),
        humaq=dict(table.get("humaq", {})),
        companion=dict(table.get("companion", {})),
        sim=dict(table.get("sim", {})),
        source=source,
    )
    if cfg.goal == "truth" and not cfg.in_process:
        raise GymConfigError(
            f"{source}: env.goal 'truth' needs the in-process simulator (link 'virtual'); over "
            f"{cfg.link!r} there is no ground truth: use goal 'light' or 'auto'"
        )
    if cfg.sim and not cfg.in_process:
        raise GymConfigError(
            f"{source}: [sim] overrides apply to the in-process simulator only, "
            f"not to link {cfg.link!r}"
        )
    return cfg
