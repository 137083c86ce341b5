"""The learner's departures from the paper, each against a configuration that names it: the
innate prior, Rule I as a mask, the dark-view wander (its glimmer, its turn when the view
repeats) and its delayed (SMDP) credit, the potential-based light gain, the clearance
classes, the count bonus and the presets."""

import numpy as np
import pytest

from companion.humaq.agents import GoalSeekingAgent, QTable, Transition, select_action
from companion.humaq.arbiters import (
    N_JOINT_ACTIONS,
    decode_joint_action,
    make_arbiter,
    wander_heading,
)
from companion.humaq.config import (
    HumaqConfigError,
    load_humaq_config,
    preset_dict,
    preset_names,
)
from companion.humaq.learner import HuMAQ, innate_prior
from companion.humaq.states import (
    N_GOAL_STATES,
    decode_goal_state,
    glimmer_sector,
    goal_state,
    n_goal_states,
    perceive,
    split_goal_state,
)
from companion.humaq.types import Observation, Sweep

PAPER = {"preset": "paper"}
GREEDY = {"exploration": {"strategy": "epsilon_greedy", "epsilon_initial": 0.0, "epsilon_min": 0.0}}
# b1 = sector 3, b2 = sector 6, b3 = sector 1 (every sector lit above a 0 margin)
LIGHT = (10.0, 50.0, 20.0, 90.0, 0.0, 0.0, 70.0, 5.0)
DARK = (40.0, 41.0, 39.0, 40.0, 40.0, 41.0, 40.0, 39.0)


def cfg(**tables):
    """The paper preset, greedy, with `tables` laid on top."""
    over = {**PAPER, **GREEDY}
    for key, value in tables.items():
        over[key] = {**over.get(key, {}), **value}
    return load_humaq_config(over)


def obs(light=LIGHT, range_cm=(255.0,) * 8, heading=0.0):
    return Observation(Sweep(tuple(light), tuple(range_cm), heading, 0.0), 8.0, False, False)


def policy(config, seed=0):
    p = HuMAQ(config, np.random.default_rng(seed))
    p.begin_run(0)
    return p


# --- presets ---------------------------------------------------------------------------------


def test_presets_are_default_and_paper_and_the_config_names_its_preset():
    assert preset_names()[0] == "default" and "paper" in preset_names()
    assert load_humaq_config().preset == "default"
    paper = load_humaq_config({"preset": "paper"})
    assert paper.preset == "paper"
    assert paper.learning.prior.goal_toward_brightest == 0.0
    assert paper.rewards.light_gain == "moved_direction"
    assert paper.ranks.glimmer_counts == 0.0 and not paper.arbiter.dark_repeat_turn
    assert paper.learning.prior.goal_rank_share == 0.0
    assert paper.arbiter.all_blocked == "stand_still" and paper.arbiter.rule_one == "fallback"


def test_a_preset_sets_only_keys_the_defaults_have_and_user_keys_win_over_it():
    # every key of the paper preset is a key of defaults.toml (load would fail otherwise)
    assert set(preset_dict("paper")) <= set(load_humaq_config().to_dict())
    over = load_humaq_config({"preset": "paper", "rewards": {"repetition_scale": 0.5}})
    assert over.rewards.repetition_scale == 0.5 and over.rewards.light_gain == "moved_direction"


def test_an_unknown_preset_is_an_error_naming_the_known_ones():
    with pytest.raises(HumaqConfigError, match=r"humaq.preset: expected one of .*paper.*'nope'"):
        load_humaq_config({"preset": "nope"})


# --- innate prior ----------------------------------------------------------------------------


def test_goal_prior_favours_the_rotation_toward_b1_in_every_state():
    config = cfg(learning={"prior": {"goal_toward_brightest": 10.0}})
    prior = innate_prior("goal", N_GOAL_STATES, make_arbiter("priority"), config)
    for state in (0, 77, 513, N_GOAL_STATES - 1):
        b1 = decode_goal_state(state)[0]
        assert prior[state, b1] == 10.0 and prior[state].sum() == 10.0
    p = policy(config)
    d = p.decide(obs())  # b1 = sector 3: the untrained rover follows the light
    assert d.sector == 3


