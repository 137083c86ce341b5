"""The three HuMAQ agents: their Q-tables, action selection, rewards and learning rules.

Each agent owns one table Q[state, action] plus the visit count of every entry (the learning
rate decays with visits). The priority arbiter gives each agent its own actions (8 rotations,
5 speed levels, continue / shut down); the joint arbiters widen every table to the joint
action space. Rewards are the paper's eq. 3a / 3b for goal-seeking and obstacle-avoidance and
the project's own for Hunger (see defaults.toml [hunger]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.humaq.config import ExplorationConfig, HumaqConfig, LearningConfig
from companion.humaq.states import (
    N_GOAL_STATES,
    N_HUNGER_STATES,
    N_OBSTACLE_STATES,
    Percepts,
    n_goal_states,
    sector_toward,
)
from companion.humaq.types import N_SECTORS, Observation

N_SPEED_LEVELS = 5  # Table VI
CONTINUE, SHUTDOWN = 0, 1  # Hunger's actions
# rewards.light_gain: eq. 3a's gain read off the brightest sectors (every update / arrival only)
LIGHT_GAIN_BRIGHTEST = "brightest"
LIGHT_GAIN_BRIGHTEST_ON_ARRIVAL = "brightest_on_arrival"
LIGHT_GAIN_POTENTIAL = "potential"  # gamma * brightest after - brightest before (Ng et al. 1999)

QChange = tuple[int, int, float, float]  # (state, action, old, new)


class QTable:
    """Q values with per-entry visit counts, and the two update rules the arbiters use."""

    def __init__(self, values: np.ndarray, visits: np.ndarray) -> None:
        if values.ndim != 2 or values.shape != visits.shape:
            raise ValueError(
                f"Q values and visits must be 2-D of one shape, got {values.shape} and "
                f"{visits.shape}"
            )
        self.values = np.array(values, dtype=np.float64)
        self.visits = np.array(visits, dtype=np.int64)

    @classmethod
    def random(
        cls,
        n_states: int,
        n_actions: int,
        learning: LearningConfig,
        rng: np.random.Generator,
        offset: float = 0.0,
    ) -> QTable:
        """Set A's seeded random table: uniform in [init_low, init_high) plus `offset`."""
        values = offset + rng.uniform(
            learning.init_low, learning.init_high, size=(n_states, n_actions)
        )
        return cls(values, np.zeros((n_states, n_actions), dtype=np.int64))

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape  # type: ignore[return-value]

    def best_value(self, state: int, allowed: np.ndarray | None = None) -> float:
        """max_b Q(state, b) over the allowed actions."""
        row = self.values[state]
        return float(row[allowed].max() if allowed is not None else row.max())

    def watkins(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int | None,
        learning: LearningConfig,
        next_allowed: np.ndarray | None = None,
        discount: float | None = None,
    ) -> QChange:
        """Q(x,a) += beta(n) * (r + gamma * max_b Q(x',b) - Q(x,a)); terminal if next_state is
        None (no bootstrap). `discount` replaces gamma for an action that lasted several
        updates (gamma^k, with `reward` the discounted sum of its k rewards)."""
        future = 0.0 if next_state is None else self.best_value(next_state, next_allowed)
        gamma = learning.gamma if discount is None else discount
        return self._move(state, action, reward + gamma * future, learning)

    def move_toward(
        self, state: int, action: int, target: float, learning: LearningConfig
    ) -> QChange:
        """Q(x,a) += beta(n) * (target - Q(x,a)), for a target computed by the caller (the
        replay's lambda-return)."""
        return self._move(state, action, target, learning)

    def sarsa(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int | None,
        next_action: int | None,
        learning: LearningConfig,
    ) -> QChange:
        """Q(x,a) += beta(n) * (r + gamma * Q(x',a') - Q(x,a)); terminal if next_state is None."""
        if next_state is None or next_action is None:
            future = 0.0
        else:
            future = float(self.values[next_state, next_action])
        return self._move(state, action, reward + learning.gamma * future, learning)

    def _move(self, state: int, action: int, target: float, learning: LearningConfig) -> QChange:
        old = float(self.values[state, action])
        beta = learning.beta(int(self.visits[state, action]))
        new = old + beta * (target - old)
        self.values[state, action] = new
        self.visits[state, action] += 1
        return (int(state), int(action), old, float(new))


