"""Arbiters: how the three agents' preferences become one action, and who learns from it.

`PriorityArbiter` is the paper's Co-ordinator and Modifier (Hunger > Obstacle-avoidance >
Goal-seeking):
- Hunger chooses first; "shut down" ends the decision.
- The goal-seeking agent's rotation k picks sector k. Rule I: if sector k is in zone 0, the
  rover goes to the first of b1, b2, b3 (in brightness order) that is not in zone 0; if all
  three are, it stands still (or, with `all_blocked = "clearest"`, creeps at level 0 toward the
  sector in the farthest zone, lowest sector on ties, unless every sector is in zone 0).
- Rule II: the speed is the obstacle-avoidance agent's level capped by the zone of the chosen
  sector (`zones.speed_cap_by_zone`, Table VI).
- Credit: Watkins Q-learning is off-policy, so each agent's table is updated for the action the
  rover actually executed, not the one the agent proposed: the goal agent is credited with the
  rotation to the sector driven toward, the obstacle agent with the speed level after the cap
  (the reward observed belongs to that action).
- Active agents: Hunger is always active (it decides first). Goal-seeking and
  obstacle-avoidance are active when the rover moved; when it stood still or shut down their
  rewards would describe no action of theirs, so they are not updated.
- Reward split (eq. 4): Case I, the battery was low at decision time -> only Hunger learns, with
  its whole reward; Case II -> each active agent learns its own reward times its weight.

`SumQArbiter` (Russell & Zimdars' Q-decomposition) and `WLearningArbiter` (Humphrys'
W-learning) act over joint actions: 0 = shut down, 1 + 5*k + s = drive toward sector k at
speed level s; every agent keeps a table over all 41 joint actions and learns its own
weighted reward for every step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, cast

import numpy as np

from companion.humaq.agents import (
    AGENT_NAMES,
    AGENT_TYPES,
    CONTINUE,
    N_SPEED_LEVELS,
    SHUTDOWN,
    Agent,
    HungerAgent,
    QChange,
    QTable,
    Selection,
    Transition,
    greedy_action,
    select_action,
)
from companion.humaq.config import HumaqConfig, LearningConfig
from companion.humaq.states import Percepts
from companion.humaq.types import N_SECTORS

N_JOINT_ACTIONS = 1 + N_SECTORS * N_SPEED_LEVELS
JOINT_SHUTDOWN = 0
Move = tuple[int | None, int | None]  # (sector driven toward, speed level); None = not this


def joint_action(sector: int, speed_level: int) -> int:
    """Joint action index of driving toward `sector` at `speed_level`."""
    return 1 + sector * N_SPEED_LEVELS + speed_level


def decode_joint_action(action: int) -> tuple[int, int] | None:
    """(sector, speed level) of a joint action; None for shut down."""
    if not 0 <= action < N_JOINT_ACTIONS:
        raise ValueError(f"joint action must be 0..{N_JOINT_ACTIONS - 1}, got {action!r}")
    if action == JOINT_SHUTDOWN:
        return None
    return divmod(action - 1, N_SPEED_LEVELS)


@dataclass(frozen=True)
class Context:
    """What an arbiter may use besides the agents: configuration, randomness, run count."""

    config: HumaqConfig
    rng: np.random.Generator
    runs_completed: int


@dataclass
class Arbitration:
    """The refined action and the bookkeeping needed to learn from it."""

    shutdown: bool
    sector: int | None
    speed_level: int
    credited: dict[str, int]  # agent -> the action its table is updated for
    proposed: dict[str, int]  # agent -> the action it asked for
    explored: dict[str, bool]
    states: dict[str, int]  # agent -> its state at decision time
    notes: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly view for Decision.info and the run log."""
        return {
            "credited": dict(self.credited),
            "proposed": dict(self.proposed),
            "explored": dict(self.explored),
            "notes": list(self.notes),
            **self.extra,
        }


@dataclass
class Learned:
    """What one update changed."""

    rewards: dict[str, float]  # agent -> reward its table learned from (after eq. 4)
    raw_rewards: dict[str, float]  # agent -> reward before weighting
    q_changes: dict[str, list[QChange]]
    info: dict[str, Any] = field(default_factory=dict)