def test_obstacle_prior_rises_with_the_speed_level_and_joint_tables_get_both():
    config = cfg(
        learning={"prior": {"goal_toward_brightest": 10.0, "obstacle_per_speed_level": 5.0}}
    )
    prior = innate_prior("obstacle", 250, make_arbiter("priority"), config)
    assert np.array_equal(prior[0], [0.0, 5.0, 10.0, 15.0, 20.0])
    joint = innate_prior("goal", N_GOAL_STATES, make_arbiter("sum_q"), config)
    b1 = decode_goal_state(5)[0]
    for a in range(N_JOINT_ACTIONS):
        move = decode_joint_action(a)
        assert joint[5, a] == (10.0 if move is not None and move[0] == b1 else 0.0)


def test_goal_prior_gives_b2_and_b3_a_shrinking_share_so_a_closed_b1_goes_to_b2():
    config = cfg(
        learning={
            "prior": {
                "goal_toward_brightest": 10.0,
                "goal_rank_share": 0.5,
                "goal_repeating_b1_share": 0.0,
            }
        },
        arbiter={"rule_one": "mask"},
    )
    prior = innate_prior("goal", N_GOAL_STATES, make_arbiter("priority"), config)
    state = goal_state(3, 6, 1, 0)
    assert (prior[state, 3], prior[state, 6], prior[state, 1]) == (10.0, 5.0, 2.5)
    assert prior[state].sum() == 17.5
    repeating = goal_state(3, 6, 1, 1)  # the view repeats: following b1 got nowhere
    assert (prior[repeating, 3], prior[repeating, 6]) == (0.0, 5.0)
    pillar = tuple(20.0 if k == 3 else 255.0 for k in range(8))  # b1 = sector 3 in zone 0
    assert policy(config).decide(obs(range_cm=pillar)).sector == 6  # b2, as phototaxis would


def test_prior_draws_nothing_from_the_generator():
    plain, primed = cfg(), cfg(learning={"prior": {"goal_toward_brightest": 10.0}})
    a, b = policy(plain, 4), policy(primed, 4)
    diff = b.tables()["goal"] - a.tables()["goal"]
    assert set(np.unique(diff)) == {0.0, 10.0}
    assert a.rng.random() == b.rng.random()


# --- Rule I as a mask --------------------------------------------------------------------------


def test_mask_lets_the_goal_agent_choose_only_open_sectors_and_value_them():
    config = cfg(arbiter={"rule_one": "mask"})
    p = policy(config)
    blocked = [255.0] * 8
    blocked[3] = 30.0  # b1 in zone 0
    o = obs(range_cm=blocked)
    state = perceive(o, 0, config).goal
    table = p.agents["goal"].table.values
    table[state] = 0.0
    table[state, 3] = 100.0  # the blocked sector is the table's favourite
    table[state, 5] = 20.0
    d = p.decide(o)
    assert d.sector == 5  # the best open sector, not Rule I's fallback to b2 = 6
    assert not any("rule I" in n for n in d.info["actions"]["notes"])
    # the bootstrap of the next state ignores its blocked favourite too
    rec = p.learn(o, reached_goal=False)
    ((_, _, old, new),) = rec.q_changes["goal"]
    reward = rec.rewards["goal"]
    beta = config.learning.beta(0)
    assert new == pytest.approx(old + beta * (reward + config.learning.gamma * 20.0 - old))


def test_paper_fallback_goes_to_the_next_bright_sector():
    config = cfg()
    p = policy(config)
    blocked = [255.0] * 8
    blocked[3] = 30.0
    o = obs(range_cm=blocked)
    state = perceive(o, 0, config).goal
    table = p.agents["goal"].table.values
    table[state] = 0.0
    table[state, 3] = 100.0
    assert p.decide(o).sector == 6  # b2


# --- dark view: wander, and the delayed credit ---------------------------------------------


def test_a_dark_view_wanders_straight_and_does_not_update_the_goal_agent():
    config = cfg(ranks={"dark_margin_counts": 6.0}, arbiter={"dark_view": "wander"})
    p = policy(config)
    d = p.decide(obs(DARK))
    assert d.sector == 0 and "no light seen: wander" in d.info["actions"]["notes"]
    rec = p.learn(obs(DARK), reached_goal=False)
    assert "goal" not in rec.q_changes and "obstacle" in rec.q_changes


# the far lamp at night in sector 4, under a 6-count margin on its own (1-count noise)
NIGHT = (3.0, 3.0, 3.0, 4.0, 9.0, 4.0, 3.0, 2.0)
NIGHT_AGAIN = (2.0, 4.0, 2.0, 4.0, 7.0, 2.0, 2.0, 1.0)
GLIMMER = {"ranks": {"dark_margin_counts": 6.0, "glimmer_counts": 6.0}}


