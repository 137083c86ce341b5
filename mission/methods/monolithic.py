"""The monolithic baseline: one Q-learner over the joint state and the joint action.

What HuMAQ's decomposition avoids: the joint state (goal state × obstacle state × hunger
state = 1024 × 250 × 2) with the joint action (shut down, or sector × speed level = 41) has
~21 M entries, so the table is kept sparse — a row is drawn from the seeded initial
distribution the first time its state is seen, exactly what a dense random table would hold
there. Learning is Watkins Q-learning with the core's learning-rate schedule, discount and
exploration, on the eq. 4 weighted sum of the three agents' rewards.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from companion.humaq.agents import N_SPEED_LEVELS, SHUTDOWN, select_action
from companion.humaq.arbiters import (
    JOINT_SHUTDOWN,
    N_JOINT_ACTIONS,
    decode_joint_action,
    joint_action,
)
from companion.humaq.config import HumaqConfig
from companion.humaq.states import N_HUNGER_STATES, N_OBSTACLE_STATES, Percepts
from companion.humaq.types import Observation
from mission.methods.base import BaselinePolicy, Choice, QChanges, _Pending


def joint_state(percepts: Percepts) -> int:
    """Index of (goal, obstacle, hunger) in the joint state space."""
    return (
        percepts.goal * N_OBSTACLE_STATES + percepts.obstacle
    ) * N_HUNGER_STATES + percepts.hunger


class SparseQ:
    """Q rows created on first sight from a seeded generator, with visit counts."""

    def __init__(self, n_actions: int, low: float, high: float, rng: np.random.Generator) -> None:
        self.n_actions, self.low, self.high, self.rng = n_actions, low, high, rng
        self.values: dict[int, np.ndarray] = {}
        self.visits: dict[int, np.ndarray] = {}
        self.initial: dict[int, np.ndarray] = {}

    def row(self, state: int) -> np.ndarray:
        if state not in self.values:
            row = self.rng.uniform(self.low, self.high, size=self.n_actions)
            self.values[state] = row
            self.visits[state] = np.zeros(self.n_actions, dtype=np.int64)
            self.initial[state] = row.copy()
        return self.values[state]

    def _stack(self, rows: dict[int, np.ndarray]) -> np.ndarray:
        """The rows seen so far, in state order."""
        if not rows:
            return np.zeros((0, self.n_actions))
        return np.stack([rows[k] for k in sorted(rows)])

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(initial, current) of every row seen so far, in state order."""
        return self._stack(self.initial), self._stack(self.values)

    def to_state(self) -> dict[str, Any]:
        return {
            "states": np.asarray(sorted(self.values), dtype=np.int64),
            "values": self._stack(self.values),
            "visits": self._stack(self.visits).astype(np.int64),
            "initial": self._stack(self.initial),
            "init_rng": self.rng.bit_generator.state,
        }

    def load(self, state: dict[str, Any]) -> None:
        keys = [int(k) for k in np.asarray(state["states"])]
        values, visits, initial = (np.asarray(state[k]) for k in ("values", "visits", "initial"))
        if values.shape != (len(keys), self.n_actions) or visits.shape != values.shape:
            raise ValueError(
                f"monolithic table: expected ({len(keys)}, {self.n_actions}) values and visits, "
                f"got {values.shape} and {visits.shape}"
            )
        self.values = {k: values[i].astype(float) for i, k in enumerate(keys)}
        self.visits = {k: visits[i].astype(np.int64) for i, k in enumerate(keys)}
        self.initial = {k: initial[i].astype(float) for i, k in enumerate(keys)}
        self.rng.bit_generator.state = state["init_rng"]


class Monolithic(BaselinePolicy):
    """One Watkins Q-learner over (goal, obstacle, hunger) states and the 41 joint actions."""

    learns_shutdown = True  # joint action 0, as HuMAQ's Hunger agent

    def __init__(self, config: HumaqConfig, seed: int) -> None:
        super().__init__(config, seed)
        init_rng = np.random.default_rng([self.seed, 1])  # its own stream: rows on first sight
        lr = config.learning
        self.table = SparseQ(N_JOINT_ACTIONS, lr.init_low, lr.init_high, init_rng)

    def _allowed(self, percepts: Percepts) -> np.ndarray:
        """Shut down only where Hunger may; never toward a sector in zone 0 (Rule I's safety
        half: the learner has no Modifier to steer it elsewhere, so those actions are masked)."""
        mask = np.ones(N_JOINT_ACTIONS, dtype=bool)
        for sector, zone in enumerate(percepts.sector_zones):
            if zone == 0:
                mask[joint_action(sector, 0) : joint_action(sector, N_SPEED_LEVELS - 1) + 1] = False
        hunger = self._agents["hunger"]
        mask[JOINT_SHUTDOWN] = bool(hunger.allowed(percepts.hunger, self.config)[SHUTDOWN])
        return mask

    def choose(self, obs: Observation, percepts: Percepts) -> Choice:
        state = joint_state(percepts)
        pick = select_action(self.table.row(state), self.config.exploration,
                             self.runs_completed, self.rng, self._allowed(percepts))  # fmt: skip
        decoded = decode_joint_action(pick.action)
        info = {"explored": pick.explored}
        if decoded is None:
            return Choice(None, 0, state, pick.action, shutdown=True, info=info)
        sector, level = decoded
        # executed as chosen, except Rule II's cap, which protects the hardware
        cap = self.config.zones.speed_cap_by_zone[percepts.sector_zones[sector]]
        return Choice(sector, min(level, cap), state, pick.action, info=info)

    def update(
        self, pending: _Pending, reward: float, next_percepts: Percepts, terminal: bool
    ) -> QChanges:
        s, a = pending.state, pending.action
        assert s is not None and a is not None
        row = self.table.row(s)
        future = 0.0
        if not terminal:
            nxt = self.table.row(joint_state(next_percepts))
            future = float(nxt[self._allowed(next_percepts)].max())
        visits = self.table.visits[s]
        old = float(row[a])
        beta = self.config.learning.beta(int(visits[a]))
        row[a] = old + beta * (reward + self.config.learning.gamma * future - old)
        visits[a] += 1
        return {"joint": [(s, a, old, float(row[a]))]}

    def q_pairs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {"joint": self.table.pairs()}

    def state_dict(self) -> dict[str, Any]:
        return {**self.base_state(), "table": self.table.to_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.load_base_state(state)
        self.table.load(state["table"])