class Arbiter(ABC):
    """Turns the agents' tables into one action and distributes the reward."""

    name: ClassVar[str]

    @abstractmethod
    def action_widths(self) -> dict[str, int]:
        """Number of actions of each agent's table under this arbiter."""

    @abstractmethod
    def column_moves(self, agent: str) -> list[Move]:
        """What each column of `agent`'s table makes the rover do: (sector, speed level),
        None where the column says nothing of it (the innate prior reads this)."""

    @abstractmethod
    def decide(self, agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> Arbitration:
        """Choose the action for the current percepts."""

    @abstractmethod
    def learn(
        self,
        agents: dict[str, Agent],
        arbitration: Arbitration,
        step: Transition,
        terminal: bool,
        ctx: Context,
    ) -> Learned:
        """Update the tables for the step `arbitration` began and `step` closed."""

    def end_run(self, agents: dict[str, Agent], ctx: Context) -> None:
        """A run is over (the tables are saved next): the arbiter may learn from it whole."""
        return None  # nothing by default

    def begin_run(self) -> None:
        """Forget per-run state (e.g. a pending Sarsa action)."""
        return None  # nothing by default

    def state_dict(self) -> dict[str, Any]:
        """Arbiter-owned learned state to carry between runs (beyond the agents' tables)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned."""
        return None  # nothing by default

    def fresh_state(self, ctx: Context) -> None:
        """Initialise arbiter-owned learned state for a fresh policy."""
        return None  # nothing by default


def _raw_rewards(agents: dict[str, Agent], step: Transition, ctx: Context) -> dict[str, float]:
    return {name: agents[name].reward(step, ctx.config) for name in AGENT_NAMES}


def _hunger_allowed(agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> np.ndarray:
    hunger = agents["hunger"]
    assert isinstance(hunger, HungerAgent)
    return hunger.allowed(percepts.hunger, ctx.config)


def wander_heading(
    percepts: Percepts,
    rng: np.random.Generator,
    repeat_turn: bool = True,
    glimmer_first: bool = True,
) -> tuple[int, str, bool]:
    """Where a rover with no light to seek drives (a sector; Rule I still turns it off
    walls), a note for the log and whether it is a turn: on along its heading, toward a
    glimmer if two sweeps agree on one, or, with `repeat_turn`, when the view has repeated
    for the whole window, to a random open sector: holding the heading is not getting it
    anywhere (pressed against something the sonar does not see, a pillar beside the
    wheels). With `glimmer_first` a glimmer wins over that turn: a faint far lamp's reading
    "repeats" while the rover closes in on it."""
    glimmer = percepts.glimmer
    if repeat_turn and percepts.rep and not (glimmer_first and glimmer is not None):
        turns = [k for k in range(1, N_SECTORS) if percepts.sector_zones[k] > 0]
        if turns:
            turn = int(rng.choice(turns))
            return turn, f"no light seen, view repeats: turn to sector {turn}", True
    if glimmer is not None:
        return glimmer, f"no light seen: glimmer at sector {glimmer}", False
    return 0, "no light seen: wander", False


@dataclass
class _Wander:
    """A goal-seeking choice whose outcome is still open: the rover drove into a view with no
    light and wanders on until it sees light again (`arbiter.dark_view = "wander"`)."""

    state: int
    action: int
    reward: float  # discounted sum of the goal rewards since the choice
    discount: float  # gamma ** (updates since the choice)


@dataclass(frozen=True)
class _GoalUpdate:
    """One Watkins update of the goal agent, kept to be replayed at the end of the run."""

    state: int
    action: int
    reward: float
    next_state: int | None  # None: terminal
    next_allowed: np.ndarray | None
    discount: float

    def apply(self, table: QTable, learning: LearningConfig) -> QChange:
        return table.watkins(
            self.state, self.action, self.reward, self.next_state, learning,
            self.next_allowed, self.discount,
        )  # fmt: skip

    def lambda_return(
        self, table: QTable, lam: float, following: _GoalUpdate | None, later: float
    ) -> float:
        """r + gamma_t ((1 - lam) max_b Q(x', b) + lam G'), with G' = `later` the return of
        `following` if that update starts where this one ended (else the one-step target)."""
        if self.next_state is None:
            return self.reward
        bootstrap = table.best_value(self.next_state, self.next_allowed)
        if following is not None and following.state == self.next_state:
            bootstrap = (1.0 - lam) * bootstrap + lam * later
        return self.reward + self.discount * bootstrap


def replay_episode(episode: list[_GoalUpdate], table: QTable, learning: LearningConfig) -> None:
    """One backward pass over a run's goal updates, newest first: each moves toward its
    lambda-return (`learning.replay_lambda`; 0 is exactly the one-step Watkins target),
    computed from the table as this pass has left it and the return of the update after it."""
    lam = learning.replay_lambda
    following: _GoalUpdate | None = None
    later = 0.0
    for update in reversed(episode):
        later = update.lambda_return(table, lam, following, later)
        table.move_toward(update.state, update.action, later, learning)
        following = update


class PriorityArbiter(Arbiter):
    """The paper's Co-ordinator + Modifier (module docstring has the precise rules)."""

    name = "priority"

    def __init__(self) -> None:
        self._wander: _Wander | None = None
        self._episode: list[_GoalUpdate] = []  # this run's goal updates, for end-of-run replay
        self._decisions = 0  # this run's
        self._last_turn: int | None = None  # the decision of the wander's last turn, this run
        self._glimmer_held = 0  # decisions in a row a glimmer has held a repeating view

    def begin_run(self) -> None:
        self._wander = None
        self._episode = []
        self._decisions = 0
        self._last_turn = None
        self._glimmer_held = 0

    def end_run(self, agents: dict[str, Agent], ctx: Context) -> None:
        """Backward replay (`learning.replay_passes`): the run's goal updates again, newest
        first, so the bonus at the lamp reaches the first turn of the path in this run."""
        learning = ctx.config.learning
        table = agents["goal"].table
        for _ in range(learning.replay_passes):
            replay_episode(self._episode, table, learning)
        self._episode = []

    def action_widths(self) -> dict[str, int]:
        return {"hunger": 2, "obstacle": N_SPEED_LEVELS, "goal": N_SECTORS}

    def column_moves(self, agent: str) -> list[Move]:
        if agent == "goal":
            return [(k, None) for k in range(N_SECTORS)]
        if agent == "obstacle":
            return [(None, s) for s in range(N_SPEED_LEVELS)]
        return [(None, None), (None, None)]

    def decide(self, agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> Arbitration:
        cfg = ctx.config
        states = {name: agents[name].state(percepts) for name in AGENT_NAMES}
        hunger = select_action(
            agents["hunger"].table.values[states["hunger"]],
            cfg.exploration,
            ctx.runs_completed,
            ctx.rng,
            _hunger_allowed(agents, percepts, ctx),
        )
        if hunger.action == SHUTDOWN:
            return Arbitration(
                shutdown=True,
                sector=None,
                speed_level=0,
                credited={"hunger": SHUTDOWN},
                proposed={"hunger": SHUTDOWN},
                explored={"hunger": hunger.explored},
                states=states,
                notes=["hunger: shut down"],
            )
        self._decisions += 1
        stuck = bool(percepts.rep)
        goal = self._select(agents, "goal", states, ctx, self.open_sectors(percepts, cfg), stuck)
        obstacle = self._select(agents, "obstacle", states, ctx, repeating=stuck)
        wander = not percepts.light_seen and cfg.arbiter.dark_view == "wander"
        if wander:
            heading, seen, turned = wander_heading(
                percepts, ctx.rng, self._may_turn(cfg), self._glimmer_first(cfg)
            )
            if turned:
                self._last_turn = self._decisions
            held = bool(percepts.rep) and percepts.glimmer is not None and not turned
            self._glimmer_held = self._glimmer_held + 1 if held else 0
            sector, creep, notes = self.rule_one(heading, percepts, cfg)
            notes = [seen, *notes]
        else:
            sector, creep, notes = self.rule_one(goal.action, percepts, cfg)
        speed = 0
        if sector is not None:
            speed, note = self.rule_two(obstacle.action, sector, percepts, cfg, creep)
            notes += note
        credited = {"hunger": CONTINUE}
        if sector is not None:
            credited |= {"obstacle": speed} if wander else {"goal": sector, "obstacle": speed}
        return Arbitration(
            shutdown=False,
            sector=sector,
            speed_level=speed,
            credited=credited,
            proposed={"hunger": CONTINUE, "goal": goal.action, "obstacle": obstacle.action},
            explored={
                "hunger": hunger.explored,
                "goal": goal.explored,
                "obstacle": obstacle.explored,
            },
            states=states,
            notes=notes,
        )

    def _glimmer_first(self, config: HumaqConfig) -> bool:
        """`glimmer_before_turn`, for at most a repetition window of decisions in a row: a
        glimmer that stays put while the view repeats is a rover stuck short of it (a pillar
        beside the wheels), and then the turn is what frees it."""
        held = self._glimmer_held < config.repetition.window
        return config.arbiter.glimmer_before_turn and held

    def _may_turn(self, config: HumaqConfig) -> bool:
        """The wander's repeating-view turn is on and, with `dark_turn_hold`, more than a
        repetition window of decisions has passed since its last turn in this run (the
        window's sweeps then all come from the new heading, and one more drive along it was
        what the tuning runs measured): straight runs between turns, where turning at every
        update would be a random walk that goes nowhere in a dark region whose every view
        repeats."""
        arbiter = config.arbiter
        holding = (
            arbiter.dark_turn_hold
            and self._last_turn is not None
            and self._decisions - self._last_turn <= config.repetition.window
        )
        return arbiter.dark_repeat_turn and not holding

    @staticmethod
    def _select(
        agents: dict[str, Agent],
        name: str,
        states: dict[str, int],
        ctx: Context,
        allowed: np.ndarray | None = None,
        repeating: bool = False,
    ) -> Selection:
        """The agent's choice; a rover whose view has not changed for the repetition window
        (`repeating`) is not getting anywhere, so it explores at `repeating_epsilon` at
        least: a settled table can hold a loop that greedy choice would repeat for good.
        The speed choice keeps `epsilon_min` only with `floor_speed`: the loops are in where
        the rover goes."""
        table = agents[name].table
        state = states[name]
        exploration = ctx.config.exploration
        floor = exploration.repeating_epsilon if repeating else 0.0
        if name == "obstacle":
            exploration = exploration.for_speed()
        visits = table.visits[state] if name == "goal" else None
        return select_action(
            table.values[state], exploration, ctx.runs_completed, ctx.rng, allowed, floor, visits
        )

    @staticmethod
    def open_sectors(percepts: Percepts, config: HumaqConfig) -> np.ndarray | None:
        """With `rule_one = "mask"`, the rotations Rule I lets through (sectors beyond zone
        0): the goal agent chooses among them and values its next state by them, so it
        learns the worth of what the rover can do, not of a move the Modifier would refuse
        (Russell & Zimdars' "illusion of control"). None: every rotation (the paper's
        fallback, or no sector open, when Rule I's all-blocked case decides)."""
        if config.arbiter.rule_one != "mask":
            return None
        open_ = np.asarray(percepts.sector_zones) > 0
        return open_ if open_.any() else None

    @staticmethod
    def rule_one(
        rotation: int, percepts: Percepts, config: HumaqConfig
    ) -> tuple[int | None, bool, list[str]]:
        """Modifier Rule I: the sector to drive toward (None = stand still), whether it is
        the creep of `all_blocked = "clearest"`, and a note for the log."""
        zones = percepts.sector_zones
        if zones[rotation] > 0:
            return rotation, False, []
        for rank, sector in enumerate(percepts.ranks, start=1):
            if zones[sector] > 0:
                note = f"rule I: sector {rotation} in zone 0 -> b{rank} = sector {sector}"
                return sector, False, [note]
        if config.arbiter.all_blocked == "clearest":
            clearest = greedy_action(np.asarray(zones, dtype=float))  # highest zone, lowest sector
            if zones[clearest] > 0:
                return clearest, True, [f"rule I: b1-b3 in zone 0 -> creep to sector {clearest}"]
        return None, False, [f"rule I: sector {rotation} and b1-b3 in zone 0 -> stand still"]

    @staticmethod
    def rule_two(
        level: int, sector: int, percepts: Percepts, config: HumaqConfig, creep: bool = False
    ) -> tuple[int, list[str]]:
        """Modifier Rule II: the agent's speed level capped by the chosen sector's zone
        (level 0 for a creep out of a dead end)."""
        zone = percepts.sector_zones[sector]
        cap = 0 if creep else config.zones.speed_cap_by_zone[zone]
        if level <= cap:
            return level, []
        return cap, [f"rule II: speed {level} capped to {cap} (sector {sector} in zone {zone})"]

    def learn(
        self,
        agents: dict[str, Agent],
        arbitration: Arbitration,
        step: Transition,
        terminal: bool,
        ctx: Context,
    ) -> Learned:
        cfg = ctx.config
        raw = _raw_rewards(agents, step, ctx)
        if step.percepts.battery_low:  # Case I: Hunger alone defined the action
            rewards = {"hunger": raw["hunger"]}
            case = "I"
        else:  # Case II: each active agent, weighted
            rewards = {
                name: raw[name] * cfg.weights.of(name)
                for name in AGENT_NAMES
                if name in arbitration.credited
            }
            case = "II"
        changes: dict[str, list[QChange]] = {}
        goal_change = self._learn_goal(agents, arbitration, step, terminal, rewards, case, ctx)
        if goal_change is not None:
            changes["goal"] = [goal_change]
        for name, reward in rewards.items():
            if name == "goal":
                continue
            agent = agents[name]
            next_state = None if terminal else agent.state(step.next_percepts)
            next_allowed = None
            if name == "hunger" and next_state is not None:
                next_allowed = _hunger_allowed(agents, step.next_percepts, ctx)
            change = agent.table.watkins(
                arbitration.states[name],
                arbitration.credited[name],
                reward,
                next_state,
                cfg.learning,
                next_allowed,
            )
            changes[name] = [change]
        return Learned(rewards=rewards, raw_rewards=raw, q_changes=changes, info={"case": case})

    def _learn_goal(
        self,
        agents: dict[str, Agent],
        arbitration: Arbitration,
        step: Transition,
        terminal: bool,
        rewards: dict[str, float],
        case: str,
        ctx: Context,
    ) -> QChange | None:
        """The goal agent's Watkins update for this step, if it is due.

        With `dark_view = "wander"`, a choice that leads into a view with no light is not
        judged on the next sweep: the rover wanders on, and the choice is credited when light
        is seen again (or the run ends at the goal), with the discounted sum of the goal
        rewards met on the way and gamma^k on the bootstrap (an SMDP update, Bradtke & Duff
        1995). So a way round a wall that passes through the dark is valued by where it
        leads, not by the first dark sweep, which every way out of a trap shares."""
        cfg = ctx.config
        goal = agents["goal"]
        gamma = cfg.learning.gamma
        if case != "II":
            self._wander = None  # Hunger alone learns; an open choice is not judged
            return None
        if "goal" in arbitration.credited:
            self._wander = _Wander(
                arbitration.states["goal"], arbitration.credited["goal"], rewards["goal"], gamma
            )
        elif self._wander is not None:
            raw = goal.reward(step, cfg) * cfg.weights.goal
            self._wander.reward += self._wander.discount * raw
            self._wander.discount *= gamma
        open_ = self._wander
        if open_ is None:
            return None
        waits = cfg.arbiter.dark_view == "wander" and not step.next_percepts.light_seen
        if waits and not terminal:
            return None
        self._wander = None
        next_state = None if terminal else goal.state(step.next_percepts)
        update = _GoalUpdate(
            open_.state,
            open_.action,
            open_.reward,
            next_state,
            self.open_sectors(step.next_percepts, cfg),
            open_.discount,
        )
        if cfg.learning.replay_passes:
            self._episode.append(update)
        return update.apply(goal.table, cfg.learning)


class _JointArbiter(Arbiter):
    """Shared machinery of the arbiters over the 41 joint actions."""

    def action_widths(self) -> dict[str, int]:
        return dict.fromkeys(AGENT_NAMES, N_JOINT_ACTIONS)

    def column_moves(self, agent: str) -> list[Move]:
        return [decode_joint_action(a) or (None, None) for a in range(N_JOINT_ACTIONS)]

    @staticmethod
    def allowed(agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> np.ndarray:
        """The drive actions the Modifier's rules allow, as a mask: Rule I, no sector in zone
        0; Rule II, no level above that sector's zone cap. So a joint arbiter obeys the same
        safety rules as the priority arbiter. If every sector is in zone 0: the creep of
        `all_blocked = "clearest"` toward the farthest sector at level 0 when configured;
        boxed in on all eight sides, any creep at level 0 (a joint action cannot stand
        still). Shut down only where Hunger may choose it."""
        cfg = ctx.config
        mask = np.zeros(N_JOINT_ACTIONS, dtype=bool)
        zones = percepts.sector_zones
        for sector, zone in enumerate(zones):
            if zone > 0:
                for level in range(cfg.zones.speed_cap_by_zone[zone] + 1):
                    mask[joint_action(sector, level)] = True
        if not mask.any() and cfg.arbiter.all_blocked == "clearest":
            clearest = greedy_action(np.asarray(zones, dtype=float))
            if zones[clearest] > 0:
                mask[joint_action(clearest, 0)] = True
        if not mask.any():
            mask[[joint_action(sector, 0) for sector in range(N_SECTORS)]] = True
        mask[JOINT_SHUTDOWN] = bool(_hunger_allowed(agents, percepts, ctx)[SHUTDOWN])
        return mask

    @staticmethod
    def arbitration(
        action: Selection,
        states: dict[str, int],
        proposed: dict[str, int],
        notes: list[str],
        extra: dict[str, Any],
    ) -> Arbitration:
        decoded = decode_joint_action(action.action)
        sector, speed = (None, 0) if decoded is None else decoded
        return Arbitration(
            shutdown=decoded is None,
            sector=sector,
            speed_level=speed,
            credited=dict.fromkeys(AGENT_NAMES, action.action),
            proposed=proposed,
            explored={"arbiter": action.explored},
            states=states,
            notes=notes,
            extra={"joint_action": action.action, **extra},
        )

    @staticmethod
    def weighted(raw: dict[str, float], ctx: Context) -> dict[str, float]:
        """Every agent's component of the decomposed reward: its own reward x its weight."""
        return {name: raw[name] * ctx.config.weights.of(name) for name in AGENT_NAMES}


class SumQArbiter(_JointArbiter):
    """Q-decomposition (Russell & Zimdars 2003): act on argmax_a sum_j Q_j(x_j, a); each agent
    learns its reward component on-policy (Sarsa), so the sum estimates the joint value."""

    name = "sum_q"

    def __init__(self) -> None:
        self._pending: tuple[Percepts, Selection] | None = None

    def begin_run(self) -> None:
        self._pending = None

    def _choose(self, agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> Selection:
        rows = (agents[n].table.values[agents[n].state(percepts)] for n in AGENT_NAMES)
        total = cast(np.ndarray, sum(rows))  # (sum's type says it may be the int 0)
        allowed = self.allowed(agents, percepts, ctx)
        return select_action(total, ctx.config.exploration, ctx.runs_completed, ctx.rng, allowed)

    def decide(self, agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> Arbitration:
        states = {name: agents[name].state(percepts) for name in AGENT_NAMES}
        if self._pending is not None and self._pending[0] == percepts:
            choice, notes = self._pending[1], ["sarsa: action chosen at the last update"]
        else:
            choice, notes = self._choose(agents, percepts, ctx), []
        self._pending = None
        proposed = {
            name: greedy_action(agents[name].table.values[states[name]]) for name in AGENT_NAMES
        }
        return self.arbitration(choice, states, proposed, notes, {})

    def learn(
        self,
        agents: dict[str, Agent],
        arbitration: Arbitration,
        step: Transition,
        terminal: bool,
        ctx: Context,
    ) -> Learned:
        raw = _raw_rewards(agents, step, ctx)
        rewards = self.weighted(raw, ctx)
        next_choice = None if terminal else self._choose(agents, step.next_percepts, ctx)
        changes: dict[str, list[QChange]] = {}
        for name in AGENT_NAMES:
            agent = agents[name]
            next_state = None if terminal else agent.state(step.next_percepts)
            changes[name] = [
                agent.table.sarsa(
                    arbitration.states[name],
                    arbitration.credited[name],
                    rewards[name],
                    next_state,
                    None if next_choice is None else next_choice.action,
                    ctx.config.learning,
                )
            ]
        self._pending = None if next_choice is None else (step.next_percepts, next_choice)
        info = {"next_joint_action": None if next_choice is None else next_choice.action}
        return Learned(rewards=rewards, raw_rewards=raw, q_changes=changes, info=info)


class WLearningArbiter(_JointArbiter):
    """W-learning (Humphrys 1995): each agent j has W_j(x), how much it stands to lose if not
    obeyed in state x; the agent with the highest W wins and its preferred action is taken.
    Losers move W toward the loss they suffered, Q_j(x, a_j*) - (r_j + gamma max_b Q_j(x', b));
    every agent learns its own Q by Watkins' rule for the action taken."""

    name = "w_learning"

    def __init__(self) -> None:
        self.w: dict[str, np.ndarray] = {}

    def fresh_state(self, ctx: Context) -> None:
        self.w = {name: np.zeros(AGENT_TYPES[name].states_for(ctx.config)) for name in AGENT_NAMES}

    def state_dict(self) -> dict[str, Any]:
        return {"w": {name: values.copy() for name, values in self.w.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        w = state.get("w")
        if not isinstance(w, dict) or set(w) != set(AGENT_NAMES):
            raise ValueError(f"w_learning state needs W tables for {list(AGENT_NAMES)}, got {w!r}")
        loaded = {}
        for name in AGENT_NAMES:
            values = np.asarray(w[name], dtype=np.float64)
            expected = self.w[name].shape  # fresh_state sized them for this configuration
            if values.shape != expected:
                raise ValueError(f"W table {name!r}: expected shape {expected}, got {values.shape}")
            loaded[name] = values.copy()
        self.w = loaded

    def decide(self, agents: dict[str, Agent], percepts: Percepts, ctx: Context) -> Arbitration:
        states = {name: agents[name].state(percepts) for name in AGENT_NAMES}
        allowed = self.allowed(agents, percepts, ctx)
        proposed = {
            name: greedy_action(agents[name].table.values[states[name]], allowed)
            for name in AGENT_NAMES
        }
        w_values = [float(self.w[name][states[name]]) for name in AGENT_NAMES]
        winner = AGENT_NAMES[int(np.argmax(w_values))]  # ties -> the higher-priority agent
        row = agents[winner].table.values[states[winner]]
        choice = select_action(row, ctx.config.exploration, ctx.runs_completed, ctx.rng, allowed)
        extra = {"winner": winner, "w": dict(zip(AGENT_NAMES, w_values, strict=True))}
        return self.arbitration(choice, states, proposed, [f"w: {winner} wins"], extra)

    def learn(
        self,
        agents: dict[str, Agent],
        arbitration: Arbitration,
        step: Transition,
        terminal: bool,
        ctx: Context,
    ) -> Learned:
        cfg = ctx.config
        raw = _raw_rewards(agents, step, ctx)
        rewards = self.weighted(raw, ctx)
        taken = arbitration.credited["goal"]
        winner = arbitration.extra["winner"]
        next_allowed = None if terminal else self.allowed(agents, step.next_percepts, ctx)
        changes: dict[str, list[QChange]] = {}
        w_changes: dict[str, tuple[int, float, float]] = {}
        for name in AGENT_NAMES:
            agent, state = agents[name], arbitration.states[name]
            next_state = None if terminal else agent.state(step.next_percepts)
            future = 0.0 if next_state is None else agent.table.best_value(next_state, next_allowed)
            preferred = arbitration.proposed[name]
            if name != winner and preferred != taken:
                loss = agent.table.values[state, preferred] - (
                    rewards[name] + cfg.learning.gamma * future
                )
                old_w = float(self.w[name][state])
                rate = cfg.arbiter.w_learning_rate
                self.w[name][state] = (1.0 - rate) * old_w + rate * loss
                w_changes[name] = (state, old_w, float(self.w[name][state]))
            changes[name] = [
                agent.table.watkins(
                    state, taken, rewards[name], next_state, cfg.learning, next_allowed
                )
            ]
        info = {"w_changes": {k: list(v) for k, v in w_changes.items()}}
        return Learned(rewards=rewards, raw_rewards=raw, q_changes=changes, info=info)


ARBITERS: dict[str, type[Arbiter]] = {
    PriorityArbiter.name: PriorityArbiter,
    SumQArbiter.name: SumQArbiter,
    WLearningArbiter.name: WLearningArbiter,
}


def make_arbiter(name: str) -> Arbiter:
    """A new arbiter by its configuration name ("priority", "sum_q", "w_learning")."""
    try:
        return ARBITERS[name]()
    except KeyError:
        raise ValueError(f"unknown arbiter {name!r}; expected one of {sorted(ARBITERS)}") from None


__all__ = [
    "ARBITERS",
    "N_JOINT_ACTIONS",
    "Arbiter",
    "Arbitration",
    "Context",
    "Learned",
    "PriorityArbiter",
    "SumQArbiter",
    "WLearningArbiter",
    "decode_joint_action",
    "joint_action",
    "make_arbiter",
]