@dataclass(frozen=True)
class Selection:
    """One agent's (or arbiter's) choice, with whether it departed from the greedy action."""

    action: int
    greedy: int
    explored: bool


def greedy_action(row: np.ndarray, allowed: np.ndarray | None = None) -> int:
    """argmax over the allowed actions; equal values -> the lowest action number."""
    if allowed is None:
        return int(np.argmax(row))
    candidates = np.flatnonzero(allowed)
    if candidates.size == 0:
        raise ValueError("no allowed action to choose from")
    return int(candidates[np.argmax(row[candidates])])


def select_action(
    row: np.ndarray,
    exploration: ExplorationConfig,
    runs_completed: int,
    rng: np.random.Generator,
    allowed: np.ndarray | None = None,
    epsilon_floor: float = 0.0,
    visits: np.ndarray | None = None,
) -> Selection:
    """Epsilon-greedy or softmax choice over one table row, decayed by the runs completed;
    epsilon-greedy explores at least `epsilon_floor` (the stuck rover's, see
    `ExplorationConfig.repeating_epsilon`).

    Always draws the same number of variates from `rng` for a given strategy, so a replay
    with the same generator state makes the same choice.

    With `visits` and `exploration.count_bonus` c > 0 the choice is made on
    Q(x,a) + c / sqrt(1 + n(x,a)): an action tried less often in this state looks better, so a
    rover that keeps meeting the same view (a trap) tries what it has not tried, while an
    action far ahead in value is left alone."""
    if visits is not None and exploration.count_bonus > 0.0:
        row = row + exploration.count_bonus / np.sqrt(1.0 + visits)
    greedy = greedy_action(row, allowed)
    candidates = np.arange(row.size) if allowed is None else np.flatnonzero(allowed)
    if exploration.strategy == "epsilon_greedy":
        epsilon = max(exploration.epsilon(runs_completed), epsilon_floor)
        explore_draw, pick = rng.random(), rng.integers(candidates.size)
        action = int(candidates[pick]) if explore_draw < epsilon else greedy
    else:
        temperature = exploration.temperature(runs_completed)
        q = row[candidates]
        weights = np.exp((q - q.max()) / temperature)
        action = int(candidates[rng.choice(candidates.size, p=weights / weights.sum())])
    return Selection(action=action, greedy=greedy, explored=action != greedy)


@dataclass(frozen=True)
class Transition:
    """One completed step as the reward functions see it."""

    obs: Observation
    next_obs: Observation
    percepts: Percepts
    next_percepts: Percepts
    sector: int | None  # sector moved toward (relative to the bow at decision time); None = still
    shutdown: bool
    reached_goal: bool
    speed_level: int = 0  # the level executed (after Rule II); only rewards.speed_bonus reads it

    def moved_sector_in_next_sweep(self) -> int | None:
        """The sector of the next sweep pointing in the absolute direction the rover moved."""
        if self.sector is None:
            return None
        return sector_toward(
            self.next_obs.sweep.heading_deg, self.obs.sweep.heading_deg, self.sector
        )


class Agent:
    """An agent: a named table over its states, and how it reads its state off the percepts."""

    name: str = ""
    n_states: int = 0  # the paper's count; `states_for` may widen it by configuration

    def __init__(self, table: QTable, config: HumaqConfig | None = None) -> None:
        expected = self.n_states if config is None else self.states_for(config)
        if table.shape[0] != expected:
            raise ValueError(f"{self.name} table must have {expected} states, got {table.shape[0]}")
        self.table = table

    @classmethod
    def states_for(cls, config: HumaqConfig) -> int:
        """How many states this agent's table has under `config`."""
        return cls.n_states

    def state(self, percepts: Percepts) -> int:
        raise NotImplementedError

    def reward(self, step: Transition, config: HumaqConfig) -> float:
        """The agent's raw (unweighted) reward for `step`."""
        raise NotImplementedError


