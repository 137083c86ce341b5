"""Typed configuration of the HuMAQ learning core.

The defaults live in `defaults.toml` beside this module (every number documented there); the
dataclasses below only declare types and valid ranges, so there is one place to read what a
value means. `load_humaq_config` overlays a caller's table (the companion's `[humaq]` section,
a campaign method's overrides) and rejects unknown keys, wrong types and out-of-range values
with an error naming the field, what was expected and what was seen.
"""

from __future__ import annotations

import itertools
import math
import tomllib
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from importlib import resources
from typing import Any

N_SPEED_LEVELS = 5  # Table VI
N_ZONES = 5  # Table IV


class HumaqConfigError(ValueError):
    """A [humaq] configuration value is missing, unknown, of the wrong type or out of range."""


def _rng(lo: float | None = None, hi: float | None = None, **extra: Any) -> dict[str, Any]:
    return {"min": lo, "max": hi, **extra}


@dataclass(frozen=True)
class InitOffsetConfig:
    """Per-agent shift of the initial random table (optimistic initial values)."""

    goal: float = field(metadata=_rng())
    obstacle: float = field(metadata=_rng())
    hunger: float = field(metadata=_rng())

    def of(self, agent: str) -> float:
        """The offset of agent `agent` ("goal", "obstacle" or "hunger")."""
        return float(getattr(self, agent))


@dataclass(frozen=True)
class PriorConfig:
    """Innate initial values laid on the random table: instinct first, learning refines it."""

    goal_toward_brightest: float = field(metadata=_rng(0.0))
    obstacle_per_speed_level: float = field(metadata=_rng(0.0))


@dataclass(frozen=True)
class LearningConfig:
    """Watkins update: discount, learning-rate schedule, initial random table."""

    gamma: float = field(metadata=_rng(0.0, 1.0))
    beta_initial: float = field(metadata=_rng(0.0, 1.0))
    beta_decay: float = field(metadata=_rng(0.0))
    beta_min: float = field(metadata=_rng(0.0, 1.0))
    init_low: float = field(metadata=_rng())
    init_high: float = field(metadata=_rng())
    replay_passes: int = field(metadata=_rng(0))
    init_offset: InitOffsetConfig
    prior: PriorConfig

    def beta(self, visits: int) -> float:
        """Learning rate for the update of a (state, action) pair already updated `visits` times."""
        return max(self.beta_min, self.beta_initial / (1.0 + self.beta_decay * visits))


@dataclass(frozen=True)
class ExplorationConfig:
    """Action selection and its decay across runs."""

    strategy: str = field(metadata=_rng(choices=("epsilon_greedy", "softmax")))
    epsilon_initial: float = field(metadata=_rng(0.0, 1.0))
    epsilon_decay: float = field(metadata=_rng(0.0, 1.0))
    epsilon_min: float = field(metadata=_rng(0.0, 1.0))
    temperature_initial: float = field(metadata=_rng(0.0, exclusive_min=True))
    temperature_decay: float = field(metadata=_rng(0.0, 1.0))
    temperature_min: float = field(metadata=_rng(0.0, exclusive_min=True))
    repeating_epsilon: float = field(metadata=_rng(0.0, 1.0))
    count_bonus: float = field(metadata=_rng(0.0))

    def epsilon(self, runs_completed: int) -> float:
        """Exploration probability for a run after `runs_completed` earlier runs."""
        return max(self.epsilon_min, self.epsilon_initial * self.epsilon_decay**runs_completed)

    def temperature(self, runs_completed: int) -> float:
        """Softmax temperature for a run after `runs_completed` earlier runs."""
        return max(
            self.temperature_min, self.temperature_initial * self.temperature_decay**runs_completed
        )


@dataclass(frozen=True)
class ArbiterConfig:
    """Which arbiter combines the agents, and its options."""

    name: str = field(metadata=_rng(choices=("priority", "sum_q", "w_learning")))
    all_blocked: str = field(metadata=_rng(choices=("stand_still", "clearest")))
    rule_one: str = field(metadata=_rng(choices=("fallback", "mask")))
    dark_view: str = field(metadata=_rng(choices=("learn", "wander")))
    w_learning_rate: float = field(metadata=_rng(0.0, 1.0))


@dataclass(frozen=True)
class WeightsConfig:
    """Eq. 4 weights of the agents' rewards in Case II."""

    goal: float = field(metadata=_rng(0.0, 1.0))
    obstacle: float = field(metadata=_rng(0.0, 1.0))
    hunger: float = field(metadata=_rng(0.0, 1.0))

    def of(self, agent: str) -> float:
        """The weight of agent `agent` ("goal", "obstacle" or "hunger")."""
        return float(getattr(self, agent))


