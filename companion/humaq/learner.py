"""`HuMAQ`: the three agents under an arbiter, presented as a `Policy` to the controller.

One step: `decide(obs)` reads the percepts, asks the arbiter for the refined action and keeps
the step open; after the rover acted and swept again, `learn(next_obs, reached_goal)` computes
the rewards from both sweeps, updates the tables and returns the `UpdateRecord`. All
randomness (the fresh table, exploration) comes from the one generator given to the
constructor, so the same generator state and observations reproduce every decision (replay).

The battery safety floor sits above any arbiter: an observation with `battery_critical`
shuts the rover down whatever the tables say, and that forced step teaches nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.humaq.agents import AGENT_NAMES, AGENT_TYPES, Agent, QTable, Transition
from companion.humaq.arbiters import Arbiter, Arbitration, Context, Learned, make_arbiter
from companion.humaq.config import HumaqConfig
from companion.humaq.states import (
    N_RANKED,
    Percepts,
    RepetitionTracker,
    decode_goal_state,
    perceive,
    split_goal_state,
)
from companion.humaq.types import Decision, Observation, UpdateRecord

POLICY_SCHEMA = "humaq-policy"
POLICY_VERSION = 1


class PolicyStateError(ValueError):
    """A state dict does not fit this policy (wrong schema, arbiter, table shapes)."""


@dataclass
class _OpenStep:
    obs: Observation
    percepts: Percepts
    decision: Decision
    arbitration: Arbitration | None  # None: the safety floor decided


class HuMAQ:
    """Human-like gradual Multi-Agent Q-learning (implements `companion.humaq.types.Policy`)."""

    def __init__(
        self,
        config: HumaqConfig,
        rng: np.random.Generator,
        arbiter: Arbiter | str | None = None,
    ) -> None:
        """A fresh policy: seeded random tables drawn from `rng` (set A), no runs completed.

        `arbiter` overrides `config.arbiter.name` (an `Arbiter` instance or its name)."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.config = config
        self.rng = rng
        if arbiter is None:
            arbiter = config.arbiter.name
        self.arbiter = make_arbiter(arbiter) if isinstance(arbiter, str) else arbiter
        widths = self.arbiter.action_widths()
        self.agents: dict[str, Agent] = {
            name: AGENT_TYPES[name](
                QTable.random(
                    AGENT_TYPES[name].states_for(config),
                    widths[name],
                    config.learning,
                    rng,
                    config.learning.init_offset.of(name),
                ),
                config,
            )
            for name in AGENT_NAMES
        }
        for name, agent in self.agents.items():
            agent.table.values += innate_prior(name, agent.table.shape[0], self.arbiter, config)
        self.runs_completed = 0
        self.updates_total = 0
        self.arbiter.fresh_state(self._context())
        self._tracker = RepetitionTracker(
            config.repetition.window, config.repetition.tolerance_counts
        )
        self._seen: tuple[Observation, Percepts] | None = None
        self._open: _OpenStep | None = None
        self._run_index: int | None = None
        self._update_index = 0

    # --- Policy -------------------------------------------------------------------------

    def begin_run(self, run_index: int) -> None:
        """Start a run. `run_index` is the caller's label (logged); exploration decays with
        the persisted count of completed runs, so a fresh table always explores like set A."""
        self._run_index = int(run_index)
        self._tracker.reset()
        self._seen = None
        self._open = None
        self._update_index = 0
        self.arbiter.begin_run()

    def look(self, obs: Observation) -> None:
        """An earlier sweep of the run's first view: the one a glimmer in the first decision
        is checked against (it does not count for repetition, which the rover's moves
        measure)."""
        if self._run_index is None or self._update_index or self._open is not None:
            raise RuntimeError("HuMAQ.look() is for the sweeps before a run's first decision")
        self._seen = (obs, perceive(obs, 0, self.config))

    def decide(self, obs: Observation) -> Decision:
        """The refined action for `obs`; the step stays open until `learn`."""
        if self._run_index is None:
            raise RuntimeError("HuMAQ.decide() called before begin_run()")
        if self._open is not None:
            raise RuntimeError("HuMAQ.decide() called twice without learn() in between")
        percepts = self._perceive(obs)
        if obs.battery_critical:
            arbitration = None
            decision = Decision(
                shutdown=True,
                sector=None,
                speed_level=0,
                info=self._info(percepts, None, safety_floor=True),
            )
        else:
            arbitration = self.arbiter.decide(self.agents, percepts, self._context())
            decision = Decision(
                shutdown=arbitration.shutdown,
                sector=arbitration.sector,
                speed_level=arbitration.speed_level,
                info=self._info(percepts, arbitration, safety_floor=False),
            )
        self._open = _OpenStep(obs, percepts, decision, arbitration)
        return decision

    def learn(self, next_obs: Observation, reached_goal: bool) -> UpdateRecord:
        """Close the open step with the sweep that followed it. After a shutdown decision call
        it too (with the last observation): the update is terminal and credits Hunger."""
        step_open = self._open
        if step_open is None:
            raise RuntimeError("HuMAQ.learn() called without an open decide()")
        next_percepts = self._perceive(next_obs, new_sweep=True)
        decision = step_open.decision
        step = Transition(
            obs=step_open.obs,
            next_obs=next_obs,
            percepts=step_open.percepts,
            next_percepts=next_percepts,
            sector=decision.sector,
            shutdown=decision.shutdown,
            reached_goal=bool(reached_goal),
            speed_level=decision.speed_level,
        )
        terminal = decision.shutdown or bool(reached_goal) or next_percepts.battery_critical
        if step_open.arbitration is None:
            learned = Learned(rewards={}, raw_rewards={}, q_changes={}, info={"case": "floor"})
        else:
            learned = self.arbiter.learn(
                self.agents, step_open.arbitration, step, terminal, self._context()
            )
        self._open = None
        self._update_index += 1
        self.updates_total += 1
        return UpdateRecord(
            index=self._update_index,
            decision=decision,
            rewards=dict(learned.rewards),
            q_changes={name: list(changes) for name, changes in learned.q_changes.items()},
            info={
                "raw_rewards": dict(learned.raw_rewards),
                "terminal": terminal,
                "reached_goal": bool(reached_goal),
                "moved_sector_after": step.moved_sector_in_next_sweep(),
                "next_percepts": next_percepts.to_json(),
                **learned.info,
            },
        )

    def end_run(self) -> None:
        """Count the run (exploration decays across runs); an open step is dropped."""
        if self._run_index is not None:
            self.arbiter.end_run(self.agents, self._context())
            self.runs_completed += 1
        self._open = None
        self._run_index = None

    def state_dict(self) -> dict[str, Any]:
        """Tables, visit counts and exploration state (completed runs), copied."""
        return {
            "schema": POLICY_SCHEMA,
            "version": POLICY_VERSION,
            "arbiter": self.arbiter.name,
            "runs_completed": self.runs_completed,
            "updates_total": self.updates_total,
            "agents": {
                name: {"q": agent.table.values.copy(), "visits": agent.table.visits.copy()}
                for name, agent in self.agents.items()
            },
            "arbiter_state": self.arbiter.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Adopt a stored policy state; PolicyStateError says what does not fit."""
        _expect(state.get("schema") == POLICY_SCHEMA, "schema", POLICY_SCHEMA, state.get("schema"))
        _expect(
            state.get("version") == POLICY_VERSION, "version", POLICY_VERSION, state.get("version")
        )
        _expect(
            state.get("arbiter") == self.arbiter.name,
            "arbiter",
            self.arbiter.name,
            state.get("arbiter"),
        )
        widths = self.arbiter.action_widths()
        agents = state.get("agents")
        _expect(
            isinstance(agents, dict) and set(agents) == set(AGENT_NAMES),
            "agents",
            sorted(AGENT_NAMES),
            sorted(agents) if isinstance(agents, dict) else agents,
        )
        assert isinstance(agents, dict)  # (_expect raised otherwise)
        tables = {}
        for name in AGENT_NAMES:
            expected = (AGENT_TYPES[name].states_for(self.config), widths[name])
            entry = agents[name]
            q = np.asarray(entry.get("q"))
            visits = np.asarray(entry.get("visits"))
            _expect(q.shape == expected, f"agents.{name}.q shape", expected, q.shape)
            _expect(visits.shape == expected, f"agents.{name}.visits shape", expected, visits.shape)
            _expect(q.dtype == np.float64, f"agents.{name}.q dtype", "float64", q.dtype)
            _expect(
                np.issubdtype(visits.dtype, np.integer) and bool((visits >= 0).all()),
                f"agents.{name}.visits",
                "non-negative integers",
                visits.dtype,
            )
            tables[name] = QTable(q, visits)
        for key in ("runs_completed", "updates_total"):
            value = state.get(key)
            _expect(
                isinstance(value, int | np.integer) and bool(value >= 0),
                key,
                "an integer >= 0",
                value,
            )
        try:
            self.arbiter.load_state_dict(state.get("arbiter_state", {}))
        except ValueError as exc:
            raise PolicyStateError(f"policy state: arbiter_state: {exc}") from None
        for name, table in tables.items():
            self.agents[name].table = table
        self.runs_completed = int(state["runs_completed"])
        self.updates_total = int(state["updates_total"])

    # --- helpers for the controller, replay and campaigns -------------------------------

    def tables(self) -> dict[str, np.ndarray]:
        """Copies of the agents' Q tables (agent -> values[state, action])."""
        return {name: agent.table.values.copy() for name, agent in self.agents.items()}

    def speed_rpm(self, level: int) -> float:
        """Wheel RPM of a speed level (Table VI, from configuration)."""
        return self.config.speed.rpm(level)

    def _context(self) -> Context:
        return Context(self.config, self.rng, self.runs_completed)

    def _perceive(self, obs: Observation, new_sweep: bool = False) -> Percepts:
        """Percepts of `obs`. `learn` always brings a new sweep; `decide` on the observation
        that closed the last step reuses it, so that sweep counts once for repetition (and
        the sweep perceived before it is the one a glimmer is checked against)."""
        if not new_sweep and self._seen is not None and self._seen[0] == obs:
            return self._seen[1]
        rep = self._tracker.push(max(obs.sweep.light))
        previous = self._seen[0].sweep if self._seen is not None else None
        percepts = perceive(obs, rep, self.config, previous)
        self._seen = (obs, percepts)
        return percepts

    def _info(
        self, percepts: Percepts, arbitration: Arbitration | None, *, safety_floor: bool
    ) -> dict[str, Any]:
        exploration = self.config.exploration
        if exploration.strategy == "epsilon_greedy":
            explore = {"epsilon": exploration.epsilon(self.runs_completed)}
            if not exploration.floor_speed:
                explore["speed_epsilon"] = exploration.for_speed().epsilon(self.runs_completed)
        else:
            explore = {"temperature": exploration.temperature(self.runs_completed)}
        moving = arbitration is not None and arbitration.sector is not None
        return {
            "update": self._update_index + 1,
            "run": self._run_index,
            "arbiter": self.arbiter.name,
            "safety_floor": safety_floor,
            "percepts": percepts.to_json(),
            "states": percepts.to_json()["states"],
            "actions": None if arbitration is None else arbitration.to_json(),
            "speed_rpm": (
                self.config.speed.rpm(arbitration.speed_level)
                if moving and arbitration is not None
                else None
            ),
            "exploration": {"strategy": exploration.strategy, **explore},
        }


def innate_prior(name: str, n_states: int, arbiter: Arbiter, config: HumaqConfig) -> np.ndarray:
    """The instinct laid on an agent's initial table (defaults.toml [learning.prior]).

    Goal-seeking: every state values the rotation toward its brightest sector b1 above the
    others, then b2 and b3 by a shrinking share, so an untrained rover starts as a light
    follower that takes the next brightest way when Rule I closes b1, and learning only has
    to change the states where following the light fails. Where the view repeats, b1 keeps
    only `goal_repeating_b1_share` of its value: following it got the rover nowhere.
    Obstacle-avoidance: faster levels start higher, so the rover drives as fast as Rule II
    allows until a speed proves costly."""
    prior = config.learning.prior
    values = np.zeros((n_states, arbiter.action_widths()[name]))
    moves = arbiter.column_moves(name)
    if name == "goal" and prior.goal_toward_brightest > 0.0:
        decoded = np.array([decode_goal_state(split_goal_state(x)[1]) for x in range(n_states)])
        ranked, repeating = decoded[:, :N_RANKED], decoded[:, N_RANKED] == 1
        # worth[x, k]: the prior of the rotation toward state x's k-th brightest sector
        shares = prior.goal_rank_share ** np.arange(N_RANKED)
        worth = np.tile(prior.goal_toward_brightest * shares, (n_states, 1))
        worth[repeating, 0] *= prior.goal_repeating_b1_share
        for column, (sector, _) in enumerate(moves):
            values[:, column] += (worth * (ranked == sector)).sum(axis=1)
    if name == "obstacle" and prior.obstacle_per_speed_level > 0.0:
        for column, (_, level) in enumerate(moves):
            if level is not None:
                values[:, column] += prior.obstacle_per_speed_level * level
    return values


def _expect(ok: bool, what: str, expected: Any, seen: Any) -> None:
    if not ok:
        raise PolicyStateError(f"policy state: {what}: expected {expected!r}, got {seen!r}")


def describe(decision: Decision) -> str:
    """One readable line for the per-update log, from a HuMAQ decision."""
    info = decision.info
    percepts = info.get("percepts", {})
    states = info.get("states", {})
    head = (
        f"light b={percepts.get('ranks')} rep={percepts.get('rep')} "
        f"zones={percepts.get('zones')} | x goal={states.get('goal')} "
        f"obst={states.get('obstacle')} hunger={states.get('hunger')}"
    )
    if decision.shutdown:
        why = "safety floor: battery critical" if info.get("safety_floor") else "hunger"
        return f"{head} -> SHUT DOWN ({why})"
    actions = info.get("actions") or {}
    proposed = actions.get("proposed", {})
    explored = [name for name, flag in actions.get("explored", {}).items() if flag]
    if decision.sector is None:
        action = "stand still"
    else:
        action = (
            f"sector {decision.sector} ({decision.sector * 45} deg cw) "
            f"speed {decision.speed_level} ({info.get('speed_rpm') or 0:.0f} rpm)"
        )
    parts = [f"{head} -> {action}", f"proposed {proposed}"]
    if explored:
        parts.append(f"explored {explored}")
    parts += actions.get("notes", [])
    return "; ".join(parts)


def describe_update(record: UpdateRecord) -> str:
    """One line for a completed update: the decision plus the rewards learned."""
    rewards = " ".join(f"{name}={value:+.1f}" for name, value in record.rewards.items())
    return f"#{record.index} {describe(record.decision)}; rewards {rewards or 'none'}"
