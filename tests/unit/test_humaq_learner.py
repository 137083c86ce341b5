"""HuMAQ as a Policy: determinism, the safety floor, state round trips, run bookkeeping."""

import json
import math

import numpy as np
import pytest

from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ, PolicyStateError, describe, describe_update
from companion.humaq.types import Observation, Policy, Sweep

PAPER = {"preset": "paper"}  # these tests check the paper's rules, not the default learner's

CFG = load_humaq_config(PAPER)


def sweep_at(x, y, heading, lamp=(3.0, 4.0)):
    """A point lamp seen from (x, y): brighter toward the lamp and nearer to it."""
    light, dist = [], math.hypot(lamp[0] - x, lamp[1] - y)
    for k in range(8):
        a = math.radians(heading + 45 * k)
        cos = ((lamp[0] - x) * math.sin(a) + (lamp[1] - y) * math.cos(a)) / dist
        light.append(round(40 + 2000 / (dist * dist + 1) * max(cos, 0.0) ** 2, 3))
    return Sweep(tuple(light), (255.0,) * 8, heading % 360, 0.0)


def drive(policy, steps, seed=0):
    """Run `steps` updates in a tiny kinematic world; returns the update records."""
    x, y, heading = 0.0, 0.0, 0.0
    o = Observation(sweep_at(x, y, heading), 8.0, False, False)
    records = []
    for _ in range(steps):
        d = policy.decide(o)
        if d.sector is not None:
            heading = (heading + 45 * d.sector) % 360
            metres = 0.1 * (d.speed_level + 1)
            x += metres * math.sin(math.radians(heading))
            y += metres * math.cos(math.radians(heading))
        o = Observation(sweep_at(x, y, heading), 8.0, False, False)
        records.append(policy.learn(o, reached_goal=False))
    return records


def fresh(seed=0, cfg=CFG, arbiter=None):
    p = HuMAQ(cfg, np.random.default_rng(seed), arbiter)
    p.begin_run(0)
    return p


def test_humaq_is_a_policy():
    assert isinstance(fresh(), Policy)


@pytest.mark.parametrize("arbiter", ["priority", "sum_q", "w_learning"])
def test_same_seed_same_observations_same_decisions_and_tables(arbiter):
    a, b = fresh(5, arbiter=arbiter), fresh(5, arbiter=arbiter)
    ra, rb = drive(a, 40), drive(b, 40)
    assert [r.decision for r in ra] == [r.decision for r in rb]
    assert [r.q_changes for r in ra] == [r.q_changes for r in rb]
    for name in a.agents:
        assert np.array_equal(a.agents[name].table.values, b.agents[name].table.values)


def test_different_seeds_give_different_tables():
    assert not np.array_equal(fresh(1).tables()["goal"], fresh(2).tables()["goal"])


def test_initial_table_is_seeded_random_in_the_configured_range():
    goal = fresh(3).tables()["goal"]
    assert goal.min() >= CFG.learning.init_low and goal.max() < CFG.learning.init_high
    assert np.unique(goal).size == goal.size


def test_init_offset_shifts_one_agents_initial_table():
    cfg = load_humaq_config({**PAPER, "learning": {"init_offset": {"goal": 18.0}}})
    tables = HuMAQ(cfg, np.random.default_rng(3)).tables()
    assert tables["goal"].min() >= 17.0 and tables["goal"].max() < 19.0
    assert tables["obstacle"].max() < CFG.learning.init_high


def test_update_record_reports_exact_q_changes():
    p = fresh()
    before = {n: t.copy() for n, t in p.tables().items()}
    (record,) = drive(p, 1)
    assert record.index == 1
    for name, changes in record.q_changes.items():
        for state, action, old, new in changes:
            assert before[name][state, action] == old
            assert p.agents[name].table.values[state, action] == new


def test_safety_floor_shuts_down_whatever_the_tables_say():
    p = fresh()
    p.agents["hunger"].table.values[:, 0] = 1e6  # "continue" is hugely preferred
    critical = Observation(sweep_at(0, 0, 0), 6.0, True, True)
    d = p.decide(critical)
    assert d.shutdown and d.info["safety_floor"]
    record = p.learn(critical, reached_goal=False)
    assert record.q_changes == {} and record.info["terminal"]


def test_running_into_the_floor_punishes_the_hunger_continue():
    p = fresh()
    p.agents["hunger"].table.values[1] = [5.0, 0.0]  # continue on a low battery
    low = Observation(sweep_at(0, 0, 0), 7.0, True, False)
    p.decide(low)
    record = p.learn(Observation(sweep_at(0, 0, 0), 6.0, True, True), reached_goal=False)
    expected = CFG.hunger.reward_continue_low + CFG.hunger.reward_reached_critical
    assert record.rewards == {"hunger": expected}
    assert record.q_changes["hunger"] == [(1, 0, 5.0, 5.0 + 0.5 * (expected - 5.0))]  # terminal


