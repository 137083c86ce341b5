"""The environment's spaces: what the companion reads, as numbers; what it can do, as indices.

Action `sector * n_levels + level` turns to sector `sector` of the last sweep (0 = the bow,
clockwise, 45 degrees apart) and drives one step at speed level `level` (Table VI); the next
index stands still for one update (what the Modifier's Rule I does when every way is blocked),
and, when enabled, the last one is the Hunger agent's shutdown. These are the decisions the
companion's controller carries out, so any campaign method's `Decision` has an index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from companion.config import CompanionConfig
from companion.humaq.config import HumaqConfig
from companion.humaq.states import N_HUNGER_STATES, N_OBSTACLE_STATES, Percepts, n_goal_states
from companion.humaq.types import N_SECTORS, Decision, Observation
from mission.methods.base import Choice

HEADING_MAX_DEG = 360.0
N_SENSORS = 2 * N_SECTORS + 2  # light[8], range_cm[8], battery_v, heading_deg


@dataclass(frozen=True)
class ActionSet:
    """Index <-> decision, for a given number of speed levels."""

    n_levels: int
    shutdown: bool

    @property
    def stand_still(self) -> int:
        return N_SECTORS * self.n_levels

    @property
    def n(self) -> int:
        return self.stand_still + 1 + int(self.shutdown)

    def choice(self, action: int) -> Choice:
        """The controller's move for `action` (raises for an index outside the space)."""
        if not 0 <= action < self.n:
            raise ValueError(f"action expected an integer in [0, {self.n - 1}], got {action!r}")
        if action == self.stand_still:
            return Choice(None, 0, info={"action": action, "rule": "stand still"})
        if action > self.stand_still:
            return Choice(None, 0, shutdown=True, info={"action": action, "rule": "shut down"})
        sector, level = divmod(action, self.n_levels)
        return Choice(sector, level, info={"action": action})

    def index(self, decision: Decision) -> int:
        """The action that makes the controller do what `decision` says. A shutdown maps to
        standing still when the set has no shutdown action."""
        if decision.shutdown:
            return self.stand_still + 1 if self.shutdown else self.stand_still
        if decision.sector is None:
            return self.stand_still
        if not 0 <= decision.speed_level < self.n_levels:
            raise ValueError(
                f"decision speed level expected 0..{self.n_levels - 1}, "
                f"got {decision.speed_level!r}"
            )
        return decision.sector * self.n_levels + decision.speed_level

    def describe(self, action: int) -> str:
        c = self.choice(action)
        return c.info.get("rule") or f"sector {c.sector} level {c.speed_level}"


@dataclass(frozen=True)
class SensorBounds:
    """The Box's limits, from the companion's configuration (its sensors' valid ranges)."""

    light_max: float
    range_max_cm: float
    battery_max_v: float

    @classmethod
    def of(cls, config: CompanionConfig) -> SensorBounds:
        s = config.sensors
        return cls(s.light.max_value, s.range.max_range_cm, s.battery.max_valid_v)

    def high(self) -> np.ndarray:
        limits = [self.light_max] * N_SECTORS + [self.range_max_cm] * N_SECTORS
        return np.array([*limits, self.battery_max_v, HEADING_MAX_DEG], dtype=np.float64)

    def box(self) -> spaces.Box:
        return spaces.Box(np.zeros(N_SENSORS), self.high(), dtype=np.float64)

    def sensors(self, obs: Observation) -> np.ndarray:
        """light, range per sector, battery (0 while unknown), heading: clipped to the Box."""
        s = obs.sweep
        battery = 0.0 if obs.battery_v is None else obs.battery_v
        values = np.array([*s.light, *s.range_cm, battery, s.heading_deg], dtype=np.float64)
        return np.clip(values, 0.0, self.high())


def state_space(config: HumaqConfig) -> spaces.MultiDiscrete:
    """The HuMAQ discrete state: (goal-seeking, obstacle-avoidance, hunger), paper Tables II,
    IV, V; the goal-seeking count follows the configuration (its clearance classes)."""
    return spaces.MultiDiscrete([n_goal_states(config), N_OBSTACLE_STATES, N_HUNGER_STATES])


def state_of(percepts: Percepts) -> np.ndarray:
    return np.array([percepts.goal, percepts.obstacle, percepts.hunger], dtype=np.int64)
