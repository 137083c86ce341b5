"""The Co-ordinator/Modifier rules, the eq. 4 reward split and the alternative arbiters."""

import itertools

import numpy as np
import pytest

from companion.humaq.agents import SHUTDOWN
from companion.humaq.arbiters import (
    N_JOINT_ACTIONS,
    PriorityArbiter,
    decode_joint_action,
    joint_action,
    make_arbiter,
)
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from companion.humaq.states import perceive
from companion.humaq.types import Observation, Sweep

PAPER = {"preset": "paper"}  # these tests check the paper's rules, not the default learner's

GREEDY = {
    "exploration": {"strategy": "epsilon_greedy", "epsilon_initial": 0.0},
    "learning": {"gamma": 0.6},  # the hand-computed numbers below use it
}
CFG = load_humaq_config({**PAPER, **GREEDY})
# b1 = sector 3, b2 = sector 6, b3 = sector 1
LIGHT = (10, 50, 20, 90, 0, 0, 70, 5)


def obs(range_cm=(255,) * 8, light=LIGHT, heading=0.0, low=False, critical=False):
    return Observation(Sweep(tuple(light), tuple(range_cm), heading, 0.0), 8.0, low, critical)


def ranges(**zone_cm):
    """255 cm everywhere except the given sectors, e.g. ranges(s3=30)."""
    out = [255.0] * 8
    for key, cm in zone_cm.items():
        out[int(key[1:])] = float(cm)
    return tuple(out)


def percepts(range_cm, cfg=CFG):
    return perceive(obs(range_cm), 0, cfg)


def policy(cfg=CFG, seed=0, arbiter=None):
    p = HuMAQ(cfg, np.random.default_rng(seed), arbiter)
    p.begin_run(0)
    return p


def prefer(p, agent, state, action, value=50.0):
    """Make `action` the agent's clear favourite in `state`."""
    table = p.agents[agent].table
    table.values[state] = 0.0
    table.values[state, action] = value


# --- Rule I ----------------------------------------------------------------------------------


def test_rule_one_keeps_a_clear_chosen_sector():
    assert PriorityArbiter.rule_one(5, percepts(ranges(s3=30)), CFG) == (5, False, [])


def test_rule_one_goes_to_the_next_bright_sector_not_in_zone_zero():
    sector, creep, notes = PriorityArbiter.rule_one(3, percepts(ranges(s3=30)), CFG)
    assert (sector, creep) == (6, False)  # b1 = 3 blocked -> b2 = 6
    assert notes == ["rule I: sector 3 in zone 0 -> b2 = sector 6"]
    assert PriorityArbiter.rule_one(3, percepts(ranges(s3=30, s6=50)), CFG)[0] == 1  # -> b3


def test_rule_one_prefers_b1_when_a_dim_chosen_sector_is_blocked():
    assert PriorityArbiter.rule_one(0, percepts(ranges(s0=10)), CFG)[0] == 3


def test_rule_one_stands_still_when_b1_b2_b3_are_all_in_zone_zero():
    blocked = ranges(s3=30, s6=20, s1=50)
    sector, _, notes = PriorityArbiter.rule_one(3, percepts(blocked), CFG)
    assert sector is None
    assert "stand still" in notes[0]


def test_rule_one_clearest_option_creeps_out_of_a_dead_end():
    cfg = load_humaq_config({**PAPER, **GREEDY, "arbiter": {"all_blocked": "clearest"}})
    blocked = (40.0, 30.0, 20.0, 30.0, 120.0, 250.0, 20.0, 40.0)
    assert PriorityArbiter.rule_one(3, percepts(blocked, cfg), cfg)[:2] == (5, True)
    assert PriorityArbiter.rule_two(4, 5, percepts(blocked, cfg), cfg, creep=True)[0] == 0