def test_goal_reached_is_a_terminal_update_with_the_bonus():
    p = fresh()
    o = Observation(sweep_at(0, 0, 0), 8.0, False, False)
    p.decide(o)
    record = p.learn(o, reached_goal=True)
    assert record.info["terminal"]
    assert record.info["raw_rewards"]["goal"] == CFG.rewards.goal_reached + 10.0


def test_the_closing_sweep_counts_once_for_repetition():
    p = fresh()
    still = Observation(sweep_at(0, 0, 0), 8.0, False, False)
    reps = []
    for _ in range(6):
        d = p.decide(still)
        reps.append(d.info["percepts"]["rep"])
        p.learn(still, reached_goal=False)
    # sweeps seen: 1 at the first decide, then one per learn -> window of 5 full at decide 5
    assert reps == [0, 0, 0, 0, 1, 1]


def test_call_order_errors_are_clear():
    p = HuMAQ(CFG, np.random.default_rng(0))
    o = Observation(sweep_at(0, 0, 0), 8.0, False, False)
    with pytest.raises(RuntimeError, match="before begin_run"):
        p.decide(o)
    p.begin_run(0)
    with pytest.raises(RuntimeError, match="without an open decide"):
        p.learn(o, False)
    p.decide(o)
    with pytest.raises(RuntimeError, match="twice without learn"):
        p.decide(o)


def test_exploration_decays_with_completed_runs_and_survives_a_state_round_trip():
    p = fresh()
    first = p.decide(Observation(sweep_at(0, 0, 0), 8.0, False, False))
    p.end_run()
    assert p.runs_completed == 1
    q = HuMAQ(CFG, np.random.default_rng(9))
    q.load_state_dict(p.state_dict())
    q.begin_run(1)
    second = q.decide(Observation(sweep_at(0, 0, 0), 8.0, False, False))
    t0 = first.info["exploration"]["temperature"]
    assert second.info["exploration"]["temperature"] == pytest.approx(
        t0 * CFG.exploration.temperature_decay
    )


def test_state_dict_round_trip_restores_tables_visits_and_counters():
    p = fresh()
    drive(p, 20)
    p.end_run()
    q = HuMAQ(CFG, np.random.default_rng(1))
    q.load_state_dict(p.state_dict())
    assert q.state_dict()["runs_completed"] == 1 and q.updates_total == 20
    for name in p.agents:
        assert np.array_equal(p.agents[name].table.values, q.agents[name].table.values)
        assert np.array_equal(p.agents[name].table.visits, q.agents[name].table.visits)


def test_state_dict_is_a_copy():
    p = fresh()
    state = p.state_dict()
    state["agents"]["goal"]["q"][:] = 0.0
    assert p.tables()["goal"].any()


def test_loading_a_mismatching_state_is_a_clear_error():
    state = fresh().state_dict()
    with pytest.raises(PolicyStateError, match="arbiter: expected 'sum_q', got 'priority'"):
        fresh(arbiter="sum_q").load_state_dict(state)
    state["agents"]["goal"]["q"] = np.zeros((512, 8))
    with pytest.raises(
        PolicyStateError, match=r"goal.q shape: expected \(1024, 8\), got \(512, 8\)"
    ):
        fresh().load_state_dict(state)
    with pytest.raises(PolicyStateError, match="schema"):
        fresh().load_state_dict({"schema": "other"})


def test_decision_info_is_json_and_describe_is_one_line():
    p = fresh()
    (record,) = drive(p, 1)
    json.dumps(record.decision.info)
    json.dumps(record.info)
    line = describe_update(record)
    assert "\n" not in line and line.startswith("#1 ")
    assert "sector" in describe(record.decision) or "stand still" in describe(record.decision)
    assert "rewards hunger=" in line and " goal=" in line


def test_learning_turns_toward_the_light_in_a_point_lamp_world():
    """Across runs, greedy decisions from the start converge on the lamp's side (sector 0/1)."""
    p = HuMAQ(CFG, np.random.default_rng(0))
    for run in range(6):
        p.begin_run(run)
        drive(p, 30)
        p.end_run()
    p.begin_run(6)
    d = p.decide(Observation(sweep_at(0, 0, 0), 8.0, False, False))
    assert d.sector in (0, 1)  # the lamp at (3, 4) bears 37 deg: sectors 0 and 1 face it
