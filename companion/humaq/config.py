"""Typed configuration of the HuMAQ learning core.

The defaults live in `defaults.toml` beside this module (every number documented there); the
Sections below only declare types and valid ranges, so there is one place to read what a
value means (a new key: one line there, one line here). `load_humaq_config` lays the preset
the caller names and then the caller's table (the companion's `[humaq]` section, a campaign
method's overrides) on the defaults; unknown keys, wrong types and out-of-range values are
errors naming the key, what was expected and what was seen.
"""

from __future__ import annotations

import math
from importlib import resources
from typing import Annotated, Any, Literal

from msgspec import Meta

import tomlconf
from tomlconf import Count, Fraction, NonNegative, Positive, Section, check, increasing

N_SPEED_LEVELS = 5  # Table VI
N_ZONES = 5  # Table IV


class HumaqConfigError(tomlconf.ConfigError):
    """A [humaq] configuration value is missing, unknown, of the wrong type or out of range."""


class PerAgent(Section):
    """A table with one value per agent (its keys are the agents' names)."""

    def of(self, agent: str) -> float:
        """The value of agent `agent` ("goal", "obstacle" or "hunger")."""
        return float(getattr(self, agent))


class InitOffsetConfig(PerAgent):
    """Per-agent shift of the initial random table (optimistic initial values)."""

    goal: float
    obstacle: float
    hunger: float


class PriorConfig(Section):
    """Innate initial values laid on the random table: instinct first, learning refines it."""

    goal_toward_brightest: NonNegative
    goal_rank_share: Fraction
    goal_repeating_b1_share: Fraction
    obstacle_per_speed_level: NonNegative


class LearningConfig(Section):
    """Watkins update: discount, learning-rate schedule, initial random table."""

    gamma: Fraction
    beta_initial: Fraction
    beta_decay: NonNegative
    beta_min: Fraction
    init_low: float
    init_high: float
    replay_passes: Count
    replay_lambda: Fraction
    init_offset: InitOffsetConfig
    prior: PriorConfig

    def __post_init__(self) -> None:
        below = f"< init_high ({self.init_high})"
        check(self.init_low < self.init_high, "init_low", below, self.init_low)
        floor = f"<= beta_initial ({self.beta_initial})"
        check(self.beta_min <= self.beta_initial, "beta_min", floor, self.beta_min)

    def beta(self, visits: int) -> float:
        """Learning rate for the update of a (state, action) pair already updated `visits` times."""
        return max(self.beta_min, self.beta_initial / (1.0 + self.beta_decay * visits))


class ExplorationConfig(Section):
    """Action selection and its decay across runs."""

    strategy: Literal["epsilon_greedy", "softmax"]
    epsilon_initial: Fraction
    epsilon_decay: Fraction
    epsilon_min: Fraction
    floor_speed: bool
    temperature_initial: Positive
    temperature_decay: Fraction
    temperature_min: Positive
    repeating_epsilon: Fraction
    count_bonus: NonNegative

    def epsilon(self, runs_completed: int) -> float:
        """Exploration probability for a run after `runs_completed` earlier runs."""
        return max(self.epsilon_min, self.epsilon_initial * self.epsilon_decay**runs_completed)

    def for_speed(self) -> ExplorationConfig:
        """The exploration of the speed choice: without the floor unless `floor_speed` (the
        loops the floor breaks are in where the rover goes)."""
        return self if self.floor_speed else self.replace(epsilon_min=0.0)

    def temperature(self, runs_completed: int) -> float:
        """Softmax temperature for a run after `runs_completed` earlier runs."""
        return max(
            self.temperature_min, self.temperature_initial * self.temperature_decay**runs_completed
        )


class ArbiterConfig(Section):
    """Which arbiter combines the agents, and its options."""

    name: Literal["priority", "sum_q", "w_learning"]
    all_blocked: Literal["stand_still", "clearest"]
    rule_one: Literal["fallback", "mask"]
    dark_view: Literal["learn", "wander"]
    dark_repeat_turn: bool
    glimmer_before_turn: bool
    dark_turn_hold: bool
    w_learning_rate: Fraction


class WeightsConfig(PerAgent):
    """Eq. 4 weights of the agents' rewards in Case II."""

    goal: Fraction
    obstacle: Fraction
    hunger: Fraction

    def __post_init__(self) -> None:
        weights = (self.goal, self.obstacle, self.hunger)
        eq4 = "goal + obstacle + hunger = 1 (eq. 4)"
        check(math.isclose(sum(weights), 1.0, abs_tol=1e-9), "", eq4, weights)