@dataclass(frozen=True)
class RewardsConfig:
    """Eq. 3a/3b terms shared by the goal-seeking and obstacle-avoidance agents."""

    no_repetition: float = field(metadata=_rng())
    repetition: float = field(metadata=_rng())
    repetition_scale: float = field(metadata=_rng(0.0))
    goal_reached: float = field(metadata=_rng())
    light_gain: str = field(
        metadata=_rng(choices=("moved_direction", "brightest_on_arrival", "brightest", "potential"))
    )
    light_gain_scale: float = field(metadata=_rng(0.0))
    max_range_cm: float = field(metadata=_rng(0.0, exclusive_min=True))
    speed_bonus: float = field(metadata=_rng(0.0))
    step_cost: float = field(metadata=_rng(0.0))

    def repetition_term(self, repeated: bool) -> float:
        """The +10 / -20 (times scale) term for the next state's repetition percept."""
        base = self.repetition if repeated else self.no_repetition
        return base * self.repetition_scale


@dataclass(frozen=True)
class RanksConfig:
    """How the goal-seeking state ranks the sweep's sectors (b1, b2, b3)."""

    dark_margin_counts: float = field(metadata=_rng(0.0))
    dark_margin_sigmas: float = field(metadata=_rng(0.0))
    b1_clearance_edges_cm: tuple[float, ...] = field(metadata=_rng(0.0, increasing=True))

    @property
    def clearance_classes(self) -> int:
        """How many clearance classes the goal state tells apart (1 = the paper's state)."""
        return len(self.b1_clearance_edges_cm) + 1


@dataclass(frozen=True)
class RepetitionConfig:
    """The repetition percept: brightest reading unchanged over a window of sweeps."""

    window: int = field(metadata=_rng(2, 1000))
    tolerance_counts: float = field(metadata=_rng(0.0))


@dataclass(frozen=True)
class ZonesConfig:
    """Table IV zone edges and Rule II's speed cap per zone."""

    edges_cm: tuple[float, ...] = field(metadata=_rng(0.0, length=N_ZONES - 1, increasing=True))
    speed_cap_by_zone: tuple[int, ...] = field(metadata=_rng(0, N_SPEED_LEVELS - 1, length=N_ZONES))


@dataclass(frozen=True)
class SpeedConfig:
    """Table VI speed levels."""

    levels_rpm: tuple[float, ...] = field(
        metadata=_rng(0.0, length=N_SPEED_LEVELS, increasing=True)
    )

    def rpm(self, level: int) -> float:
        """Wheel RPM of speed level `level` (0..4)."""
        if not 0 <= level < len(self.levels_rpm):
            raise ValueError(f"speed level must be 0..{len(self.levels_rpm) - 1}, got {level!r}")
        return self.levels_rpm[level]


@dataclass(frozen=True)
class HungerConfig:
    """The project's rewards for the Hunger agent (the paper defines none)."""

    reward_continue_ok: float = field(metadata=_rng())
    reward_continue_low: float = field(metadata=_rng())
    reward_shutdown_low: float = field(metadata=_rng())
    reward_shutdown_ok: float = field(metadata=_rng())
    reward_reached_critical: float = field(metadata=_rng())
    allow_shutdown_when_fine: bool = field(metadata=_rng())


