"""The companion's own control loop, stepped from outside one update at a time.

The environment does not re-implement turning, driving, stopping or sweeping: each episode is
one `companion.controller.run_mission`, the very loop `humaq companion` and the campaigns run
(connect, preflight, GUIDED + arm, then sweep -> decide -> act -> sweep -> learn, and HOLD at
the end). The loop calls `policy.decide(obs)` once per update; here the policy is
`EnvPolicy`, whose `decide` hands the observation to the environment and waits for the action
that `env.step` brings. So the loop runs in a thread of its own and the two threads take turns
strictly: exactly one of them runs at any time, and on the virtual clock the simulator only
moves while the loop waits on it, so the same seed and actions give the same bytes.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion.config import CompanionConfig
from companion.controller import RunSummary, StopRequested, run_mission
from companion.humaq.config import HumaqConfig
from companion.humaq.states import Percepts
from companion.humaq.types import Observation, UpdateRecord
from companion.link import Link
from mission.methods.base import BaselinePolicy, Choice


@dataclass(frozen=True)
class Looked:
    """A sweep the loop took before the run's first decision (`head.start_sweeps`)."""

    obs: Observation


@dataclass(frozen=True)
class Decide:
    """The loop wants an action for `obs` (the start of an update)."""

    obs: Observation
    percepts: Percepts


@dataclass(frozen=True)
class Learned:
    """An update closed: the observation after the action and what it earned."""

    record: UpdateRecord
    next_obs: Observation
    percepts: Percepts  # of next_obs
    reached_goal: bool


@dataclass(frozen=True)
class Ended:
    """The run is over (goal by the companion's threshold, update limit, shutdown, abort...)."""

    summary: RunSummary


@dataclass(frozen=True)
class Failed:
    """The loop's thread raised: re-raised in the environment's thread."""

    error: BaseException


Event = Looked | Decide | Learned | Ended | Failed
_ABORT = object()  # sent instead of an action: end the run (reset, close)


class EnvPolicy(BaselinePolicy):
    """A `Policy` whose choices come from `env.step`.

    It is a `BaselinePolicy`, like the campaign's baselines, so the states and the per-agent
    rewards are the core's own (companion.humaq.states / agents), read off the same
    observations the companion decides on. `learns_shutdown`: a low battery does not shut the
    run down by itself; the core's hard floor (battery critical) still does.
    """

    learns_shutdown = True

    def __init__(
        self,
        config: HumaqConfig,
        events: queue.SimpleQueue[Event],
        commands: queue.SimpleQueue[Any],
        goal_reached: Callable[[], bool] | None = None,
    ) -> None:
        super().__init__(config, seed=0)  # no randomness of its own: the seed is never used
        self._events = events
        self._commands = commands
        self._goal_reached = goal_reached

    def look(self, obs: Observation) -> None:
        self._events.put(Looked(obs))

    def choose(self, obs: Observation, percepts: Percepts) -> Choice:
        self._events.put(Decide(obs, percepts))
        command = self._commands.get()
        if command is _ABORT:
            raise StopRequested("the environment ended the episode")
        return command

    def learn(self, next_obs: Observation, reached_goal: bool) -> UpdateRecord:
        """The core's rewards for the closed step; the goal by ground truth when given."""
        if self._goal_reached is not None:
            reached_goal = self._goal_reached()
        record = super().learn(next_obs, reached_goal)
        # the percepts learn() just took of next_obs (cached: the repetition window moves once)
        percepts = self._percepts(next_obs)
        self._events.put(Learned(record, next_obs, percepts, reached_goal))
        return record

    def state_dict(self) -> dict[str, Any]:
        return self.base_state()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.load_base_state(state)


class CompanionRun:
    """One `run_mission` in its own thread, advanced one update per `act`."""

    def __init__(
        self,
        link: Link,
        config: CompanionConfig,
        humaq: HumaqConfig,
        *,
        goal_reached: Callable[[], bool] | None = None,
        stop_requested: Callable[[], bool] = lambda: False,
        link_factory: Callable[[], Link] | None = None,
        **run_kwargs: Any,
    ) -> None:
        """`run_kwargs`: more of `run_mission`'s keywords (wall_clock, connect_url)."""
        self._events: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self._commands: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.policy = EnvPolicy(humaq, self._events, self._commands, goal_reached)
        self.summary: RunSummary | None = None
        self._aborting = False
        self._links = [link]  # every link the run opens (reconnects too): closed at its end

        def reopen() -> Link:
            assert link_factory is not None
            self._links.append(link_factory())
            return self._links[-1]

        run_kwargs.update(
            stop_requested=lambda: self._aborting or stop_requested(),
            link_factory=reopen if link_factory else None,
        )
        self._thread = threading.Thread(
            target=self._main,
            args=(link, config),
            kwargs=run_kwargs,
            name="humaq-companion-run",
            daemon=True,  # a forgotten env must not keep the interpreter alive
        )

    def _main(self, link: Link, config: CompanionConfig, **kwargs: Any) -> None:
        try:
            event: Event = Ended(run_mission(link, config, self.policy, None, **kwargs))
        except BaseException as exc:  # anything: the environment's thread must hear of it
            event = Failed(exc)
        for opened in self._links:
            opened.close()
        self._events.put(event)

    def start(self) -> list[Event]:
        """Connect, bring up, sweep: the events up to the first decision (or the end)."""
        self._thread.start()
        return self._until_turn()

    def act(self, choice: Choice) -> list[Event]:
        """Carry out `choice` as the companion carries out an update; the events up to the
        next decision (or the end of the run)."""
        if self.summary is not None:
            raise RuntimeError("the companion's run is over: reset the environment")
        self._commands.put(choice)
        return self._until_turn()

    def abort(self) -> RunSummary | None:
        """End the run now: the loop leaves the vehicle in HOLD, as at any end of a run."""
        if self._thread.ident is None or self.summary is not None:
            return self.summary
        self._aborting = True
        self._commands.put(_ABORT)
        while self.summary is None:
            self._until_turn()
        return self.summary

    def _until_turn(self) -> list[Event]:
        events: list[Event] = []
        while True:
            event = self._events.get()
            if isinstance(event, Failed):
                self._thread.join()
                raise event.error
            events.append(event)
            if isinstance(event, Ended):
                self.summary = event.summary
                self._thread.join()
                return events
            if isinstance(event, Decide):
                if self._aborting:  # the loop asked again before it saw the abort
                    self._commands.put(_ABORT)
                    continue
                return events