class RewardsConfig(Section):
    """Eq. 3a/3b terms shared by the goal-seeking and obstacle-avoidance agents."""

    no_repetition: float
    repetition: float
    repetition_scale: NonNegative
    goal_reached: float
    light_gain: Literal["moved_direction", "brightest_on_arrival", "brightest", "potential"]
    light_gain_scale: NonNegative
    max_range_cm: Positive
    speed_bonus: NonNegative
    step_cost: NonNegative

    def repetition_term(self, repeated: bool) -> float:
        """The +10 / -20 (times scale) term for the next state's repetition percept."""
        base = self.repetition if repeated else self.no_repetition
        return base * self.repetition_scale


class RanksConfig(Section):
    """How the goal-seeking state ranks the sweep's sectors (b1, b2, b3)."""

    dark_margin_counts: NonNegative
    dark_margin_sigmas: NonNegative
    glimmer_counts: NonNegative
    b1_clearance_edges_cm: tuple[NonNegative, ...]

    def __post_init__(self) -> None:
        increasing("b1_clearance_edges_cm", self.b1_clearance_edges_cm)

    @property
    def clearance_classes(self) -> int:
        """How many clearance classes the goal state tells apart (1 = the paper's state)."""
        return len(self.b1_clearance_edges_cm) + 1


class RepetitionConfig(Section):
    """The repetition percept: brightest reading unchanged over a window of sweeps."""

    window: Annotated[int, Meta(ge=2, le=1000)]
    tolerance_counts: NonNegative


class ZonesConfig(Section):
    """Table IV zone edges and Rule II's speed cap per zone."""

    edges_cm: Annotated[
        tuple[NonNegative, ...], Meta(min_length=N_ZONES - 1, max_length=N_ZONES - 1)
    ]
    speed_cap_by_zone: Annotated[
        tuple[Annotated[int, Meta(ge=0, le=N_SPEED_LEVELS - 1)], ...],
        Meta(min_length=N_ZONES, max_length=N_ZONES),
    ]

    def __post_init__(self) -> None:
        increasing("edges_cm", self.edges_cm)


class SpeedConfig(Section):
    """Table VI speed levels."""

    levels_rpm: Annotated[
        tuple[NonNegative, ...], Meta(min_length=N_SPEED_LEVELS, max_length=N_SPEED_LEVELS)
    ]

    def __post_init__(self) -> None:
        increasing("levels_rpm", self.levels_rpm)

    def rpm(self, level: int) -> float:
        """Wheel RPM of speed level `level` (0..4)."""
        if not 0 <= level < len(self.levels_rpm):
            raise ValueError(f"speed level must be 0..{len(self.levels_rpm) - 1}, got {level!r}")
        return self.levels_rpm[level]


class HungerConfig(Section):
    """The project's rewards for the Hunger agent (the paper defines none)."""

    reward_continue_ok: float
    reward_continue_low: float
    reward_shutdown_low: float
    reward_shutdown_ok: float
    reward_reached_critical: float
    allow_shutdown_when_fine: bool


class HumaqConfig(Section):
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
        return tomlconf.to_table(self)


def default_config_dict() -> dict[str, Any]:
    """The parsed `defaults.toml`."""
    return tomlconf.packaged(__package__, "defaults.toml")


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
        choices = ", ".join(map(repr, names))
        raise HumaqConfigError(f"humaq.preset: expected one of {choices}, got {name!r}")
    return tomlconf.packaged(__package__, f"presets/{name}.toml")


def load_humaq_config(overrides: dict[str, Any] | None = None) -> HumaqConfig:
    """Defaults, then the preset the overrides name (`preset = "paper"`), then the rest of
    the overrides (nested tables as in defaults.toml), validated."""
    overrides = {} if overrides is None else overrides
    if not isinstance(overrides, dict):
        raise HumaqConfigError(
            f"humaq: expected a table of overrides, got {type(overrides).__name__}"
        )
    preset = overrides.get("preset", DEFAULT_PRESET)
    layers = [
        ("", default_config_dict()),
        (f"preset {preset}", preset_dict(preset)),
        ("", overrides),
    ]
    return tomlconf.build(HumaqConfig, layers, HumaqConfigError, root="humaq")
