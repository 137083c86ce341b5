"""The in-process runner: simulator + companion over the in-memory MAVLink link.

Real parts only: the simulator, the companion's controller, link and record writer, the core
policy and every baseline, writing real run records under tmp_path.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from mission.campaign import default_settings
from mission.methods import METHODS, build_policy
from mission.runner import RunResult, run_once

SETTINGS = default_settings()
SHORT = {**SETTINGS["runner"], "companion": {"run": {"max_updates": 4}}}  # before the lamp


def _run(tmp: Path, name: str, method: str = "humaq", sim_seed: int = 1, policy_seed: int = 2,
         settings: dict | None = None) -> RunResult:  # fmt: skip
    policy = build_policy(method, SETTINGS["methods"][method], policy_seed)
    return run_once(
        mission="indoor",
        method=method,
        policy=policy,
        run_index=0,
        sim_seed=sim_seed,
        policy_seed=policy_seed,
        run_dir=tmp / name,
        settings=settings or SHORT,
    )


def _updates(result: RunResult) -> list[dict]:
    lines = (Path(result.run_dir) / "updates.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


def test_same_seed_same_run_bit_for_bit(tmp_path: Path) -> None:
    a = _run(tmp_path, "a")
    b = _run(tmp_path, "b")
    assert a.updates == 4 and a.end_reason == "update_limit"
    assert (Path(a.run_dir) / "updates.jsonl").read_bytes() == (
        Path(b.run_dir) / "updates.jsonl"
    ).read_bytes()
    assert (Path(a.run_dir) / "qtables_final.npz").exists()
    same = {"wall_s": 0.0, "run_dir": ""}
    assert replace(a, **same) == replace(b, **same)
    c = _run(tmp_path, "c", sim_seed=3)
    assert _updates(c) != _updates(a)


def test_record_holds_the_companion_run(tmp_path: Path) -> None:
    result = _run(tmp_path, "rec")
    run_dir = Path(result.run_dir)
    run_json = json.loads((run_dir / "run.json").read_text())
    assert run_json["summary"]["updates"] == result.updates
    assert run_json["seed"] == result.policy_seed
    assert (run_dir / "mavlink.tlog").stat().st_size > 1000
    assert result.sim_time_s > 0 and result.final_distance_m > 0


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_drives_a_short_mission(tmp_path: Path, method: str) -> None:
    result = _run(tmp_path, method, method=method)
    assert result.end_reason in {"update_limit", "goal"}, result
    updates = _updates(result)
    assert len(updates) == result.updates >= 1
    moved = [u for u in updates if u["decision"]["sector"] is not None]
    assert moved, "the method never drove"
    for u in moved:
        assert 0 <= u["decision"]["sector"] < 8 and 0 <= u["decision"]["speed_level"] <= 4


def test_low_battery_mission_exercises_hunger_and_case_one(tmp_path: Path) -> None:
    """On the part-used pack the battery goes low within a few updates: Case I updates are
    counted, the Hunger agent alone learns from them, and its (low, .) values are kept."""
    from mission.campaign import TrialSpec, run_trial

    spec = TrialSpec(
        mission="low_battery",
        method="humaq",
        trial=0,
        sets=2,
        campaign_seed=3,
        out_dir=str(tmp_path / "cell"),
        method_settings=SETTINGS["methods"]["humaq"],
        runner_settings=SETTINGS["runner"],
    )
    results = run_trial(spec)
    assert all(r.low_battery_updates >= 1 for r in results)
    assert all(len(r.hunger_low_q) == 2 for r in results)
    for r in results:
        low = [u for u in _updates(r) if u["battery_low"]]
        assert low and all(set(u["rewards"]) == {"hunger"} for u in low)  # Case I
    # with this seed, after set A's experience set B shuts down at its first low-battery decision
    assert results[1].end_reason == "hunger_shutdown" and results[1].low_battery_updates == 1
    assert results[1].hunger_low_q[1] > results[1].hunger_low_q[0]