# --- Rule II ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cm", "level", "expected"),
    [(255, 4, 4), (180, 4, 3), (120, 4, 2), (80, 4, 1), (80, 0, 0), (255, 2, 2)],
)
def test_rule_two_caps_the_speed_by_the_zone_of_the_chosen_sector(cm, level, expected):
    assert PriorityArbiter.rule_two(level, 3, percepts(ranges(s3=cm)), CFG)[0] == expected


# --- the whole priority decision -------------------------------------------------------------


def test_priority_decision_follows_goal_rotation_and_oa_speed():
    p = policy()
    o = obs(ranges(s3=120))
    pc = perceive(o, 0, CFG)
    prefer(p, "goal", pc.goal, 3)
    prefer(p, "obstacle", pc.obstacle, 4)
    d = p.decide(o)
    assert (d.shutdown, d.sector, d.speed_level) == (False, 3, 2)  # zone 2 caps level 4 to 2
    assert d.info["actions"]["proposed"] == {"hunger": 0, "goal": 3, "obstacle": 4}
    assert d.info["actions"]["credited"] == {"hunger": 0, "goal": 3, "obstacle": 2}


def test_override_credits_the_goal_agent_with_the_rotation_executed():
    p = policy()
    o = obs(ranges(s3=30))
    pc = perceive(o, 0, CFG)
    prefer(p, "goal", pc.goal, 3)
    d = p.decide(o)
    assert d.sector == 6
    record = p.learn(obs(ranges(), heading=270.0), reached_goal=False)
    assert [c[:2] for c in record.q_changes["goal"]] == [(pc.goal, 6)]


def test_hunger_shutdown_overrides_everything():
    p = policy()
    o = obs(low=True)
    prefer(p, "hunger", 1, SHUTDOWN)
    d = p.decide(o)
    assert d.shutdown and d.sector is None
    record = p.learn(o, reached_goal=False)
    assert record.info["terminal"]
    # terminal: Q(1, shutdown) moves half-way to the shutdown reward (Case I, whole reward)
    assert record.q_changes == {"hunger": [(1, SHUTDOWN, 50.0, 30.0)]}
    assert record.rewards == {"hunger": CFG.hunger.reward_shutdown_low}


# --- eq. 4 -----------------------------------------------------------------------------------


def test_case_two_weights_each_active_agents_reward():
    p = policy()
    before = obs(ranges())
    pc = perceive(before, 0, CFG)
    prefer(p, "goal", pc.goal, 3)
    p.decide(before)
    after = obs(light=(150, 0, 0, 0, 0, 0, 0, 0), range_cm=ranges(s0=200), heading=135.0)
    record = p.learn(after, reached_goal=False)
    raw_goal = 150 - 90 + 10  # light gain along 135 deg absolute + no repetition
    raw_obstacle = 200 + 10
    assert record.info["case"] == "II"
    assert record.info["raw_rewards"]["goal"] == raw_goal
    assert record.rewards == pytest.approx(
        {
            "hunger": 0.1 * CFG.hunger.reward_continue_ok,
            "goal": 0.6 * raw_goal,
            "obstacle": 0.3 * raw_obstacle,
        }
    )
    assert set(record.q_changes) == {"hunger", "goal", "obstacle"}


def test_case_one_gives_the_whole_reward_to_hunger_only():
    p = policy()
    low = obs(low=True)
    prefer(p, "hunger", 1, 0)  # continue while low
    d = p.decide(low)
    assert not d.shutdown
    record = p.learn(obs(low=True, heading=45.0), reached_goal=False)
    assert record.info["case"] == "I"
    assert record.rewards == {"hunger": CFG.hunger.reward_continue_low}
    assert set(record.q_changes) == {"hunger"}


def test_standing_still_updates_only_hunger():
    p = policy()
    blocked = obs(ranges(s3=30, s6=20, s1=50))
    d = p.decide(blocked)
    assert d.sector is None and d.speed_level == 0
    record = p.learn(blocked, reached_goal=False)
    assert set(record.q_changes) == {"hunger"}


# --- the joint-action arbiters ---------------------------------------------------------------


