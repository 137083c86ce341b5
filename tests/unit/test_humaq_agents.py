"""Agents: the Watkins/Sarsa updates on hand-computed numbers, schedules, selection, rewards."""

from dataclasses import replace

import numpy as np
import pytest

from companion.humaq.agents import (
    CONTINUE,
    SHUTDOWN,
    GoalSeekingAgent,
    HungerAgent,
    ObstacleAvoidanceAgent,
    QTable,
    Transition,
    greedy_action,
    select_action,
)
from companion.humaq.config import load_humaq_config
from companion.humaq.states import perceive
from companion.humaq.types import Observation, Sweep

PAPER = {"preset": "paper"}  # these tests check the paper's rules, not the default learner's

# the hand-computed numbers below use gamma 0.6 and the default beta 0.5 / (1 + n), floor 0.05
CFG = load_humaq_config({**PAPER, "learning": {"gamma": 0.6}})


def obs(light, range_cm=(255,) * 8, heading=0.0, low=False, critical=False):
    return Observation(Sweep(tuple(light), tuple(range_cm), heading, 0.0), 8.0, low, critical)


def step(before, after, sector, *, rep_after=0, reached=False, shutdown=False):
    return Transition(
        obs=before,
        next_obs=after,
        percepts=perceive(before, 0, CFG),
        next_percepts=perceive(after, rep_after, CFG),
        sector=sector,
        shutdown=shutdown,
        reached_goal=reached,
    )


def table(values):
    values = np.array(values, dtype=float)
    return QTable(values, np.zeros(values.shape, dtype=np.int64))


def test_watkins_update_on_hand_computed_numbers():
    q = table([[1.0, 2.0], [3.0, 5.0]])
    # target = r + gamma * max_b Q(x', b) = 10 + 0.6 * 5 = 13; beta(0) = 0.5
    assert q.watkins(0, 0, 10.0, 1, CFG.learning) == (0, 0, 1.0, 7.0)
    # second visit: beta(1) = 0.25; target again 13 -> 7 + 0.25 * 6 = 8.5
    assert q.watkins(0, 0, 10.0, 1, CFG.learning) == (0, 0, 7.0, 8.5)
    assert q.visits[0, 0] == 2
    assert q.visits.sum() == 2


def test_watkins_terminal_update_does_not_bootstrap():
    q = table([[4.0, 0.0], [100.0, 100.0]])
    assert q.watkins(0, 0, 10.0, None, CFG.learning) == (0, 0, 4.0, 7.0)  # 4 + 0.5 * (10 - 4)


def test_watkins_bootstraps_over_allowed_actions_only():
    q = table([[0.0, 0.0], [2.0, 50.0]])
    allowed = np.array([True, False])
    # max over allowed = 2 -> target 0 + 0.6 * 2 = 1.2 -> 0.6
    assert q.watkins(0, 1, 0.0, 1, CFG.learning, allowed)[3] == pytest.approx(0.6)


def test_sarsa_uses_the_next_action_taken():
    q = table([[0.0, 0.0], [2.0, 50.0]])
    # target = 1 + 0.6 * Q(x', a'=0) = 2.2 -> 1.1
    assert q.sarsa(0, 1, 1.0, 1, 0, CFG.learning)[3] == pytest.approx(1.1)


def test_beta_decays_with_visits_to_a_floor():
    beta = [CFG.learning.beta(n) for n in (0, 1, 2, 9, 100)]
    assert beta == pytest.approx([0.5, 0.25, 0.5 / 3, 0.05, 0.05])


def test_exploration_decays_across_runs():
    e = CFG.exploration
    assert [e.epsilon(k) for k in range(3)] == pytest.approx([0.15, 0.075, 0.0375])
    assert [e.temperature(k) for k in (0, 1, 4)] == pytest.approx([5.0, 3.5, 5.0 * 0.7**4])
    assert e.temperature(1000) == e.temperature_min


