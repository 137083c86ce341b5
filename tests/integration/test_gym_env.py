"""HumaqRover-v0 in process: Gymnasium's checker, seeding, vector envs, and campaign parity.

Real parts only: the simulator on its virtual clock, the companion's controller, link and
vehicle facade stepping every action, the core's states and rewards, the campaign's methods.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
import warnings
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mission.gym
from companion.humaq import qtables
from mission.campaign import TrialSpec, default_settings, run_trial
from mission.gym import GymConfigError, HumaqRoverEnv, RoverEnvError
from mission.gym.agents import MethodAgent, campaign_sim_seed, method_settings, play_episode
from mission.methods import METHODS
from sitl.missions import load_mission

MAKE_ID = mission.gym.MAKE_ID
ACTIONS_SEED = 11
STEPS = 12  # actions replayed per trajectory
# per-set update limit of the campaign-parity test: above the 22 updates the quick methods
# need to reach the lamp on the indoor mission's first two sets, below the ~100 of the slow ones
SHORT_SET_UPDATES = 25


def _make(**kw: Any) -> gymnasium.Env:
    return gymnasium.make(MAKE_ID, **kw)


def _trajectory(env: gymnasium.Env, seed: int, actions: list[int]) -> list[tuple]:
    """Everything a step returns, as bytes and plain values (obs, reward, flags, truth)."""
    obs, info = env.reset(seed=seed)
    out = [(obs["sensors"].tobytes(), obs["state"].tobytes(), info["lamp_distance_m"])]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs["sensors"].tobytes(), obs["state"].tobytes(), reward, terminated,
                    truncated, info["lamp_distance_m"], info["x_m"], info["y_m"]))  # fmt: skip
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize(
    "kw", [{"render_mode": "rgb_array"}, {"observation": "box", "render_mode": "ansi"}]
)
def test_gymnasium_env_checker_passes_without_warnings(kw):
    env = _make(**kw)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert [str(w.message) for w in caught] == []
        assert env.unwrapped.spec.id == mission.gym.ENV_ID
    finally:
        env.close()


def test_reset_with_the_same_seed_and_actions_gives_the_same_trajectory_bit_for_bit():
    actions = [int(a) for a in np.random.default_rng(ACTIONS_SEED).integers(0, 41, size=STEPS)]
    env = _make()
    try:
        first = _trajectory(env, 7, actions)
        again = _trajectory(env, 7, actions)
        other = _trajectory(env, 8, actions)
    finally:
        env.close()
    fresh_env = _make()
    try:
        fresh = _trajectory(fresh_env, 7, actions)
    finally:
        fresh_env.close()
    assert len(first) == STEPS + 1
    assert first == again == fresh
    assert other != first


def test_unseeded_resets_are_fixed_by_the_first_seeded_one():
    def distances(env: gymnasium.Env) -> list[float]:
        env.reset(seed=5)
        out = []
        for _ in range(3):
            obs, _ = env.reset()
            out.append(obs["sensors"].tobytes())
        return out

    a, b = _make(), _make()
    try:
        assert distances(a) == distances(b)
    finally:
        a.close()
        b.close()


def test_seed_given_to_make_seeds_the_first_reset():
    def two_resets(env: gymnasium.Env, seed: int | None) -> list[bytes]:
        return [env.reset(seed=seed)[0]["sensors"].tobytes(), env.reset()[0]["sensors"].tobytes()]

    a, b = _make(seed=9), _make()
    try:
        assert two_resets(a, None) == two_resets(b, 9)
    finally:
        a.close()
        b.close()
    with pytest.raises(ValueError, match="seed expected a non-negative integer or None, got -1"):
        HumaqRoverEnv(seed=-1)


def test_spaces_and_info_carry_the_companions_reading_and_ground_truth():
    env = _make()
    try:
        obs, info = env.reset(seed=3)
        assert env.action_space == gymnasium.spaces.Discrete(8 * 5 + 1)
        assert obs in env.observation_space
        sweep = info["observation"].sweep
        np.testing.assert_array_equal(obs["sensors"][:8], sweep.light)
        np.testing.assert_array_equal(obs["sensors"][8:16], sweep.range_cm)
        assert obs["sensors"][17] == sweep.heading_deg
        start = load_mission("indoor").start
        assert (info["x_m"], info["y_m"]) == (start.x, start.y)
        obs, reward, terminated, truncated, info = env.step(0)  # bow, slowest level
        assert not terminated and not truncated
        assert set(info["rewards"]) == {"goal", "obstacle", "hunger", "weighted", "sparse"}
        assert reward == info["rewards"]["goal"]
        assert info["update_closed"] and info["updates"] == 1
        assert info["x_m"] != start.x or info["y_m"] != start.y  # it drove
    finally:
        env.close()


@pytest.mark.parametrize("reward", ["weighted", "sparse", "obstacle"])
def test_reward_option_selects_the_reward_returned(reward):
    env = _make(reward=reward)
    try:
        env.reset(seed=2)
        _, value, *_, info = env.step(3)
        assert value == info["rewards"][reward]
    finally:
        env.close()


def test_episode_terminates_at_the_ground_truth_goal():
    env = _make()
    agent = MethodAgent.for_env(env, "phototaxis")
    try:
        result = play_episode(env, agent, seed=4)
    finally:
        env.close()
    assert result.reached_goal and result.end_reason == "goal"
    assert result.final_distance_m <= load_mission("indoor").goal.radius_m
    assert env.unwrapped.last_summary.end_reason == "interrupted"  # ended by the env, in HOLD


def test_flat_battery_terminates(tmp_path):
    low = {"battery": {"initial_charge": 0.09, "capacity_mah": 30.0}}  # drains in a few steps
    env = _make(sim=low)
    try:
        env.reset(seed=1)
        for _ in range(20):
            *_, terminated, truncated, info = env.step(3)
            if terminated or truncated:
                break
    finally:
        env.close()
    assert terminated and not truncated
    assert info["end_reason"] == "battery_flat" and info["battery_critical"]


def _short_mission(tmp_path: Path, old: str, new: str, name: str = "indoor") -> Path:
    text = (Path(mission.__file__).parent.parent / f"sitl/missions/{name}.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(text.replace(old, new))
    return path


def test_shutdown_action_when_enabled_ends_the_run_in_hold():
    env = _make(shutdown_action=True)
    try:
        env.reset(seed=1)
        shutdown = env.action_space.n - 1
        assert env.unwrapped.actions.describe(shutdown) == "shut down"
        *_, terminated, truncated, info = env.step(shutdown)
    finally:
        env.close()
    assert terminated and not truncated and info["end_reason"] == "shutdown"
    assert env.unwrapped.last_summary.end_reason == "hunger_shutdown"


def test_mission_file_update_limit_truncates(tmp_path):
    env = _make(mission=_short_mission(tmp_path, "max_updates = 200", "max_updates = 3"))
    try:
        env.reset(seed=1)
        stand_still = env.unwrapped.actions.stand_still
        steps = [env.step(stand_still) for _ in range(3)]
        with pytest.raises(RoverEnvError, match="call reset"):
            env.step(stand_still)
    finally:
        env.close()
    assert [s[2:4] for s in steps] == [(False, False), (False, False), (False, True)]
    assert steps[-1][4]["end_reason"] == "update_limit"


def test_mission_time_limit_truncates_mid_update(tmp_path):
    # the simulator's clock since boot, as campaigns count it: bring-up and a few updates
    env = _make(mission=_short_mission(tmp_path, "max_time_s = 1800.0", "max_time_s = 22.0"))
    try:
        before, _ = env.reset(seed=1)
        for _ in range(10):
            obs, reward, terminated, truncated, info = env.step(3)
            if terminated or truncated:
                break
            before = obs
    finally:
        env.close()
    assert truncated and not terminated
    assert info["end_reason"] == "time_limit"
    # stopped inside the update: nothing closed it, so no reward and the last sweep again
    assert not info["update_closed"] and reward == 0.0
    np.testing.assert_array_equal(obs["sensors"], before["sensors"])
    assert env.unwrapped.sim_clock_s >= 22.0


def test_async_vector_env_of_two_matches_single_envs():
    seeds, actions = [21, 22], [[3, 3], [12, 40]]
    vec = gymnasium.vector.AsyncVectorEnv([lambda: _make(observation="box")] * 2)
    try:
        obs, _ = vec.reset(seed=seeds[0])  # sub-envs seeded 21 and 22
        steps = [vec.step(np.array(a)) for a in zip(*actions, strict=True)]
    finally:
        vec.close()
    assert obs.shape == (2, 18)
    for i, seed in enumerate(seeds):
        single = _make(observation="box")
        try:
            first, _ = single.reset(seed=seed)
            np.testing.assert_array_equal(obs[i], first)
            for k, action in enumerate(actions[i]):
                o, r, *_ = single.step(action)
                np.testing.assert_array_equal(steps[k][0][i], o)
                assert steps[k][1][i] == r
        finally:
            single.close()


def _flat(state: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(state, dict):
        out: dict[str, Any] = {}
        for k, v in state.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix: state}


class _SweepRecordingAgent(MethodAgent):
    """A campaign method's agent that keeps, per episode, each sweep it decided on and the
    action it chose (as updates.jsonl records them)."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.decided: list[list[tuple[dict[str, Any], int | None, int]]] = []

    def begin_episode(self, index: int) -> None:
        super().begin_episode(index)
        self.decided.append([])

    def act(self, observation: Any, info: dict[str, Any]) -> int:
        decision = self.decide(info)
        sweep = json.loads(json.dumps(dataclasses.asdict(info["observation"].sweep)))
        self.decided[-1].append((sweep, decision.sector, decision.speed_level))
        return self.actions.index(decision)