def test_joint_actions_encode_shutdown_and_every_sector_speed_pair():
    assert N_JOINT_ACTIONS == 41
    assert decode_joint_action(0) is None
    assert all(
        decode_joint_action(joint_action(k, s)) == (k, s) for k in range(8) for s in range(5)
    )


def _zeroed(arbiter):
    """A joint-action policy with every table at 0, the observation and its percepts."""
    p, o = policy(arbiter=arbiter), obs()
    for name in ("hunger", "obstacle", "goal"):
        p.agents[name].table.values[:] = 0.0
    return p, o, perceive(o, 0, CFG)


def test_sum_q_acts_on_the_summed_values_and_learns_sarsa():
    p, o, pc = _zeroed("sum_q")
    a, b = joint_action(2, 1), joint_action(5, 3)
    p.agents["goal"].table.values[pc.goal, a] = 5.0
    p.agents["obstacle"].table.values[pc.obstacle, b] = 4.0
    p.agents["hunger"].table.values[pc.hunger, b] = 2.0  # 4 + 2 > 5
    d = p.decide(o)
    assert (d.sector, d.speed_level) == (5, 3)
    record = p.learn(o, reached_goal=False)  # same sweep again: next action = b again
    assert record.info["next_joint_action"] == b
    # goal: Q(x, b) = 0; target = 0.6 * r_goal + 0.6 * Q(x', b) = 0.6 * r_goal (0 + 0.6 * 0)
    ((state, action, old, new),) = record.q_changes["goal"]
    assert (state, action, old) == (pc.goal, b, 0.0)
    assert new == pytest.approx(0.5 * record.rewards["goal"])
    assert p.decide(o).info["actions"]["notes"] == ["sarsa: action chosen at the last update"]


def test_w_learning_obeys_the_highest_w_and_moves_a_losers_w_toward_its_loss():
    p, o, pc = _zeroed("w_learning")
    a, b = joint_action(3, 2), joint_action(6, 4)
    p.agents["goal"].table.values[pc.goal, a] = 10.0
    p.agents["obstacle"].table.values[pc.obstacle, b] = 10.0
    p.arbiter.w["obstacle"][pc.obstacle] = 1.0  # obstacle wins
    d = p.decide(o)
    assert d.info["actions"]["winner"] == "obstacle"
    assert (d.sector, d.speed_level) == (6, 4)
    record = p.learn(obs(heading=270.0), reached_goal=False)
    r_goal = record.rewards["goal"]
    # goal lost: loss = Q(x, a_goal*) - (r + gamma * max Q(x', .)) = 10 - (r + 0.6 * 10)
    loss = 10.0 - (r_goal + 0.6 * 10.0)
    rate = CFG.arbiter.w_learning_rate
    assert record.info["w_changes"]["goal"] == [pc.goal, 0.0, pytest.approx(rate * loss)]
    assert "obstacle" not in record.info["w_changes"]


def test_arbiters_by_name_and_unknown_names():
    assert make_arbiter("priority").name == "priority"
    with pytest.raises(ValueError, match="unknown arbiter 'vote'; expected one of"):
        make_arbiter("vote")


@pytest.mark.parametrize("name", ["priority", "sum_q", "w_learning"])
def test_no_arbiter_shuts_a_healthy_rover_down(name):
    cfg = load_humaq_config(
        {**PAPER, "exploration": {"strategy": "epsilon_greedy", "epsilon_initial": 1.0}}
    )
    p = policy(cfg, arbiter=name)
    for table in (a.table for a in p.agents.values()):
        table.values[:, 0] = 1000.0  # shutdown is the favourite everywhere (joint action 0)
    p.agents["hunger"].table.values[:, 1] = 1000.0
    for _ in range(100):
        d = p.decide(obs())
        assert not d.shutdown
        p.learn(obs(), reached_goal=False)


def test_stored_tables_have_the_arbiters_widths():
    assert {a.table.shape[1] for a in policy(arbiter="sum_q").agents.values()} == {41}
    assert {n: a.table.shape for n, a in policy().agents.items()} == {
        "hunger": (2, 2),
        "obstacle": (250, 5),
        "goal": (1024, 8),
    }


