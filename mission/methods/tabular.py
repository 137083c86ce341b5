"""The paper's Fig. 13 comparison methods: on-policy Monte Carlo control and dynamic
programming on a model estimated from experience.

Both learn the goal-seeking decision (the goal agent's state, action: drive toward sector k)
from the goal-seeking agent's own reward, start from the same innate values, explore on the
core's schedule, and move through the same Modifier (Rule I, Rule II's cap on a configured
speed level) as HuMAQ, so Fig. 13 compares learning rules, not sensing or speed control.

- `MonteCarlo`: first-visit MC control with an epsilon-soft policy (Sutton & Barto §5.4):
  Q(s, a) is the average of the returns that followed the first visit of (s, a) in each run;
  learning happens when a run ends.
- `ModelDP`: counts transitions and averages rewards of every (s, a) it tried, and when a run
  ends solves that estimated MDP by value iteration; between runs it acts epsilon-greedily on
  the solved Q. Untried actions keep their seeded initial values.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from companion.humaq.arbiters import PriorityArbiter
from companion.humaq.config import HumaqConfig
from companion.humaq.learner import innate_prior
from companion.humaq.states import Percepts, n_goal_states
from companion.humaq.types import N_SECTORS, Observation
from mission.methods.base import BaselinePolicy, Choice, QChanges, _Pending
from mission.methods.phototaxis import check_speed_level

TERMINAL = -1  # the absorbing state after the goal (or a shutdown)


class _GoalTabular(BaselinePolicy):
    """Epsilon-greedy over a Q table of goal states × rotations, through the Modifier."""

    reward_agents = ("goal",)  # they learn where to go: from the goal-seeking agent's reward
    ARRAYS: tuple[str, ...] = ("q", "q_initial")  # the state_dict beside base_state

    def __init__(self, config: HumaqConfig, seed: int, gamma: float, speed_level: int) -> None:
        super().__init__(config, seed)
        if not 0.0 <= float(gamma) <= 1.0:
            raise ValueError(f"gamma: expected a value in [0, 1], got {gamma!r}")
        self.gamma = float(gamma)
        self.speed_level = check_speed_level(config, speed_level, "speed_level")
        lr = config.learning
        self.q = self.rng.uniform(
            lr.init_low, lr.init_high, size=(n_goal_states(config), N_SECTORS)
        )
        # the same innate values as HuMAQ's goal-seeking agent, so the comparison is of the
        # learning rule, not of the starting point
        self.q += innate_prior("goal", self.q.shape[0], PriorityArbiter(), config)
        self.q_initial = self.q.copy()

    def choose(self, obs: Observation, percepts: Percepts) -> Choice:
        state = percepts.goal
        explore, pick = self.rng.random(), int(self.rng.integers(N_SECTORS))
        greedy = int(np.argmax(self.q[state]))
        epsilon = self.config.exploration.epsilon(self.runs_completed)  # HuMAQ's own schedule
        rotation = pick if explore < epsilon else greedy
        sector, speed, notes = self.modify(rotation, self.speed_level, percepts)
        info = {"rotation": rotation, "explored": rotation != greedy, "notes": notes}
        # credit the sector actually driven toward (as HuMAQ's goal agent); standing still
        # teaches nothing about a rotation
        return Choice(sector, speed, None if sector is None else state, sector, info=info)

    def q_pairs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {"goal": (self.q_initial, self.q)}

    def state_dict(self) -> dict[str, Any]:
        return {**self.base_state(), **{k: getattr(self, k).copy() for k in self.ARRAYS}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        q = np.asarray(state["q"], dtype=float)
        if q.shape != self.q.shape:
            raise ValueError(f"Q table: expected shape {self.q.shape}, got {q.shape}")
        self.load_base_state(state)
        for k in self.ARRAYS:
            setattr(self, k, np.asarray(state[k], dtype=getattr(self, k).dtype).copy())


class MonteCarlo(_GoalTabular):
    """On-policy first-visit Monte Carlo control, epsilon-soft."""

    ARRAYS = ("q", "q_initial", "returns_sum", "returns_n")

    def __init__(self, config: HumaqConfig, seed: int, gamma: float, speed_level: int) -> None:
        super().__init__(config, seed, gamma, speed_level)
        self.returns_sum = np.zeros_like(self.q)
        self.returns_n = np.zeros(self.q.shape, dtype=np.int64)
        self._episode: list[tuple[int, int, float]] = []

    def begin_run(self, run_index: int) -> None:
        super().begin_run(run_index)
        self._episode = []

    def update(
        self, pending: _Pending, reward: float, next_percepts: Percepts, terminal: bool
    ) -> QChanges:
        assert pending.state is not None and pending.action is not None
        self._episode.append((pending.state, pending.action, reward))
        return {}  # Monte Carlo learns only from complete returns, at the end of the run

    def on_end_run(self) -> None:
        g, first_visit = 0.0, {}
        for s, a, r in reversed(self._episode):
            g = r + self.gamma * g
            first_visit[(s, a)] = g  # an earlier visit overwrites a later one
        for (s, a), g in first_visit.items():
            self.returns_sum[s, a] += g
            self.returns_n[s, a] += 1
            self.q[s, a] = self.returns_sum[s, a] / self.returns_n[s, a]
        self._episode = []


class ModelDP(_GoalTabular):
    """Value iteration on the MDP estimated from every transition seen so far."""

    def __init__(self, config: HumaqConfig, seed: int, gamma: float, speed_level: int,
                 theta: float, max_sweeps: int) -> None:  # fmt: skip
        super().__init__(config, seed, gamma, speed_level)
        if theta <= 0 or max_sweeps < 1:
            raise ValueError(
                f"dp: expected theta > 0 and max_sweeps >= 1, got {theta!r}, {max_sweeps!r}"
            )
        self.theta, self.max_sweeps = float(theta), int(max_sweeps)
        self.counts: dict[tuple[int, int], dict[int, int]] = defaultdict(lambda: defaultdict(int))
        self.reward_sum: dict[tuple[int, int], float] = defaultdict(float)
        self.last_sweeps = 0

    def update(
        self, pending: _Pending, reward: float, next_percepts: Percepts, terminal: bool
    ) -> QChanges:
        assert pending.state is not None and pending.action is not None
        key = (pending.state, pending.action)
        self.counts[key][TERMINAL if terminal else next_percepts.goal] += 1
        self.reward_sum[key] += reward
        return {}  # the model is solved when the run ends

    def on_end_run(self) -> None:
        if not self.counts:
            return
        model = []  # (s, a, mean reward, next states, their probabilities)
        for (s, a), nexts in sorted(self.counts.items()):
            n = sum(nexts.values())
            targets = np.array(list(nexts), dtype=np.int64)
            probs = np.array([c / n for c in nexts.values()])
            model.append((s, a, self.reward_sum[(s, a)] / n, targets, probs))
        for sweep in range(1, self.max_sweeps + 1):
            v = self.q.max(axis=1)
            delta = 0.0
            for s, a, r, targets, probs in model:
                future = np.where(targets == TERMINAL, 0.0, v[np.maximum(targets, 0)])
                new = r + self.gamma * float(probs @ future)
                delta = max(delta, abs(new - self.q[s, a]))
                self.q[s, a] = new
            self.last_sweeps = sweep
            if delta < self.theta:
                break

    def state_dict(self) -> dict[str, Any]:
        keys = sorted(self.counts)
        transitions = [
            (s, a, t, c) for s, a in keys for t, c in sorted(self.counts[(s, a)].items())
        ]
        return {
            **super().state_dict(),
            "transitions": np.asarray(transitions, dtype=np.int64).reshape(-1, 4),
            "reward_keys": np.asarray(keys, dtype=np.int64).reshape(-1, 2),
            "reward_sums": np.asarray([self.reward_sum[k] for k in keys], dtype=float),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.counts = defaultdict(lambda: defaultdict(int))
        for s, a, t, c in np.asarray(state["transitions"], dtype=np.int64):
            self.counts[(int(s), int(a))][int(t)] = int(c)
        self.reward_sum = defaultdict(float)
        for (s, a), r in zip(np.asarray(state["reward_keys"]), state["reward_sums"], strict=True):
            self.reward_sum[(int(s), int(a))] = float(r)