def _recorded_updates(run_dir: str) -> list[tuple[dict[str, Any], int | None, int]]:
    lines = (Path(run_dir) / "updates.jsonl").read_text().splitlines()
    updates = [json.loads(line) for line in lines]
    return [(u["sweep"], u["decision"]["sector"], u["decision"]["speed_level"]) for u in updates]


@pytest.mark.parametrize(
    ("method", "name"),
    [(m, "indoor") for m in sorted(METHODS)] + [("humaq", "concrete_night")],
)
def test_method_agents_on_the_env_repeat_the_campaigns_runs(method, name, tmp_path):
    """goal="light" (the companion's own stop, as campaigns): every campaign method decides on
    the same sweeps (readings, heading, vehicle time) and chooses the same actions, update for
    update, with the same time and ground-truth outcome per set and, for HuMAQ, the same final
    tables as `run_trial`, bit for bit. The update limit is lowered to SHORT_SET_UPDATES: most
    methods still reach the lamp within it, the slow learners (humaq_paper, monolithic) end
    at the limit, so both ends are compared in a fraction of the 200-update sets' time.
    At night the first decision turns to a glimmer only with the sweep before it, which
    reset's info["looked"] hands the agent."""
    sets = 2
    mission_file = _short_mission(
        tmp_path, "max_updates = 200", f"max_updates = {SHORT_SET_UPDATES}", name
    )
    env = _make(goal="light", mission=mission_file)
    agent = _SweepRecordingAgent.for_env(env, method, campaign_seed=0, trial=0)
    try:
        ours = [play_episode(env, agent, campaign_sim_seed(0, 0, s), s) for s in range(sets)]
    finally:
        env.close()
    with tempfile.TemporaryDirectory() as out:
        spec = TrialSpec(mission=str(mission_file), method=method, trial=0, sets=sets,
                         campaign_seed=0, out_dir=out, method_settings=method_settings(method),
                         runner_settings=default_settings()["runner"])  # fmt: skip
        theirs = run_trial(spec)
        final, _ = qtables.load_state(Path(theirs[-1].run_dir) / "qtables_final.npz")
        recorded = [_recorded_updates(r.run_dir) for r in theirs]
    for s, (mine_set, theirs_set) in enumerate(zip(agent.decided, recorded, strict=True)):
        # the first update that differs (the counts are compared below)
        for n, (on_env, in_run) in enumerate(zip(mine_set, theirs_set, strict=False), start=1):
            assert on_env == in_run, f"set {s}, update {n}"
    assert [r.updates for r in ours] == [r.updates for r in theirs]
    assert [r.reached_goal for r in ours] == [r.reached_goal for r in theirs]
    assert [r.sim_time_s for r in ours] == [r.sim_time_s for r in theirs]
    if method == "humaq":
        mine, saved = _flat(agent.policy.state_dict()), _flat(final)
        assert mine.keys() == saved.keys()
        for key in mine:
            assert np.array_equal(np.asarray(mine[key]), np.asarray(saved[key])), key


def test_bad_settings_are_clear_errors(tmp_path):
    with pytest.raises(GymConfigError, match=r"env\.reward: expected one of 'goal', .*got 'dense'"):
        HumaqRoverEnv(reward="dense")
    with pytest.raises(
        GymConfigError,
        match=r"env\.goal: expected 'light' or 'auto' over a link \('truth' needs the in-process",
    ):
        HumaqRoverEnv(link="tcp:127.0.0.1:9", goal="truth")
    bad = tmp_path / "gym.toml"
    bad.write_text("[env]\nspeed = 3\n")
    with pytest.raises(
        GymConfigError, match=rf"{bad}: env\.speed: unknown key \(known: mission, link, "
    ):
        HumaqRoverEnv(config=bad)
    env = HumaqRoverEnv()
    try:
        with pytest.raises(RoverEnvError, match="before reset"):
            env.step(0)
        env.reset(seed=1)
        with pytest.raises(ValueError, match=r"action expected an integer in \[0, 40\], got 41"):
            env.step(41)
    finally:
        env.close()