# --- backward episode replay -----------------------------------------------------------------


def _three_steps_to_the_goal(passes):
    """A run of three goal-agent updates, the last at the goal; returns the policy and the
    (state, action) of each update, before end_run."""
    cfg = load_humaq_config(
        {**PAPER, **GREEDY, "learning": {"gamma": 0.6, "replay_passes": passes}}
    )
    p = policy(cfg)
    lights = [(10, 50, 20, 90, 0, 0, 70, 5), (10, 60, 20, 120, 0, 0, 70, 5),
              (10, 60, 20, 200, 0, 0, 70, 5), (10, 60, 20, 400, 0, 0, 70, 5)]  # fmt: skip
    steps = []
    for i, (now, nxt) in enumerate(itertools.pairwise(lights)):
        decision = p.decide(obs(light=now))
        record = p.learn(obs(light=nxt), reached_goal=i == 2)
        (state, action, _, _) = record.q_changes["goal"][0]
        steps.append((state, action))
        assert decision.sector == action
    return p, steps


def test_replay_passes_zero_leaves_the_tables_as_the_run_left_them():
    p, _ = _three_steps_to_the_goal(passes=0)
    before = p.agents["goal"].table.values.copy()
    p.end_run()
    assert np.array_equal(p.agents["goal"].table.values, before)


def test_backward_replay_carries_the_goal_bonus_to_the_first_update_of_the_run():
    p, steps = _three_steps_to_the_goal(passes=1)
    table = p.agents["goal"].table
    first = steps[0]
    value, visits = table.values[first], table.visits.copy()
    p.end_run()
    assert table.values[first] > value  # the +100 at the goal now reaches the first choice
    for state, action in set(steps):  # each update applied once more
        assert table.visits[state, action] == visits[state, action] + steps.count((state, action))


def _aliased_episode():
    """Two goal updates: state 0 -> state 1 (reward 0), then state 1 -> terminal with a loss
    (reward -1). State 1's other action holds a high value learned elsewhere (an aliased
    state), which the one-step target of the first update bootstraps from."""
    from companion.humaq.agents import QTable
    from companion.humaq.arbiters import _GoalUpdate

    table = QTable(np.zeros((2, 2)), np.zeros((2, 2), dtype=np.int64))
    table.values[1, 1] = 50.0
    first = _GoalUpdate(0, 0, 0.0, 1, None, 0.9)
    last = _GoalUpdate(1, 0, -1.0, None, None, 0.9)
    return table, first, last


@pytest.mark.parametrize(("lam", "target"), [(0.0, 0.9 * 50.0), (1.0, 0.9 * -1.0)])
def test_lambda_replay_moves_toward_the_runs_return_not_an_aliased_bootstrap(lam, target):
    from companion.humaq.arbiters import replay_episode

    learning = load_humaq_config({"learning": {"replay_lambda": lam}}).learning
    table, first, last = _aliased_episode()
    replay_episode([first, last], table, learning)
    assert table.values[1, 0] == pytest.approx(0.5 * -1.0)  # the terminal loss, beta 0.5
    # lambda 0: the first choice takes max Q(state 1) = 50 at face value; lambda 1: the
    # return the run actually met after it, gamma x -1
    assert table.values[0, 0] == pytest.approx(0.5 * target)


def test_lambda_replay_cuts_the_chain_where_the_next_update_starts_elsewhere():
    from companion.humaq.arbiters import _GoalUpdate, replay_episode

    learning = load_humaq_config({"learning": {"replay_lambda": 1.0}}).learning
    table, first, _ = _aliased_episode()
    elsewhere = _GoalUpdate(0, 1, -1.0, None, None, 0.9)  # does not start in state 1
    replay_episode([first, elsewhere], table, learning)
    assert table.values[0, 0] == pytest.approx(0.5 * 0.9 * 50.0)  # the one-step target
