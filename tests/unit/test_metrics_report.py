"""The report's tables, CSVs, target checks and plots from hand-made run results."""

from __future__ import annotations

import csv
import dataclasses

import pytest

from mission.campaign import default_settings
from mission.metrics import summarize
from mission.report import build_report, check_learning_targets
from mission.runner import RunResult, read_results, write_results


def _run(method: str, trial: int, s: int, updates: int, reached: bool = True) -> RunResult:
    return RunResult(
        mission="indoor",
        method=method,
        trial=trial,
        set_index=s,
        sim_seed=100 + trial,
        policy_seed=200 + trial,
        reached_goal=reached,
        updates=updates,
        sim_time_s=5.0 * updates,
        contacts=0,
        end_reason="goal" if reached else "update_limit",
        final_distance_m=0.5,
        wall_s=0.1,
        run_dir=f"indoor/{method}/trial-{trial:03d}/set-{'ABC'[s]}",
        q_changes={"goal": (10 * (s + 1), 2), "obstacle": (3, s)},
        update_limit=200,
    )


# humaq: trial 0 = 60, 40, 30; trial 1 = 62, 42, 28 -> set means 61, 41, 29
HUMAQ = [[60, 40, 30], [62, 42, 28]]
FRESH = [[60, 61, 59], [62, 63, 61]]


def _results() -> list[RunResult]:
    out = []
    for method, table in (("humaq", HUMAQ), ("fresh", FRESH)):
        for t, seq in enumerate(table):
            out += [_run(method, t, s, u) for s, u in enumerate(seq)]
    return out


def test_summarize_means_intervals_and_convergence() -> None:
    cells = {c.method: c for c in summarize(_results())}
    h = cells["humaq"]
    assert [s.updates.mean for s in h.sets] == [61.0, 41.0, 29.0]
    # set A: 60, 62 -> s = sqrt(2), sem = 1, t(1) = 12.706
    assert h.sets[0].updates.half_width == pytest.approx(12.7062, abs=1e-3)
    assert h.sets[2].time_s.mean == 145.0
    assert h.sets[1].q_increased["goal"].mean == 20.0
    assert h.sets[2].q_decreased["obstacle"].mean == 2.0
    assert h.sets[2].q_total["obstacle"].mean == 5.0  # 3 increased + 2 decreased
    # of the mean sequence 61, 41, 29 with L = 29: (41-29)/(61-29) = 0.375, (29-29)/12 = 0, –
    assert h.speeds_of_mean == [pytest.approx(0.375), 0.0, None]
    # per trial: (40-30)/(60-30) = 1/3 and (42-28)/(62-28) = 14/34
    assert h.speeds_per_trial[0].mean == pytest.approx((1 / 3 + 14 / 34) / 2)


def test_learning_targets_verdicts() -> None:
    targets = {**default_settings()["targets"], "min_trials": 2}
    checks = check_learning_targets(summarize(_results()), targets)
    assert [c.met for c in checks] == [True, True]
    assert "C/A 0.48 [" in checks[0].detail
    not_enough = check_learning_targets(summarize(_results()), default_settings()["targets"])
    assert [c.met for c in not_enough] == [None, None]
    assert "only 2 trials" in not_enough[0].detail


def test_build_report_writes_tables_csvs_and_plots(tmp_path) -> None:
    # fresh trial 2 stops on a false goal after 20 updates in every set
    results = _results() + [_run("fresh", 2, s, 20, reached=False) for s in range(3)]
    report = build_report(tmp_path, results, default_settings(), plots=True)
    text = report.read_text()
    assert (
        "| Updates | 61.0 ± 12.7 (median 61.0) | 41.0 ± 12.7 (median 41.0) "
        "| 29.0 ± 12.7 (median 29.0) |"
    ) in text
    assert "Table XIII" in text and "0.38" in text
    assert "MISSED" not in text  # not judged with 2-3 trials: says so instead
    assert "NOT JUDGED" in text
    assert "indoor / fresh: only 67% of the last set's runs reached the goal" in text
    assert "counts at its update limit" in text
    with (tmp_path / "updates_time.csv").open() as f:
        rows = list(csv.DictReader(f))
    row = next(r for r in rows if r["method"] == "humaq" and r["set"] == "C")
    assert float(row["updates_mean"]) == 29.0 and row["trials"] == "2"
    fresh_c = next(r for r in rows if r["method"] == "fresh" and r["set"] == "C")
    # fresh trial 2 never reached the goal: counted at the limit (200), not at its updates
    assert float(fresh_c["updates_mean"]) == pytest.approx((59 + 61 + 200) / 3)
    assert fresh_c["censored_runs"] == "1" and fresh_c["update_limit"] == "200"
    assert float(fresh_c["updates_ci_low"]) >= 0.0
    assert float(fresh_c["updates_ci_high"]) <= 200.0
    for name in ("fig10_indoor.png", "fig11_indoor.png", "fig13_indoor.png"):
        png = tmp_path / "plots" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_throughput_is_each_runs_simulated_over_wall_time(tmp_path) -> None:
    results = _results()
    # no wall time on record: left out of the rates, not divided by
    results[0] = dataclasses.replace(results[0], wall_s=0.0)
    text = build_report(tmp_path, results, default_settings(), plots=False).read_text()
    section = text.split("## Throughput", 1)[1].split("## ", 1)[0]
    assert "target: 500 per worker" in section
    # humaq: 5 s per update over 0.1 wall s -> 50 x updates: 2000, 1500, 3100, 2100, 1400
    assert "| indoor | humaq | 6 | 1310 | 0.5 | 2000 | 1400 | 3100 |" in section
    assert "| indoor | fresh | 6 | 1830 | 0.6 | 3050 | 2950 | 3150 |" in section


def test_results_file_round_trip_and_damage(tmp_path) -> None:
    path = tmp_path / "results.jsonl"
    results = _results()
    write_results(path, results)
    back = read_results(path)
    assert sorted(back, key=repr) == sorted(results, key=repr)
    path.write_text(path.read_text() + '{"mission": "indoor"}\n')
    with pytest.raises(ValueError, match=r"results.jsonl:13: run result"):
        read_results(path)