def test_greedy_ties_go_to_the_lowest_action():
    assert greedy_action(np.array([1.0, 3.0, 3.0])) == 1
    assert greedy_action(np.array([9.0, 3.0, 3.0]), np.array([False, True, True])) == 1


def test_selection_never_picks_a_masked_action():
    explore_all = load_humaq_config(
        {**PAPER, "exploration": {"strategy": "epsilon_greedy", "epsilon_initial": 1.0}}
    ).exploration
    rng = np.random.default_rng(3)
    row, allowed = np.array([0.0, 100.0]), np.array([True, False])
    picks = {select_action(row, explore_all, 0, rng, allowed).action for _ in range(200)}
    assert picks == {0}


def test_epsilon_zero_is_greedy_and_softmax_follows_large_gaps():
    greedy_cfg = load_humaq_config(
        {**PAPER, "exploration": {"strategy": "epsilon_greedy", "epsilon_initial": 0.0}}
    ).exploration
    rng = np.random.default_rng(0)
    row = np.array([1.0, 8.0, 2.0])
    assert {select_action(row, greedy_cfg, 0, rng).action for _ in range(50)} == {1}
    far = np.array([0.0, 500.0, 0.0])
    picks = [select_action(far, CFG.exploration, 0, rng) for _ in range(50)]
    assert {p.action for p in picks} == {1}
    assert not any(p.explored for p in picks)


def test_selection_is_reproducible_from_the_generator_state():
    row = np.array([1.0, 1.5, 0.5, 1.2])
    rng1, rng2 = np.random.default_rng(11), np.random.default_rng(11)
    seq1 = [select_action(row, CFG.exploration, 0, rng1).action for _ in range(100)]
    seq2 = [select_action(row, CFG.exploration, 0, rng2).action for _ in range(100)]
    assert seq1 == seq2
    assert len(set(seq1)) > 1  # close values: softmax does explore


def test_goal_reward_is_light_gain_along_the_absolute_direction_moved():
    agent = GoalSeekingAgent(QTable.random(1024, 8, CFG.learning, np.random.default_rng(0)))
    before = obs([10, 20, 100, 30, 0, 0, 0, 0], heading=0.0)
    # the rover turned 90 deg to face old sector 2: that direction is now its bow (sector 0)
    after = obs([160, 40, 0, 0, 0, 0, 30, 100], heading=90.0)
    assert agent.reward(step(before, after, 2), CFG) == 160 - 100 + 10
    assert agent.reward(step(before, after, 2, rep_after=1), CFG) == 160 - 100 - 20
    assert agent.reward(step(before, after, 2, reached=True), CFG) == 160 - 100 + 10 + 100


def test_goal_reward_scales_the_repetition_term():
    cfg = load_humaq_config({**PAPER, "rewards": {"repetition_scale": 10.0}})
    agent = GoalSeekingAgent(QTable.random(1024, 8, cfg.learning, np.random.default_rng(0)))
    before, after = obs([50] * 8), obs([50] * 8)
    assert agent.reward(step(before, after, 0), cfg) == 100.0
    assert agent.reward(step(before, after, 0, rep_after=1), cfg) == -200.0


def test_obstacle_reward_is_the_free_distance_in_the_direction_moved():
    agent = ObstacleAvoidanceAgent(QTable.random(250, 5, CFG.learning, np.random.default_rng(0)))
    before = obs([0] * 8, heading=0.0)
    after = obs([0] * 8, range_cm=(300, 80, 255, 255, 255, 255, 255, 40), heading=315.0)
    # moved toward old sector 7 (315 deg absolute) = the new bow: 300 cm clipped to 255
    assert agent.reward(step(before, after, 7), CFG) == 255 + 10
    # moved toward old sector 0 (0 deg absolute) = new sector 1 (315 + 45): 80 cm
    assert agent.reward(step(before, after, 0), CFG) == 80 + 10


