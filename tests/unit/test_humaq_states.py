"""State encodings (paper Tables II, IV, V), tie-breaking and the repetition percept."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.humaq.config import load_humaq_config
from companion.humaq.states import (
    N_GOAL_STATES,
    N_OBSTACLE_STATES,
    RepetitionTracker,
    brightest_sectors,
    decode_goal_state,
    decode_obstacle_state,
    goal_state,
    hunger_state,
    obstacle_state,
    perceive,
    sector_toward,
    zone_of,
)
from companion.humaq.types import Observation, Sweep

PAPER = {"preset": "paper"}  # these tests check the paper's rules, not the default learner's

EDGES = (50.0, 100.0, 150.0, 200.0)


def test_goal_state_index_matches_the_paper_numbering():
    assert goal_state(0, 1, 2, 0) == 20  # ((0*8+1)*8+2)*2+0
    assert goal_state(2, 3, 1, 1) == ((2 * 8 + 3) * 8 + 1) * 2 + 1 == 307
    assert goal_state(7, 7, 7, 1) == N_GOAL_STATES - 1 == 1023


@given(st.integers(0, N_GOAL_STATES - 1))
def test_goal_state_decodes_back(index):
    assert goal_state(*decode_goal_state(index)) == index


@given(st.integers(0, N_OBSTACLE_STATES - 1))
def test_obstacle_state_decodes_back(index):
    assert obstacle_state(*decode_obstacle_state(index)) == index


def test_obstacle_state_index():
    assert obstacle_state(0, 0, 0, 0) == 0
    assert obstacle_state(1, 2, 3, 0) == ((1 * 5 + 2) * 5 + 3) * 2 == 76
    assert obstacle_state(4, 4, 4, 1) == N_OBSTACLE_STATES - 1 == 249


@pytest.mark.parametrize(
    ("args", "message"),
    [((8, 0, 0, 0), "b1 must be a sector"), ((0, 0, 0, 2), "rep must be 0 or 1")],
)
def test_goal_state_rejects_bad_percepts(args, message):
    with pytest.raises(ValueError, match=message):
        goal_state(*args)


def test_brightest_sectors_orders_by_reading():
    assert brightest_sectors([10, 50, 20, 90, 0, 0, 70, 5]) == (3, 6, 1)


def test_brightest_sectors_ties_go_to_the_lower_sector():
    assert brightest_sectors([5.0] * 8) == (0, 1, 2)
    assert brightest_sectors([1, 9, 3, 9, 0, 9, 0, 0]) == (1, 3, 5)


def test_dark_margin_ranks_dark_sectors_in_sector_order():
    # median 40.5: with a 6-count margin only sectors 6 (52) and 3 (47) are lit; noise among
    # the dark ones (38..43) no longer picks b3
    light = [41, 38, 43, 47, 40, 39, 52, 40]
    assert brightest_sectors(light) == (6, 3, 2)  # the paper: noise decides b3
    assert brightest_sectors(light, dark_margin=6.0) == (6, 3, 0)
    assert brightest_sectors([40, 42, 38, 40, 41, 39, 53, 40], dark_margin=6.0) == (6, 0, 1)
    assert brightest_sectors([40.0] * 8, dark_margin=6.0) == (0, 1, 2)


def test_perceive_uses_the_configured_dark_margin():
    cfg = load_humaq_config({**PAPER, "ranks": {"dark_margin_counts": 6.0}})
    sweep = Sweep((41, 38, 43, 47, 40, 39, 52, 40), (255,) * 8, 0.0, 1.0)
    p = perceive(Observation(sweep, 8.0, battery_low=False, battery_critical=False), 0, cfg)
    assert p.ranks == (6, 3, 0)


def test_brightest_sectors_needs_eight_readings():
    with pytest.raises(ValueError, match="expected 8 light readings"):
        brightest_sectors([1, 2, 3])


@pytest.mark.parametrize(
    ("cm", "zone"),
    [(0, 0), (50, 0), (50.01, 1), (100, 1), (149.9, 2), (150, 2), (200, 3), (200.5, 4), (255, 4)],
)
def test_zones_follow_table_iv_with_edges_in_the_nearer_zone(cm, zone):
    assert zone_of(cm, EDGES) == zone


def test_hunger_state():
    assert hunger_state(False) == 0
    assert hunger_state(True) == 1


def test_repetition_needs_a_full_window_within_tolerance():
    tracker = RepetitionTracker(window=5, tolerance=3.0)
    assert [tracker.push(v) for v in (100, 101, 102, 100)] == [0, 0, 0, 0]  # window not full
    assert tracker.push(103) == 1  # five readings spanning 3 counts
    assert tracker.push(110) == 0  # spread now 10
    tracker.reset()
    assert tracker.push(110) == 0


@pytest.mark.parametrize(
    ("now", "before", "sector", "expected"),
    [
        (90.0, 0.0, 2, 0),  # turned to face sector 2: it is now the bow
        (80.0, 0.0, 2, 0),  # 10 deg of heading error still reads the bow sector
        (0.0, 0.0, 2, 2),  # stood still
        (350.0, 10.0, 7, 7),  # 325 deg absolute seen from 350
        (180.0, 0.0, 0, 4),  # drove ahead, then turned round: the motion is now astern
    ],
)
def test_sector_toward_follows_the_absolute_heading(now, before, sector, expected):
    assert sector_toward(now, before, sector) == expected


def test_perceive_reads_ranks_zones_and_states():
    cfg = load_humaq_config(PAPER)
    sweep = Sweep(
        light=(10, 50, 20, 90, 0, 0, 70, 5),
        range_cm=(255, 120, 30, 60, 255, 255, 255, 210),
        heading_deg=0.0,
        time_s=1.0,
    )
    p = perceive(Observation(sweep, 8.0, battery_low=True, battery_critical=False), 1, cfg)
    assert p.ranks == (3, 6, 1)
    assert p.zones == (1, 4, 2)
    assert p.sector_zones == (4, 2, 0, 1, 4, 4, 4, 4)
    assert p.goal == goal_state(3, 6, 1, 1)
    assert p.obstacle == obstacle_state(1, 4, 2, 1)
    assert p.hunger == 1
