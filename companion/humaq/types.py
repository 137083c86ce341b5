"""The data that crosses the boundary of the pure HuMAQ core.

The controller (I/O side) builds an `Observation` from one head sweep and the battery
estimate; a `Policy` (HuMAQ or a baseline) turns it into a `Decision`; after the action the
next observation closes the step and `Policy.learn` returns an `UpdateRecord` for the run log.
Everything here is plain data so that replay and campaigns can rebuild it from logs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

N_SECTORS = 8  # the paper's head: 8 sectors, 45 degrees apart, clockwise from the bow


@dataclass(frozen=True)
class Sweep:
    """One head sweep: a light and a range reading per sector (index = sector number)."""

    light: tuple[float, ...]  # sensor counts, 10-bit (0..1023), sector 0 = bow, clockwise
    range_cm: tuple[float, ...]  # cm; the sensor's max range (255) when nothing is seen
    heading_deg: float  # vehicle heading (0..360, clockwise from north) when the sweep ended
    time_s: float  # vehicle time (autopilot time_boot_ms / 1000) when the sweep ended


@dataclass(frozen=True)
class Observation:
    """What a policy sees at one decision point."""

    sweep: Sweep
    battery_v: float | None  # filtered pack voltage; None while unknown
    battery_low: bool  # below the Hunger threshold (with hysteresis), decided by sensors
    battery_critical: bool  # below the hard safety floor: shut down whatever the policy says


@dataclass(frozen=True)
class Decision:
    """The refined action the Co-ordinator hands to the controller."""

    shutdown: bool  # Hunger said shut down (or the safety floor): HOLD, save, exit
    sector: int | None  # sector to drive toward (0..7, relative to the bow); None = stand still
    speed_level: int  # Obstacle-avoidance speed level 0..4 (Table VI), after Rule II's cap
    info: dict[str, Any] = field(default_factory=dict)  # states, raw actions, rule notes


@dataclass(frozen=True)
class UpdateRecord:
    """One completed update (sense -> decide -> act -> reward -> Q-update), for the run log."""

    index: int  # 1-based update number within the run
    decision: Decision
    rewards: dict[str, float]  # per agent, after the eq. 4 weighting
    q_changes: dict[str, list[tuple[int, int, float, float]]]  # agent -> (state, action, old, new)
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Policy(Protocol):
    """HuMAQ and every baseline present this interface to the controller."""

    def begin_run(self, run_index: int) -> None:
        """A new run starts (exploration schedules decay across runs)."""

    def look(self, obs: Observation) -> None:
        """A sweep taken before the run's first decision (`head.start_sweeps`): seen, not
        acted on."""

    def decide(self, obs: Observation) -> Decision:
        """Choose the action for `obs` (may use the policy's seeded generator)."""

    def learn(self, next_obs: Observation, reached_goal: bool) -> UpdateRecord:
        """Close the step begun by the last `decide` with the observation that followed it."""

    def end_run(self) -> None:
        """The run ended (goal, shutdown, limit, loss of control): finish episode bookkeeping."""

    def state_dict(self) -> dict[str, Any]:
        """Everything to carry into the next run (tables, visit counts, exploration state)."""

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (validated by the caller's storage layer)."""