class GoalSeekingAgent(Agent):
    """Light seeking: states (b1, b2, b3, rep), actions rotate k*45 degrees clockwise."""

    name = "goal"
    n_states = N_GOAL_STATES
    n_actions = N_SECTORS

    @classmethod
    def states_for(cls, config: HumaqConfig) -> int:
        return n_goal_states(config)

    def state(self, percepts: Percepts) -> int:
        return percepts.goal

    def reward(self, step: Transition, config: HumaqConfig) -> float:
        """Eq. 3a: light gain in the direction moved (the same absolute heading in both sweeps),
        plus the repetition term, plus the goal bonus on arrival. `rewards.light_gain` (a
        project option) may read the gain off the sweeps' brightest sectors instead: on the
        arriving update only, or on every update (defaults.toml [rewards])."""
        if step.shutdown:
            return 0.0
        rewards = config.rewards
        reward = rewards.repetition_term(bool(step.next_percepts.rep))
        after = step.moved_sector_in_next_sweep()
        brightest = rewards.light_gain == LIGHT_GAIN_BRIGHTEST or (
            step.reached_goal and rewards.light_gain == LIGHT_GAIN_BRIGHTEST_ON_ARRIVAL
        )
        if after is not None and step.sector is not None:
            before, now = step.obs.sweep.light, step.next_obs.sweep.light
            if rewards.light_gain == LIGHT_GAIN_POTENTIAL:
                gain = config.learning.gamma * max(now) - max(before)
            elif brightest:
                gain = max(now) - max(before)
            else:
                gain = now[after] - before[step.sector]
            reward += rewards.light_gain_scale * gain
        if step.reached_goal:
            reward += rewards.goal_reached
        return float(reward - rewards.step_cost)


class ObstacleAvoidanceAgent(Agent):
    """Obstacle avoidance: states (zone(b1), zone(b2), zone(b3), rep), actions speed levels."""

    name = "obstacle"
    n_states = N_OBSTACLE_STATES
    n_actions = N_SPEED_LEVELS

    def state(self, percepts: Percepts) -> int:
        return percepts.obstacle

    def reward(self, step: Transition, config: HumaqConfig) -> float:
        """Eq. 3b: the free distance (cm, clipped to the sensor's range) in the direction moved,
        read from the next sweep, plus the repetition term, plus (a project option, 0 by
        default) `rewards.speed_bonus` times the executed level's share of the top speed."""
        if step.shutdown:
            return 0.0
        reward = config.rewards.repetition_term(bool(step.next_percepts.rep))
        after = step.moved_sector_in_next_sweep()
        if after is not None:
            distance = step.next_obs.sweep.range_cm[after]
            reward += min(max(distance, 0.0), config.rewards.max_range_cm)
        if step.sector is not None and config.rewards.speed_bonus > 0.0:
            top_rpm = config.speed.levels_rpm[-1]
            reward += config.rewards.speed_bonus * config.speed.rpm(step.speed_level) / top_rpm
        return float(reward)


class HungerAgent(Agent):
    """Battery: states fine / low, actions continue / shut down."""

    name = "hunger"
    n_states = N_HUNGER_STATES
    n_actions = 2

    def state(self, percepts: Percepts) -> int:
        return percepts.hunger

    def allowed(self, state: int, config: HumaqConfig) -> np.ndarray:
        """Shutting down a healthy rover is not an option unless configured."""
        allowed = np.ones(self.n_actions, dtype=bool)
        if state == 0 and not config.hunger.allow_shutdown_when_fine:
            allowed[SHUTDOWN] = False
        return allowed

    def reward_for(self, state: int, action: int, step: Transition, config: HumaqConfig) -> float:
        """The project's Hunger rewards (defaults.toml [hunger])."""
        h = config.hunger
        if action == SHUTDOWN:
            return h.reward_shutdown_low if state == 1 else h.reward_shutdown_ok
        reward = h.reward_continue_low if state == 1 else h.reward_continue_ok
        if step.next_percepts.battery_critical:
            reward += h.reward_reached_critical
        return float(reward)

    def reward(self, step: Transition, config: HumaqConfig) -> float:
        action = SHUTDOWN if step.shutdown else CONTINUE
        return self.reward_for(step.percepts.hunger, action, step, config)


AGENT_TYPES: dict[str, type[Agent]] = {
    "hunger": HungerAgent,
    "obstacle": ObstacleAvoidanceAgent,
    "goal": GoalSeekingAgent,
}
AGENT_NAMES = ("hunger", "obstacle", "goal")  # priority order