def test_a_glimmer_is_the_brightest_sector_two_sweeps_agree_on():
    def sweep(light, heading=0.0):
        return Sweep(tuple(light), (255.0,) * 8, heading, 0.0)

    assert glimmer_sector(sweep(NIGHT_AGAIN), sweep(NIGHT), 6.0) == 4  # 5 + 6 counts over
    assert glimmer_sector(sweep(NIGHT_AGAIN), sweep(NIGHT), 12.0) is None  # too faint
    assert glimmer_sector(sweep(NIGHT_AGAIN), sweep(NIGHT), 0.0) is None  # off
    assert glimmer_sector(sweep(NIGHT_AGAIN), None, 6.0) is None  # the run's first sweep
    # the rover turned 180 degrees between the sweeps: the lamp is now dead ahead
    ahead = NIGHT_AGAIN[4:] + NIGHT_AGAIN[:4]
    assert glimmer_sector(sweep(ahead, 0.0), sweep(NIGHT, 180.0), 6.0) == 0
    # turned 90 degrees clockwise: the lamp, behind at first, is now off the right beam (2)
    right = NIGHT_AGAIN[2:] + NIGHT_AGAIN[:2]
    assert right.index(max(right)) == 2
    assert glimmer_sector(sweep(right, 270.0), sweep(NIGHT, 180.0), 6.0) == 2
    assert glimmer_sector(sweep(right, 90.0), sweep(NIGHT, 180.0), 6.0) is None  # other way
    # noise brightest in a new direction each sweep: no glimmer
    assert glimmer_sector(sweep(NIGHT_AGAIN[::-1]), sweep(NIGHT), 6.0) is None


def test_the_wander_turns_to_a_glimmer_against_the_sweep_before_and_leaves_the_goal_open():
    config = cfg(**GLIMMER, arbiter={"dark_view": "wander"})
    p = policy(config)
    first = p.decide(obs(NIGHT))  # one sweep: nothing to agree with yet
    assert first.sector == 0 and "no light seen: wander" in first.info["actions"]["notes"]
    rec = p.learn(obs(NIGHT_AGAIN), reached_goal=False)
    assert "goal" not in rec.q_changes  # the wander is not the goal agent's choice
    second = p.decide(obs(NIGHT_AGAIN))  # the sweep that closed the step, against NIGHT
    assert second.sector == 4
    assert "no light seen: glimmer at sector 4" in second.info["actions"]["notes"]
    # a sweep whose brightest sector disagrees with the one before: no glimmer, although it
    # would be one against itself
    elsewhere = (2.0, 4.0, 9.0, 4.0, 3.0, 2.0, 2.0, 1.0)
    p.learn(obs(elsewhere), reached_goal=False)
    third = p.decide(obs(elsewhere))
    assert third.sector == 0 and third.info["percepts"]["glimmer"] is None


def test_a_sweep_looked_at_before_the_first_decision_confirms_a_glimmer_at_once():
    config = cfg(**GLIMMER, arbiter={"dark_view": "wander"})
    p = policy(config)
    p.look(obs(NIGHT))  # head.start_sweeps = 2: the controller's earlier sweep
    first = p.decide(obs(NIGHT_AGAIN))
    assert first.sector == 4 and first.info["percepts"]["glimmer"] == 4
    assert first.info["percepts"]["rep"] == 0  # looking is not a move: repetition waits
    p.learn(obs(NIGHT_AGAIN), reached_goal=False)
    p.end_run()
    p.begin_run(1)  # a new run forgets the last one's sweeps
    assert p.decide(obs(NIGHT_AGAIN)).sector == 0


def test_a_glimmer_wins_over_the_repeating_view_turn_unless_told_otherwise():
    config = cfg(**GLIMMER, arbiter={"dark_view": "wander", "dark_repeat_turn": True})
    repeating = perceive(obs(NIGHT_AGAIN), 1, config, obs(NIGHT).sweep)
    assert repeating.glimmer == 4 and repeating.rep == 1
    rng = np.random.default_rng(0)
    assert wander_heading(repeating, rng) == (4, "no light seen: glimmer at sector 4", False)
    turns = {wander_heading(repeating, rng, glimmer_first=False)[0] for _ in range(50)}
    assert turns == set(range(1, 8))  # the turn first: the glimmer is ignored
    assert load_humaq_config().arbiter.glimmer_before_turn
    assert not load_humaq_config(PAPER).arbiter.glimmer_before_turn


