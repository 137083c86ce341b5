"""What every baseline shares: percepts, the paper's rewards, the Modifier's rules, records.

A baseline differs from HuMAQ only in how it chooses and learns, so it reads the world exactly
as HuMAQ does — the core's state encodings (companion.humaq.states), eq. 3a/3b rewards
(companion.humaq.agents) and Modifier Rules I/II (companion.humaq.arbiters) — and the
comparison measures the learning, not a different sensor reading.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from companion.humaq.agents import (
    GoalSeekingAgent,
    HungerAgent,
    ObstacleAvoidanceAgent,
    QTable,
    Transition,
)
from companion.humaq.arbiters import PriorityArbiter
from companion.humaq.config import HumaqConfig
from companion.humaq.states import Percepts, RepetitionTracker, perceive
from companion.humaq.types import Decision, Observation, UpdateRecord

QChanges = dict[str, list[tuple[int, int, float, float]]]  # agent -> (state, action, old, new)


@dataclass(frozen=True)
class Choice:
    """A baseline's move for one sweep, with the learner's (state, action) to credit."""

    sector: int | None  # None = stand still
    speed_level: int
    state: int | None = None  # None: nothing to learn for this step
    action: int | None = None
    shutdown: bool = False
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Pending:
    """The step `decide` opened and `learn` closes."""

    obs: Observation
    percepts: Percepts
    decision: Decision
    state: int | None
    action: int | None


def _reward_agent(cls: type, n_states: int, n_actions: int) -> Any:
    """An agent whose table is never used: only its eq. 3a/3b/Hunger reward is."""
    return cls(QTable(np.zeros((n_states, n_actions)), np.zeros((n_states, n_actions), int)))


class BaselinePolicy:
    """Step bookkeeping for a baseline: subclasses implement `choose` and, to learn, `update`
    (per step, returns its Q changes) or `on_end_run` (per run).

    Unless `learns_shutdown`, shutdown follows a hand-coded Hunger rule (battery low), so those
    baselines compare driving, not battery management; the hard safety floor shuts every
    method down.
    """

    learns_shutdown: ClassVar[bool] = False
    # whose rewards (eq. 4 weighted) a learning baseline sums: a learner of where to go
    # takes the goal-seeking agent's alone (eq. 3b's distance term pays for driving about,
    # which would reward a wander as much as a way to the lamp)
    reward_agents: ClassVar[tuple[str, ...]] = ("goal", "obstacle", "hunger")

    def __init__(self, config: HumaqConfig, seed: int) -> None:
        self.config = config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.runs_completed = 0
        self._tracker = RepetitionTracker(
            config.repetition.window, config.repetition.tolerance_counts
        )
        self._pending: _Pending | None = None
        self._last: tuple[Observation, Percepts] | None = None
        self._index = 0
        self._agents = {
            "goal": _reward_agent(GoalSeekingAgent, 1024, 8),
            "obstacle": _reward_agent(ObstacleAvoidanceAgent, 250, 5),
            "hunger": _reward_agent(HungerAgent, 2, 2),
        }

    def choose(self, obs: Observation, percepts: Percepts) -> Choice:
        """The move for this sweep."""
        raise NotImplementedError

    def update(
        self, pending: _Pending, reward: float, next_percepts: Percepts, terminal: bool
    ) -> QChanges:
        return {}

    def on_end_run(self) -> None:
        """Episode-level learning (Monte Carlo returns, re-solving a model)."""

    def q_pairs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """agent -> (table when this policy was created, table now): for Tables VIII-XII."""
        return {}

    # --- Policy protocol --------------------------------------------------------------------

    def begin_run(self, run_index: int) -> None:
        self._tracker.reset()
        self._pending = None
        self._last = None
        self._index = 0

    def _percepts(self, obs: Observation) -> Percepts:
        """Percepts of `obs`, pushing its sweep into the repetition window exactly once: the
        observation that closes one step (learn) opens the next (decide)."""
        if self._last is None or self._last[0] is not obs:
            rep = self._tracker.push(max(obs.sweep.light))
            self._last = (obs, perceive(obs, rep, self.config))
        return self._last[1]

    def look(self, obs: Observation) -> None:
        """Baselines perceive each sweep on its own: an earlier one changes nothing."""

    def decide(self, obs: Observation) -> Decision:
        percepts = self._percepts(obs)
        if percepts.battery_critical or (percepts.battery_low and not self.learns_shutdown):
            choice = Choice(None, 0, shutdown=True, info={"rule": "battery low: shut down"})
        else:
            choice = self.choose(obs, percepts)
        decision = Decision(
            shutdown=choice.shutdown,
            sector=None if choice.shutdown else choice.sector,
            speed_level=0 if choice.shutdown else choice.speed_level,
            info={"percepts": percepts.to_json(), "state": choice.state,
                  "action": choice.action, **choice.info},
        )  # fmt: skip
        self._pending = _Pending(obs, percepts, decision, choice.state, choice.action)
        return decision

    def learn(self, next_obs: Observation, reached_goal: bool) -> UpdateRecord:
        if self._pending is None:
            raise RuntimeError("learn() called without a preceding decide()")
        pending, self._pending = self._pending, None
        self._index += 1
        next_percepts = self._percepts(next_obs)
        step = Transition(
            obs=pending.obs,
            next_obs=next_obs,
            percepts=pending.percepts,
            next_percepts=next_percepts,
            sector=pending.decision.sector,
            shutdown=pending.decision.shutdown,
            reached_goal=reached_goal,
            speed_level=pending.decision.speed_level,
        )
        raw = {name: agent.reward(step, self.config) for name, agent in self._agents.items()}
        weights = self.config.weights
        reward = sum(raw[name] * weights.of(name) for name in self.reward_agents)
        changes = {}
        if pending.state is not None:
            terminal = reached_goal or pending.decision.shutdown
            changes = self.update(pending, reward, next_percepts, terminal)
        return UpdateRecord(
            index=self._index,
            decision=pending.decision,
            rewards={"total": float(reward)},
            q_changes=changes,
            info={"raw_rewards": raw},
        )

    def end_run(self) -> None:
        self.on_end_run()
        self.runs_completed += 1
        self._pending = None

    def base_state(self) -> dict[str, Any]:
        return {"runs_completed": self.runs_completed, "rng": self.rng.bit_generator.state}

    def load_base_state(self, state: dict[str, Any]) -> None:
        self.runs_completed = int(state["runs_completed"])
        self.rng.bit_generator.state = state["rng"]

    def state_dict(self) -> dict[str, Any]:
        return self.base_state()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.load_base_state(state)

    def modify(self, rotation: int, level: int, percepts: Percepts) -> tuple[int | None, int, list]:
        """The Modifier's Rule I (blocked sector -> next bright one) and Rule II (speed cap)."""
        sector, creep, notes = PriorityArbiter.rule_one(rotation, percepts, self.config)
        if sector is None:
            return None, 0, notes
        speed, more = PriorityArbiter.rule_two(level, sector, percepts, self.config, creep)
        return sector, speed, notes + more