def test_obstacle_speed_bonus_is_off_by_default_and_scales_with_the_executed_level():
    agent = ObstacleAvoidanceAgent(QTable.random(250, 5, CFG.learning, np.random.default_rng(0)))
    before, after = obs([0] * 8), obs([0] * 8)
    fast = replace(step(before, after, 0), speed_level=4)
    assert agent.reward(fast, CFG) == 255 + 10  # the paper's eq. 3b: speed earns nothing
    cfg = load_humaq_config({**PAPER, "learning": {"gamma": 0.6}, "rewards": {"speed_bonus": 50.0}})
    assert agent.reward(fast, cfg) == 255 + 10 + 50.0
    slow = replace(fast, speed_level=0)
    assert agent.reward(slow, cfg) == pytest.approx(255 + 10 + 50.0 * 34.0 / 117.0)
    still = replace(fast, sector=None)
    assert agent.reward(still, cfg) == 10  # no move: no distance, no bonus


def test_light_gain_options_read_the_brightest_sectors():
    agent = GoalSeekingAgent(QTable.random(1024, 8, CFG.learning, np.random.default_rng(0)))
    before = obs([300, 40, 40, 40, 40, 40, 40, 40])
    after = obs([60, 40, 700, 40, 40, 40, 40, 40])  # arrived beside the lamp: sector 0 is dark
    arrived, passed = step(before, after, 0, reached=True), step(before, after, 0)
    bonus, rep = CFG.rewards.goal_reached, CFG.rewards.repetition_term(False)
    assert agent.reward(arrived, CFG) == rep + (60 - 300) + bonus  # eq. 3a, the default

    def cfg(mode):
        return load_humaq_config(
            {**PAPER, "learning": {"gamma": 0.6}, "rewards": {"light_gain": mode}}
        )

    on_arrival = cfg("brightest_on_arrival")
    assert agent.reward(arrived, on_arrival) == rep + (700 - 300) + bonus
    assert agent.reward(passed, on_arrival) == rep + (60 - 300)  # not arrived: eq. 3a
    every = cfg("brightest")
    assert agent.reward(passed, every) == rep + (700 - 300)
    away = step(obs([40, 40, 40, 40, 90, 40, 40, 40]), obs([40, 40, 40, 40, 70, 40, 40, 40]), 0)
    assert agent.reward(away, CFG) == rep  # eq. 3a: driving away from the lamp costs nothing
    assert agent.reward(away, every) == rep - 20


def test_hunger_rewards_are_the_configured_ones():
    agent = HungerAgent(QTable.random(2, 2, CFG.learning, np.random.default_rng(0)))
    fine, low, critical = (
        obs([0] * 8),
        obs([0] * 8, low=True),
        obs([0] * 8, low=True, critical=True),
    )
    h = CFG.hunger
    assert agent.reward(step(fine, fine, 0), CFG) == h.reward_continue_ok
    assert agent.reward(step(low, low, 0), CFG) == h.reward_continue_low
    assert agent.reward(step(low, critical, 0), CFG) == (
        h.reward_continue_low + h.reward_reached_critical
    )
    assert agent.reward(step(low, low, None, shutdown=True), CFG) == h.reward_shutdown_low


def test_hunger_may_not_shut_down_a_healthy_rover_unless_configured():
    agent = HungerAgent(QTable.random(2, 2, CFG.learning, np.random.default_rng(0)))
    assert list(agent.allowed(0, CFG)) == [True, False]
    assert list(agent.allowed(1, CFG)) == [True, True]
    allow = load_humaq_config({**PAPER, "hunger": {"allow_shutdown_when_fine": True}})
    assert list(agent.allowed(0, allow)) == [True, True]
    assert (CONTINUE, SHUTDOWN) == (0, 1)


def test_agent_rejects_a_table_of_the_wrong_size():
    with pytest.raises(ValueError, match="goal table must have 1024 states, got 10"):
        GoalSeekingAgent(QTable.random(10, 8, CFG.learning, np.random.default_rng(0)))
