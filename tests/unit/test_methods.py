"""Every campaign method acts validly and learns, on synthetic sweeps (no simulator).

A toy world: the lamp's bearing drifts, each sweep's light peaks toward it, and one sector is
blocked (zone 0). Each policy must never drive into zone 0, keep speed within Rule II's cap,
change its tables when it learns, and survive a round trip of its state through the core's
Q-table storage with identical decisions afterwards.
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.humaq import qtables
from companion.humaq.types import Observation, Policy, Sweep
from mission.campaign import default_settings
from mission.methods import METHODS, build_policy, q_pairs

SETTINGS = default_settings()["methods"]
LEARNERS = ["humaq", "fresh", "sumq", "wlearning", "monolithic", "mc", "dp"]
# the core's joint-action arbiters (Q-decomposition, W-learning) have no Modifier: nothing in
# them stops a drive toward a sector in zone 0, so only they are exempt from that check
NO_RULE_ONE = {"sumq", "wlearning"}


def _observation(rng: np.random.Generator, step: int, blocked: int) -> Observation:
    bearing = (step * 0.7) % 8
    light = tuple(
        float(600 * np.exp(-(min(abs(k - bearing), 8 - abs(k - bearing)) ** 2)) + rng.normal(0, 3))
        for k in range(8)
    )
    ranges = tuple(30.0 if k == blocked else float(rng.uniform(60, 255)) for k in range(8))
    return Observation(
        sweep=Sweep(light=light, range_cm=ranges, heading_deg=(45.0 * step) % 360, time_s=step),
        battery_v=8.0,
        battery_low=False,
        battery_critical=False,
    )


def _drive(
    policy: Policy, runs: int, steps: int, seed: int = 7, rule_one: bool = True
) -> list[tuple]:
    rng = np.random.default_rng(seed)
    decisions = []
    for run in range(runs):
        policy.begin_run(run)
        blocked = run % 8
        obs = _observation(rng, 0, blocked)
        for step in range(1, steps + 1):
            decision = policy.decide(obs)
            zones_free = [k for k in range(8) if obs.sweep.range_cm[k] > 50]
            assert not decision.shutdown
            if decision.sector is not None:
                assert 0 <= decision.sector < 8
                assert 0 <= decision.speed_level <= 4
                if rule_one:
                    assert decision.sector in zones_free, "drove into zone 0"
            decisions.append((decision.sector, decision.speed_level))
            obs = _observation(rng, step, blocked)
            record = policy.learn(obs, reached_goal=step == steps)
            assert record.index == step
        policy.end_run()
    return decisions


@pytest.mark.parametrize("name", sorted(METHODS))
def test_method_acts_validly(name: str) -> None:
    policy = build_policy(name, SETTINGS[name], seed=3)
    assert isinstance(policy, Policy)
    decisions = _drive(policy, runs=2, steps=25, rule_one=name not in NO_RULE_ONE)
    assert any(sector is not None for sector, _ in decisions)


# the project options the indoor campaign measured (companion/humaq/defaults.toml), all on
OPTIONS = {
    "rewards": {"light_gain": "brightest", "speed_bonus": 50.0},
    "ranks": {"dark_margin_counts": 6.0},
    "arbiter": {"all_blocked": "clearest"},
}


@pytest.mark.parametrize("name", sorted(METHODS))
def test_method_acts_validly_with_the_project_options(name: str) -> None:
    humaq = {**OPTIONS, **SETTINGS[name].get("humaq", {})}
    settings = {**SETTINGS[name], "humaq": humaq} if name != "phototaxis" else SETTINGS[name]
    policy = build_policy(name, settings, seed=3)
    decisions = _drive(policy, runs=2, steps=25, rule_one=name not in NO_RULE_ONE)
    assert any(sector is not None for sector, _ in decisions)


@pytest.mark.parametrize("name", LEARNERS)
def test_learner_changes_its_tables(name: str) -> None:
    policy = build_policy(name, SETTINGS[name], seed=3)
    _drive(policy, runs=2, steps=25, rule_one=name not in NO_RULE_ONE)
    pairs = q_pairs(policy)
    assert pairs, f"{name} exposes no tables"
    changed = sum(int(np.count_nonzero(now != before)) for before, now in pairs.values())
    assert changed > 0


def test_phototaxis_drives_to_brightest_unblocked_sector() -> None:
    policy = build_policy("phototaxis", SETTINGS["phototaxis"], seed=0)
    policy.begin_run(0)
    light = (100.0, 900.0, 800.0, 0.0, 0.0, 0.0, 0.0, 50.0)
    ranges = (255.0, 40.0, 120.0, 255.0, 255.0, 255.0, 255.0, 255.0)  # brightest is blocked
    obs = Observation(Sweep(light, ranges, 0.0, 0.0), 8.0, False, False)
    decision = policy.decide(obs)
    # sector 2: next brightest and not in zone 0; zone 2 caps speed at 2 (configured level 2)
    assert (decision.sector, decision.speed_level) == (2, 2)


def test_same_seed_same_decisions_and_different_seed_differs() -> None:
    a = _drive(build_policy("humaq", SETTINGS["humaq"], seed=11), runs=2, steps=20)
    b = _drive(build_policy("humaq", SETTINGS["humaq"], seed=11), runs=2, steps=20)
    c = _drive(build_policy("humaq", SETTINGS["humaq"], seed=12), runs=2, steps=20)
    assert a == b
    assert a != c


@pytest.mark.parametrize("name", [*LEARNERS, "phototaxis"])
def test_state_survives_storage_round_trip(name: str, tmp_path) -> None:
    original = build_policy(name, SETTINGS[name], seed=5)
    check = name not in NO_RULE_ONE
    _drive(original, runs=2, steps=20, rule_one=check)
    path = tmp_path / "q.npz"
    qtables.save_state(path, original.state_dict())
    state, _ = qtables.load_state(path)
    restored = build_policy(name, SETTINGS[name], seed=99)  # different seed: state must win
    restored.load_state_dict(state)
    if hasattr(original, "rng"):
        restored.rng.bit_generator.state = original.rng.bit_generator.state
    after_original = _drive(original, runs=1, steps=15, seed=1, rule_one=check)
    assert after_original == _drive(restored, runs=1, steps=15, seed=1, rule_one=check)


def test_dp_solves_its_model_and_mc_averages_returns() -> None:
    dp = build_policy("dp", SETTINGS["dp"], seed=2)
    _drive(dp, runs=1, steps=30)
    assert dp.counts and 1 <= dp.last_sweeps <= SETTINGS["dp"]["max_sweeps"]
    mc = build_policy("mc", SETTINGS["mc"], seed=2)
    _drive(mc, runs=1, steps=30)
    visited = mc.returns_n > 0
    assert visited.any()
    np.testing.assert_allclose(mc.q[visited], mc.returns_sum[visited] / mc.returns_n[visited])


def test_bad_method_settings_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown method 'nope'"):
        build_policy("nope", {}, 0)
    with pytest.raises(ValueError, match=r"\[methods.mc\].*missing \['speed_level'"):
        build_policy("mc", {"gamma": 0.9}, 0)
    with pytest.raises(ValueError, match=r"\[methods.mc\].*unknown \['epsilon'"):
        build_policy("mc", {"gamma": 0.9, "speed_level": 2, "epsilon": 0.1}, 0)
    with pytest.raises(ValueError, match=r"phototaxis speed_level: expected 0\.\.4, got 9"):
        build_policy("phototaxis", {"speed_level": 9}, 0)