def test_the_speed_choice_decays_below_the_exploration_floor_the_direction_keeps():
    def explored(config, runs_completed=4, n=2000):
        p = HuMAQ(config, np.random.default_rng(3))
        p.runs_completed = runs_completed  # set E
        counts = {"goal": 0, "obstacle": 0}
        for k in range(n):
            p.begin_run(k)
            flags = p.decide(obs(LIGHT)).info["actions"]["explored"]
            p.learn(obs(LIGHT), reached_goal=False)
            counts = {name: counts[name] + flags[name] for name in counts}
        return {name: c / n for name, c in counts.items()}

    default = load_humaq_config()
    assert default.exploration.epsilon_min == 0.1 and not default.exploration.floor_speed
    rates = explored(default)  # epsilon at set E: max(0.1, 0.15 * 0.5^4) for the direction
    assert 0.06 < rates["goal"] < 0.13  # 0.1 x 7/8 of the draws pick another sector
    assert rates["obstacle"] < 0.02  # 0.15 * 0.5^4 = 0.009 (x 4/5 pick another level)
    rates = explored(load_humaq_config({"exploration": {"floor_speed": True}}))
    assert 0.06 < rates["obstacle"] < 0.11  # 0.1 x 4/5


def test_a_dark_view_that_repeats_turns_the_wander_to_a_random_open_sector():
    config = cfg(**GLIMMER, arbiter={"dark_view": "wander", "dark_repeat_turn": True})
    rng = np.random.default_rng(0)
    repeating = perceive(obs(DARK), 1, config)
    turns = {wander_heading(repeating, rng)[0] for _ in range(50)}
    assert turns == set(range(1, 8))  # never on along the heading that is getting nowhere
    walled = perceive(obs(DARK, (255.0,) + (20.0,) * 7), 1, config)
    assert wander_heading(walled, rng) == (0, "no light seen: wander", False)  # nowhere to go
    assert wander_heading(repeating, rng, repeat_turn=False)[0] == 0
    p = policy(config)  # through the repetition tracker: the fifth same sweep turns the rover
    sectors = []
    for _ in range(5):
        sectors.append(p.decide(obs(DARK)).sector)
        p.learn(obs(DARK), reached_goal=False)
    assert sectors[:4] == [0, 0, 0, 0] and sectors[4] != 0


def test_a_glimmer_holds_a_repeating_view_for_one_window_then_the_turn_frees_the_rover():
    def notes(glimmer_first, n=11):
        arbiter = {"dark_view": "wander", "dark_repeat_turn": True,
                   "glimmer_before_turn": glimmer_first}  # fmt: skip
        p = policy(cfg(**GLIMMER, arbiter=arbiter))
        p.look(obs(NIGHT))
        out = []
        for _ in range(n):  # the same faint lamp every sweep: a rover stuck short of it
            out.append(p.decide(obs(NIGHT_AGAIN)).info["actions"]["notes"][0])
            p.learn(obs(NIGHT_AGAIN), reached_goal=False)
        return out

    window = load_humaq_config().repetition.window
    glimmer, turn = "no light seen: glimmer at sector 4", "no light seen, view repeats: turn"
    first = notes(True)  # the view repeats from the window-th sweep (the look does not count)
    assert first[: 2 * window - 1] == [glimmer] * (2 * window - 1)
    assert first[2 * window - 1].startswith(turn)  # a window of repeating views held: turn
    later = notes(False)
    assert later[: window - 1] == [glimmer] * (window - 1)
    assert later[window - 1].startswith(turn)  # the turn first, at once


def test_after_a_turn_the_wander_holds_its_new_heading_for_a_window_run_and_tumble():
    def sectors(hold, n=12):
        arbiter = {"dark_view": "wander", "dark_repeat_turn": True, "dark_turn_hold": hold}
        p = policy(cfg(**GLIMMER, arbiter=arbiter))
        out = []
        for _ in range(n):  # a dark region: every view the same, so every one repeats
            out.append(p.decide(obs(DARK)).sector)
            p.learn(obs(DARK), reached_goal=False)
        return out

    window = load_humaq_config().repetition.window
    held = sectors(True)
    assert held[: window - 1] == [0] * (window - 1) and held[window - 1] != 0  # the tumble
    assert held[window : 2 * window] == [0] * window  # the run: on along the new heading
    assert held[2 * window] != 0  # the view still repeats: tumble again
    assert all(s != 0 for s in sectors(False)[window - 1 :])  # a turn every update
    assert load_humaq_config().arbiter.dark_turn_hold
    assert not load_humaq_config(PAPER).arbiter.dark_turn_hold


