"""Hand-made run results for the metrics and report tests, as a campaign writes them."""

from __future__ import annotations

from typing import Any

import numpy as np

from mission.runner import RunResult

LIMIT = 200  # every run's update limit


def run_result(method: str, trial: int, s: int, updates: int, reached: bool = True,
               **fields: Any) -> RunResult:  # fmt: skip
    """A run of `method`, trial, set `s`; the simulator seed depends on (trial, set) only, as
    in a campaign. `fields` override the rest (mission, sim_seed, q_changes, wall_s...)."""
    base = {
        "mission": "indoor",
        "sim_seed": 5000 + 10 * trial + s,
        "policy_seed": 9,
        "sim_time_s": 3.0 * updates,
        "contacts": 0,
        "end_reason": "goal" if reached else "update_limit",
        "final_distance_m": 0.4,
        "wall_s": 0.05,
        "run_dir": "",
        "q_changes": {"goal": (s + 1, 1)},
        "update_limit": LIMIT,
    }
    return RunResult(method=method, trial=trial, set_index=s, reached_goal=reached,
                     updates=updates, **{**base, **fields})  # fmt: skip


def campaign(trials: int, sets: int, mission: str = "indoor", trapped: bool = False) -> list:
    """humaq learns (60 -> 15), fresh does not (60), humaq_paper halfway, phototaxis 10
    updates, or (trapped) never reaches the goal."""
    rng = np.random.default_rng(1)
    out = []
    for t in range(trials):
        noise = int(rng.integers(0, 6))
        for s in range(sets):
            h = 60 - (45 * s) // max(1, sets - 1) + noise
            out += [
                run_result("humaq", t, s, h, mission=mission),
                run_result("fresh", t, s, 60 + noise if s else h, mission=mission),
                run_result("humaq_paper", t, s, (h + 60 + noise) // 2, mission=mission),
                run_result("phototaxis", t, s, 30 if trapped else 10, not trapped, mission=mission),
            ]
    return out