@dataclass(frozen=True)
class HumaqConfig:
    """Everything the HuMAQ core needs; build it with `load_humaq_config`."""

    preset: str  # "default", or the presets/NAME.toml laid on the defaults (e.g. "paper")
    learning: LearningConfig
    exploration: ExplorationConfig
    arbiter: ArbiterConfig
    weights: WeightsConfig
    rewards: RewardsConfig
    ranks: RanksConfig
    repetition: RepetitionConfig
    zones: ZonesConfig
    speed: SpeedConfig
    hunger: HungerConfig

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (TOML/JSON-friendly) of the effective configuration."""
        return _to_dict(self)


def default_config_dict() -> dict[str, Any]:
    """The parsed `defaults.toml`."""
    text = resources.files(__package__).joinpath("defaults.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


DEFAULT_PRESET = "default"  # defaults.toml alone


def preset_names() -> list[str]:
    """The presets a user may name: "default" and every presets/NAME.toml."""
    folder = resources.files(__package__).joinpath("presets")
    files = [p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml")]
    return [DEFAULT_PRESET, *sorted(files)]


def preset_dict(name: str) -> dict[str, Any]:
    """The overrides a preset lays on defaults.toml ({} for "default")."""
    if name == DEFAULT_PRESET:
        return {}
    names = preset_names()
    if not isinstance(name, str) or name not in names:
        raise HumaqConfigError(f"humaq.preset: expected one of {names}, got {name!r}")
    path = resources.files(__package__).joinpath("presets", f"{name}.toml")
    return tomllib.loads(path.read_text(encoding="utf-8"))


def load_humaq_config(overrides: dict[str, Any] | None = None) -> HumaqConfig:
    """Defaults, then the preset the overrides name (`preset = "paper"`), then the rest of
    the overrides (nested tables as in defaults.toml), validated."""
    merged = default_config_dict()
    if overrides is not None:
        if not isinstance(overrides, dict):
            raise HumaqConfigError(
                f"humaq: expected a table of overrides, got {type(overrides).__name__}"
            )
        preset = overrides.get("preset", DEFAULT_PRESET)
        _merge(merged, preset_dict(preset), f"humaq (preset {preset})")
        _merge(merged, overrides, "humaq")
    config = _build(HumaqConfig, merged, "humaq")
    _check_cross_field(config)
    return config


def _merge(base: dict[str, Any], extra: dict[str, Any], where: str) -> None:
    for key, value in extra.items():
        path = f"{where}.{key}"
        if key not in base:
            known = ", ".join(sorted(base))
            raise HumaqConfigError(f"{path}: unknown key (known keys: {known})")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise HumaqConfigError(
                    f"{path}: expected a table, got {type(value).__name__} {value!r}"
                )
            _merge(base[key], value, path)
        else:
            base[key] = value


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise HumaqConfigError(f"{where}: unknown key(s) {unknown} (known: {sorted(names)})")
    values: dict[str, Any] = {}
    for f in fields(cls):
        path = f"{where}.{f.name}"
        if f.name not in data:
            raise HumaqConfigError(f"{path}: missing (expected {_describe(hints[f.name])})")
        hint = hints[f.name]
        if isinstance(hint, type) and is_dataclass(hint):
            if not isinstance(data[f.name], dict):
                raise HumaqConfigError(f"{path}: expected a table, got {data[f.name]!r}")
            values[f.name] = _build(hint, data[f.name], path)
        else:
            values[f.name] = _coerce(hint, data[f.name], dict(f.metadata), path)
    return cls(**values)


def _describe(hint: Any) -> str:
    if typing.get_origin(hint) is tuple:
        return f"a list of {typing.get_args(hint)[0].__name__}"
    return getattr(hint, "__name__", str(hint))


def _coerce(hint: Any, value: Any, meta: dict[str, Any], path: str) -> Any:
    if typing.get_origin(hint) is tuple:
        item_type = typing.get_args(hint)[0]
        if not isinstance(value, list | tuple):
            raise HumaqConfigError(f"{path}: expected {_describe(hint)}, got {value!r}")
        length = meta.get("length")
        if length is not None and len(value) != length:
            raise HumaqConfigError(
                f"{path}: expected {length} values, got {len(value)}: {list(value)!r}"
            )
        items = tuple(_scalar(item_type, v, meta, f"{path}[{i}]") for i, v in enumerate(value))
        if meta.get("increasing") and any(b <= a for a, b in itertools.pairwise(items)):
            raise HumaqConfigError(f"{path}: expected strictly increasing values, got {items!r}")
        return items
    return _scalar(hint, value, meta, path)


def _scalar(kind: Any, value: Any, meta: dict[str, Any], path: str) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            raise HumaqConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if kind is str:
        choices = meta.get("choices")
        if not isinstance(value, str) or (choices and value not in choices):
            raise HumaqConfigError(f"{path}: expected one of {list(choices or [])}, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise HumaqConfigError(f"{path}: expected an integer, got {value!r}")
        number: float = value
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise HumaqConfigError(f"{path}: expected a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise HumaqConfigError(f"{path}: expected a finite number, got {value!r}")
    else:  # pragma: no cover - a new field type must be taught here
        raise TypeError(f"{path}: unsupported config field type {kind!r}")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and (number < lo or (meta.get("exclusive_min") and number == lo)):
        bound = ">" if meta.get("exclusive_min") else ">="
        raise HumaqConfigError(f"{path}: expected a value {bound} {lo}, got {value!r}")
    if hi is not None and number > hi:
        raise HumaqConfigError(f"{path}: expected a value <= {hi}, got {value!r}")
    return number


def _check_cross_field(config: HumaqConfig) -> None:
    w = config.weights
    total = w.goal + w.obstacle + w.hunger
    if not math.isclose(total, 1.0, abs_tol=1e-9):
        raise HumaqConfigError(
            f"humaq.weights: expected goal + obstacle + hunger = 1 (eq. 4), got "
            f"{w.goal} + {w.obstacle} + {w.hunger} = {total}"
        )
    lr = config.learning
    if lr.init_high <= lr.init_low:
        raise HumaqConfigError(
            f"humaq.learning: expected init_low < init_high, got {lr.init_low} >= {lr.init_high}"
        )
    if lr.beta_min > lr.beta_initial:
        raise HumaqConfigError(
            f"humaq.learning: expected beta_min <= beta_initial, got "
            f"{lr.beta_min} > {lr.beta_initial}"
        )


def _to_dict(obj: Any) -> Any:
    if is_dataclass(obj):
        return {f.name: _to_dict(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple):
        return list(obj)
    return obj


__all__ = [
    "ArbiterConfig",
    "ExplorationConfig",
    "HumaqConfig",
    "HumaqConfigError",
    "HungerConfig",
    "InitOffsetConfig",
    "LearningConfig",
    "PriorConfig",
    "RanksConfig",
    "RepetitionConfig",
    "RewardsConfig",
    "SpeedConfig",
    "WeightsConfig",
    "ZonesConfig",
    "default_config_dict",
    "load_humaq_config",
    "preset_dict",
    "preset_names",
]