def test_a_choice_into_the_dark_is_credited_when_light_is_seen_again():
    config = cfg(ranks={"dark_margin_counts": 6.0}, arbiter={"dark_view": "wander"})
    gamma = config.learning.gamma
    p = policy(config)
    lit = obs(LIGHT)
    d = p.decide(lit)
    start = (perceive(lit, 0, config).goal, d.sector)
    first = p.learn(obs(DARK), reached_goal=False)  # into the dark: the choice stays open
    assert "goal" not in first.q_changes
    p.decide(obs(DARK))
    second = p.learn(obs(DARK), reached_goal=False)  # still dark
    assert "goal" not in second.q_changes
    p.decide(obs(DARK))
    future = p.agents["goal"].table.values[perceive(lit, 0, config).goal].max()
    third = p.learn(lit, reached_goal=False)  # light again: the first choice is credited
    ((state, action, old, new),) = third.q_changes["goal"]
    assert (state, action) == start
    w = config.weights.goal
    r = [first.info["raw_rewards"]["goal"] * w, second.info["raw_rewards"]["goal"] * w,
         third.info["raw_rewards"]["goal"] * w]  # fmt: skip
    target = r[0] + gamma * r[1] + gamma**2 * r[2] + gamma**3 * future
    assert new == pytest.approx(old + config.learning.beta(0) * (target - old))


def test_any_lit_is_always_true_with_the_papers_ranking():
    config = cfg()
    assert perceive(obs(DARK), 0, config).light_seen
    margin = cfg(ranks={"dark_margin_counts": 6.0})
    assert not perceive(obs(DARK), 0, margin).light_seen
    assert perceive(obs(LIGHT), 0, margin).light_seen


# --- rewards ----------------------------------------------------------------------------------


def test_potential_light_gain_is_gamma_times_after_minus_before_less_the_step_cost():
    config = cfg(rewards={"light_gain": "potential", "repetition_scale": 0.0, "step_cost": 2.0})
    agent = GoalSeekingAgent(QTable(np.zeros((1024, 8)), np.zeros((1024, 8), int)))
    before, after = obs(LIGHT), obs(tuple(v + 30.0 for v in LIGHT))
    step = Transition(before, after, perceive(before, 0, config), perceive(after, 0, config),
                      sector=3, shutdown=False, reached_goal=False)  # fmt: skip
    gamma = config.learning.gamma
    assert agent.reward(step, config) == pytest.approx(gamma * 120.0 - 90.0 - 2.0)


# --- clearance classes ---------------------------------------------------------------------


def test_clearance_classes_split_the_goal_state_by_b1s_range():
    config = cfg(ranks={"b1_clearance_edges_cm": [50.0, 200.0]})
    assert n_goal_states(config) == 3 * N_GOAL_STATES
    near = [255.0] * 8
    near[3] = 120.0  # b1 = sector 3 at 1.2 m
    paper_state = perceive(obs(), 0, cfg()).goal
    assert perceive(obs(), 0, config).goal == paper_state + 2 * N_GOAL_STATES
    assert split_goal_state(perceive(obs(range_cm=near), 0, config).goal) == (1, paper_state)
    assert policy(config).tables()["goal"].shape == (3 * N_GOAL_STATES, 8)


# --- count bonus ----------------------------------------------------------------------------


def test_count_bonus_turns_a_choice_toward_the_less_tried_action():
    config = cfg(exploration={"count_bonus": 3.0})
    row = np.array([10.0, 9.0, 0.0])
    rng = np.random.default_rng(0)
    tried = np.array([100, 0, 0])
    pick = select_action(row, config.exploration, 0, rng, visits=tried)
    assert pick.action == 1  # 10 + 0.3 < 9 + 3
    assert select_action(row, config.exploration, 0, rng).action == 0  # no visits: no bonus


# --- the joint arbiters obey Rules I and II ----------------------------------------------------


@pytest.mark.parametrize("arbiter", ["sum_q", "w_learning"])
def test_joint_arbiters_never_drive_into_zone_zero_nor_above_the_zone_cap(arbiter):
    config = load_humaq_config({**PAPER, "arbiter": {"name": arbiter}})
    p = policy(config, seed=3)
    near = [255.0, 30.0, 120.0, 30.0, 255.0, 60.0, 255.0, 30.0]  # zones 4 0 2 0 4 1 4 0
    caps = config.zones.speed_cap_by_zone
    for _ in range(200):  # set A explores at random: every allowed move gets its chance
        o = obs(range_cm=near)
        d = p.decide(o)
        if d.sector is not None:
            zone = perceive(o, 0, config).sector_zones[d.sector]
            assert zone > 0 and d.speed_level <= caps[zone]
        p.learn(o, reached_goal=False)


