"""The replayed run's policy: rebuilt as the companion built it, and watched step by step.

`build_policy` reproduces `humaq companion`'s construction (HuMAQ, the config's [humaq] table,
a generator seeded with run.seed, the initial tables); `RecordingPolicy` wraps it for the
controller and keeps every (observation, decision, learning) step for the report, the
verification and what-if.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import tomlconf
from companion.config import CompanionConfig
from companion.humaq import HuMAQ, HumaqConfigError, PolicyStateError, load_humaq_config
from companion.humaq.types import Decision, Observation, UpdateRecord
from mission.replay.inputs import ReplayError
from mission.replay.link import ReplayLink


@dataclass(frozen=True)
class Step:
    """One replayed update: what the policy saw, decided and learned."""

    obs: Observation
    decision: Decision
    next_obs: Observation
    reached_goal: bool
    record: UpdateRecord
    sends_before: int  # replayed commands (without heartbeats) sent before this decision


class RecordingPolicy:
    """Wraps the replayed policy (begin_run, end_run and the state calls go straight to it)
    and keeps every (observation, decision, learning) step."""

    def __init__(self, inner: HuMAQ, link: ReplayLink) -> None:
        self.inner = inner
        self.link = link
        self.steps: list[Step] = []
        self.looked: list[Observation] = []  # the sweeps before the first decision
        self._open: tuple[Observation, Decision, int] | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def look(self, obs: Observation) -> None:
        self.inner.look(obs)
        self.looked.append(obs)

    def decide(self, obs: Observation) -> Decision:
        decision = self.inner.decide(obs)
        self._open = (obs, decision, self.link.commands_sent)
        return decision

    def learn(self, next_obs: Observation, reached_goal: bool) -> UpdateRecord:
        record = self.inner.learn(next_obs, reached_goal)
        assert self._open is not None  # the controller decides before it learns
        obs, decision, before = self._open
        self.steps.append(Step(obs, decision, next_obs, reached_goal, record, before))
        return record


def build_policy(
    config: CompanionConfig, state: dict[str, Any] | None, recorded: dict[str, Any] | None = None
) -> HuMAQ:
    """The policy as the companion builds it for a run (`humaq companion`): HuMAQ with the
    config's [humaq] table and a generator seeded with run.seed, then the initial tables.

    `recorded` is run.json's optional "policy" entry, for runs whose policy was made
    elsewhere (a campaign carries one policy through sets A-E): "humaq" is the effective core
    configuration, "rng_state" the generator's `bit_generator.state` when the run began."""
    recorded = recorded or {}
    try:
        hcfg = load_humaq_config(_with_preset(recorded.get("humaq", config.humaq)))
        rng = np.random.default_rng(config.run.seed)
        policy = HuMAQ(hcfg, rng, arbiter=state.get("arbiter") if state else None)
        if state is not None:
            policy.load_state_dict(state)
        if "rng_state" in recorded:
            rng.bit_generator.state = recorded["rng_state"]
    except (HumaqConfigError, PolicyStateError, KeyError, TypeError, ValueError) as exc:
        raise ReplayError(f"cannot rebuild the run's policy: {exc}") from None
    return policy


def _with_preset(humaq: dict[str, Any] | None) -> dict[str, Any] | None:
    """A recorded effective configuration, with every key added since the record laid on from
    the `paper` preset: each project option was off before it existed, and the paper preset
    is the method with every option off (a record made before presets existed, which names no
    preset, ran the paper's method altogether)."""
    if isinstance(humaq, dict) and "learning" in humaq:
        return tomlconf.merge(tomlconf.to_table(load_humaq_config({"preset": "paper"})), humaq)
    return humaq
