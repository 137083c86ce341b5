"""HuMAQ and the campaign's other methods as agents of HumaqRover-v0, and an episode loop.

A researcher's agent and HuMAQ then meet the same episodes: the same worlds (`reset(seed=)`
with a campaign's simulator seeds), the same control loop carrying out every action, the
same sweeps. `MethodAgent` drives any method of `mission.methods` (humaq, fresh, phototaxis,
monolithic, sumq, wlearning, mc, dp) from `info["observation"]`, the companion's own data, so
its decisions are the ones it makes in a campaign: with `goal="light"` (the companion's own
stop, as campaigns use) an episode of `MethodAgent("humaq")` is the campaign's run.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import gymnasium

from companion.humaq.types import Decision, Policy
from mission.campaign import POLICY_STREAM, SIM_STREAM, CampaignPlan, default_settings, derived_seed
from mission.gym.spaces import ActionSet
from mission.methods import build_policy


class Agent(Protocol):
    """What `play_episode` drives: any learner with these four calls (a subclass inherits
    the three that do nothing here)."""

    def begin_episode(self, index: int) -> None:
        """Episode `index` (0-based) starts."""

    def act(self, observation: Any, info: dict[str, Any]) -> int:
        """The action for `observation`."""
        raise NotImplementedError

    def observe(
        self, reward: float, observation: Any, terminated: bool, truncated: bool,
        info: dict[str, Any],
    ) -> None:  # fmt: skip
        """What the last action led to."""

    def end_episode(self) -> None:
        """The episode is over."""


def campaign_sim_seed(campaign_seed: int, trial: int, set_index: int) -> int:
    """The simulator seed a campaign gives trial `trial`, set `set_index`: pass it to
    `env.reset(seed=...)` to meet the campaign's world."""
    return derived_seed(campaign_seed, trial, set_index, SIM_STREAM)


def method_settings(method: str, settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """A method's [methods.NAME] table with the campaign-wide [core] overrides, as campaigns
    build it (mission/defaults.toml unless `settings` is given)."""
    plan = CampaignPlan(
        missions=("-",), methods=(method,), sets=1, trials=1, seed=0, out_dir=Path("."),
        settings=copy.deepcopy(settings) if settings is not None else default_settings(),
    )  # fmt: skip
    plan.validate()
    return plan.method_settings(method)


class MethodAgent:
    """A campaign method playing the environment, seeded and carried over as in a campaign.

    Set s of trial t: the policy is created with the campaign's policy seed of (t, 0) and kept
    from episode to episode (gradual learning) when the method carries over; otherwise a new
    one with the seed of (t, s) at every episode (`fresh`, `phototaxis`).
    """

    def __init__(
        self,
        method: str,
        actions: ActionSet,
        *,
        campaign_seed: int = 0,
        trial: int = 0,
        settings: dict[str, Any] | None = None,
    ) -> None:
        self.method = method
        self.actions = actions
        self.campaign_seed = int(campaign_seed)
        self.trial = int(trial)
        self.settings = method_settings(method, settings)
        self.carry_over = bool(self.settings.get("carry_over", True))
        self.policy: Policy = self._build(0)

    @classmethod
    def for_env(cls, env: gymnasium.Env[Any, Any], method: str, **kw: Any) -> MethodAgent:
        """An agent for `env` (a HumaqRover-v0, wrapped or not)."""
        return cls(method, env.unwrapped.actions, **kw)  # type: ignore[attr-defined]

    def _build(self, set_index: int) -> Policy:
        seed_set = 0 if self.carry_over else set_index
        seed = derived_seed(self.campaign_seed, self.trial, seed_set, POLICY_STREAM)
        return build_policy(self.method, self.settings, seed)

    def begin_episode(self, index: int) -> None:
        if index > 0 and not self.carry_over:
            self.policy = self._build(index)
        self.policy.begin_run(index)

    def act(self, observation: Any, info: dict[str, Any]) -> int:
        return self.actions.index(self.decide(info))

    def decide(self, info: dict[str, Any]) -> Decision:
        """The method's decision on the step's observation, having seen the sweeps that
        reset's info says came before the first one, as the companion shows them to it."""
        for looked in info.get("looked", ()):
            self.policy.look(looked)
        return self.policy.decide(info["observation"])

    def observe(
        self, reward: float, observation: Any, terminated: bool, truncated: bool,
        info: dict[str, Any],
    ) -> None:  # fmt: skip
        if info["update_closed"]:  # the controller closes an update only when it completed
            self.policy.learn(info["observation"], bool(info["goal_reached"]))

    def end_episode(self) -> None:
        self.policy.end_run()


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode came to (the campaign's measures, from the env's info)."""

    updates: int
    reached_goal: bool  # as campaigns judge it: ground truth in process, else the env's goal
    end_reason: str
    total_reward: float
    sim_time_s: float | None  # vehicle time from taking control to the end (time to goal)
    contacts: int | None
    final_distance_m: float | None


def play_episode(
    env: gymnasium.Env[Any, Any], agent: Agent, seed: int | None = None, index: int = 0
) -> EpisodeResult:
    """Run `agent` for one episode of `env` from `reset(seed=seed)`."""
    observation, info = env.reset(seed=seed)
    agent.begin_episode(index)
    total, updates = 0.0, 0
    try:
        while True:
            action = agent.act(observation, info)
            observation, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            updates += 1
            agent.observe(float(reward), observation, terminated, truncated, info)
            if terminated or truncated:
                break
    finally:
        agent.end_episode()
    return EpisodeResult(
        updates=updates,
        reached_goal=bool(
            info["goal_reached"]
            if info["truth_goal_reached"] is None
            else info["truth_goal_reached"]
        ),
        end_reason=str(info.get("end_reason", "")),
        total_reward=total,
        sim_time_s=info.get("sim_time_s"),
        contacts=info["contacts"],
        final_distance_m=info["lamp_distance_m"],
    )