def test_replay_rebuilds_a_run_recorded_before_presets_on_the_paper_preset():
    from mission.replay.policy import _with_preset

    recorded = load_humaq_config({"preset": "paper"}).to_dict()
    old = {k: v for k, v in recorded.items() if k != "preset"}  # what such a run.json holds
    for table in ("prior",):  # keys added since are missing from it too
        old["learning"] = {k: v for k, v in old["learning"].items() if k != table}
    rebuilt = load_humaq_config(_with_preset(old))
    assert rebuilt.preset == "paper"
    assert rebuilt.to_dict() == recorded
    new = load_humaq_config().to_dict()
    assert load_humaq_config(_with_preset(new)).to_dict() == new  # a new record as it is


def test_replay_gives_a_key_a_default_record_lacks_its_value_from_before_the_key():
    from mission.replay.policy import _with_preset

    recorded = load_humaq_config().to_dict()  # the default preset, as a run.json holds it
    del recorded["learning"]["replay_passes"]  # recorded before the end-of-run replay existed
    rebuilt = load_humaq_config(_with_preset(recorded))
    assert rebuilt.preset == "default" and rebuilt.arbiter.rule_one == "mask"
    assert rebuilt.learning.replay_passes == 0  # the run did not replay its episode


def test_replay_rebuilds_a_default_run_from_before_the_glimmer_without_it():
    from mission.replay.policy import _with_preset

    recorded = load_humaq_config().to_dict()
    del recorded["ranks"]["glimmer_counts"]
    del recorded["arbiter"]["dark_repeat_turn"]
    del recorded["arbiter"]["glimmer_before_turn"]
    del recorded["arbiter"]["dark_turn_hold"]
    for key in ("goal_rank_share", "goal_repeating_b1_share"):
        del recorded["learning"]["prior"][key]
    rebuilt = load_humaq_config(_with_preset(recorded))
    assert rebuilt.arbiter.dark_view == "wander"  # the wander it had, as it was then
    assert rebuilt.ranks.glimmer_counts == 0.0 and not rebuilt.arbiter.dark_repeat_turn
    assert not rebuilt.arbiter.glimmer_before_turn and not rebuilt.arbiter.dark_turn_hold
    prior = rebuilt.learning.prior
    assert (prior.goal_rank_share, prior.goal_repeating_b1_share) == (0.0, 1.0)


def test_replay_rebuilds_a_default_run_from_before_the_speed_floor_with_it():
    from mission.replay.policy import _with_preset

    recorded = load_humaq_config().to_dict()
    del recorded["exploration"]["floor_speed"]  # then every agent explored at epsilon_min
    rebuilt = load_humaq_config(_with_preset(recorded))
    assert rebuilt.exploration.floor_speed and rebuilt.exploration.epsilon_min == 0.1


def test_the_dark_margin_follows_the_sweeps_own_noise():
    from companion.humaq.states import dark_margin_of

    night = [3.0, 3.0, 3.0, 4.0, 9.0, 4.0, 3.0, 2.0]  # a faint lamp in sector 4, 1-count noise
    day = [260.0, 250.0, 270.0, 255.0, 265.0, 262.0, 258.0, 300.0]  # 10-count noise
    assert dark_margin_of(night, 6.0) == 6.0  # a fixed margin: the lamp reads dark
    assert dark_margin_of(night, 2.0, 3.0) == pytest.approx(3.0 * 1.4826 * 0.5)
    assert dark_margin_of(day, 2.0, 3.0) == pytest.approx(3.0 * 1.4826 * 5.0)
    assert dark_margin_of([5.0] * 8, 2.0, 3.0) == 2.0  # no spread: the floor
    margin = cfg(ranks={"dark_margin_counts": 2.0, "dark_margin_sigmas": 3.0})
    seen = perceive(obs(tuple(night)), 0, margin)
    assert seen.light_seen and seen.ranks[0] == 4
    fixed = perceive(obs(tuple(night)), 0, cfg(ranks={"dark_margin_counts": 6.0}))
    assert not fixed.light_seen
