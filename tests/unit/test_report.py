"""The report's tables, CSVs, target checks, plots and --json object from hand-made run
results, written and read the way a campaign does."""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import math

import numpy as np
import pytest
from matplotlib.collections import LineCollection

from mission.campaign import default_settings
from mission.metrics import paired_comparisons, summarize
from mission.plots import TITLE_CHARS_PER_INCH, fig10_figure, fig13_figure, wrap_title
from mission.report import (
    build_report,
    check_learner_targets,
    check_learning_targets,
    method_label,
    report_cells,
    summary_json,
)
from mission.runner import RunResult, read_results, write_results
from tests.unit.runs import LIMIT, campaign, run_result


def _taught(method: str, trial: int, s: int, updates: int, reached: bool = True) -> RunResult:
    """Tables that change by known amounts: goal 10 x (set + 1) up, obstacle 3 up and s down."""
    return run_result(method, trial, s, updates, reached, sim_time_s=5.0 * updates, wall_s=0.1,
                      q_changes={"goal": (10 * (s + 1), 2), "obstacle": (3, s)})  # fmt: skip


# humaq: trial 0 = 60, 40, 30; trial 1 = 62, 42, 28 -> set means 61, 41, 29
HUMAQ = [[60, 40, 30], [62, 42, 28]]
FRESH = [[60, 61, 59], [62, 63, 61]]


def _results() -> list[RunResult]:
    out = []
    for method, table in (("humaq", HUMAQ), ("fresh", FRESH)):
        for t, seq in enumerate(table):
            out += [_taught(method, t, s, u) for s, u in enumerate(seq)]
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
    results = _results() + [_taught("fresh", 2, s, 20, reached=False) for s in range(3)]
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


def _settings(min_trials: int = 20) -> dict:
    s = copy.deepcopy(default_settings())
    s["targets"]["min_trials"] = min_trials
    return s


def test_one_set_report_has_no_ratio(tmp_path) -> None:
    results = campaign(trials=3, sets=1)
    text = build_report(tmp_path, results, _settings(), plots=False).read_text()
    assert "A/A" not in text and "1.00" not in text and "last/A [CI]" not in text
    assert "One set only: no last/first ratio (it needs ≥ 2 sets)." in text
    assert "one set only: needs ≥ 2 sets" in text  # the targets say why, not "ratio 1.00"
    with (tmp_path / "last_over_first.csv").open() as f:
        assert list(csv.DictReader(f)) == []
    with (tmp_path / "paired.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["set"] for r in rows} == {"A"}


def test_paired_section_and_csv(tmp_path) -> None:
    results = campaign(trials=6, sets=5)
    text = build_report(tmp_path, results, _settings(), plots=False).read_text()
    section = text.split("## Paired comparison", 1)[1].split("\n## ", 1)[0]
    assert "### indoor — set E" in section
    assert "| method | set E mean ± h (median) | reached (Wilson 95% CI) |" in section
    assert "humaq_paper (paper preset)" in section
    fresh_row = next(ln for ln in section.splitlines() if ln.startswith("| fresh |"))
    assert "-45.0 [-45.0, -45.0]" in fresh_row  # every seed: humaq 45 fewer than fresh
    assert "| 6 |" in fresh_row
    assert "p n/a (all differences are 0)" in section  # set A: the same runs
    assert "10000 resamples, numpy Generator seed 0" in section
    with (tmp_path / "paired.csv").open() as f:
        rows = list(csv.DictReader(f))
    e = next(r for r in rows if r["method"] == "fresh" and r["set"] == "E")
    assert (e["reference"], e["n_pairs"], float(e["diff_mean"])) == ("humaq", "6", -45.0)
    assert float(e["wilcoxon_p"]) == pytest.approx(2 / 2**6)
    with (tmp_path / "last_over_first.csv").open() as f:
        ratios = {r["method"]: r for r in csv.DictReader(f)}
    assert ratios["humaq"]["last_set"] == "E" and float(ratios["humaq"]["ratio_of_means"]) < 0.5
    assert method_label("humaq_paper") == "humaq_paper (paper preset)"
    order = [c.method for c in report_cells(results, _settings())]
    assert order[:2] == ["humaq", "humaq_paper"]


def test_learner_targets_met_and_missed_with_numbers() -> None:
    settings = _settings(min_trials=20)
    results = campaign(trials=20, sets=5) + campaign(trials=20, sets=5, mission="trap_slit",
                                                       trapped=True)  # fmt: skip
    cells = summarize(results)
    checks = check_learner_targets(cells, paired_comparisons(results), settings)
    by_name = {c.name: c for c in checks}
    indoor_photo = next(c for n, c in by_name.items() if n.startswith("indoor: phototaxis"))
    assert indoor_photo.met is False  # humaq ~17 > 1.5 x phototaxis's 10
    assert "limit 15.0" in indoor_photo.detail
    trap = next(c for n, c in by_name.items() if n.startswith("trap_slit: phototaxis trapped"))
    assert trap.met is True and "humaq − fresh -45.0" in trap.detail
    ratio = next(c for n, c in by_name.items() if n.startswith("indoor: humaq set E ≤ 0.5"))
    assert ratio.met is True and "E/A 0.2" in ratio.detail
    reached = [c for n, c in by_name.items() if "reached the goal in ≥ 90%" in n]
    assert len(reached) == 2 and all(c.met for c in reached)
    few = check_learner_targets(summarize(campaign(3, 5)), [], settings)
    assert all(c.met is None for c in few) and "only 3 trials" in few[0].detail
    battery = check_learner_targets(summarize(campaign(20, 5, mission="low_battery")), [], settings)
    assert battery[0].met is None and "target mission" in battery[0].detail  # reported, not judged


def test_figure_error_bars_stay_in_range_and_titles_fit() -> None:
    results = []
    for t in range(3):  # set A: 2, 3 or the limit (wide interval past 0 and past 200)
        results += [run_result("humaq", t, 0, (2, 3, 150)[t], reached=t < 2)]
        results += [run_result("humaq", t, 1, 4)]
    cells = summarize(results)
    assert cells[0].sets[0].updates.low < 0 and cells[0].sets[0].updates.high > LIMIT
    fig = fig10_figure(cells, "indoor")
    ax_u, _, ax_s = fig.axes
    for ax, (lo, hi) in ((ax_u, (0.0, LIMIT)), (ax_s, (0.0, 1.0))):
        segs = [
            s for c in ax.collections if isinstance(c, LineCollection) for s in c.get_segments()
        ]
        ys = np.concatenate([np.asarray(s)[:, 1] for s in segs])
        assert ys.min() >= lo and ys.max() <= hi
        assert ys.min() == pytest.approx(lo) or ax is ax_s  # the cut is drawn, not hidden
    assert [t.get_text() for t in ax_u.get_xticklabels()] == ["A", "B"]
    long = summarize(
        [run_result("humaq", 0, s, 9, mission="a_rather_long_mission_name") for s in (0, 1)]
    )
    fig13 = fig13_figure(long, "a_rather_long_mission_name")  # one narrow panel
    fig13.draw_without_rendering()
    title = next(t for t in fig13.texts if t.get_text() == fig13.get_suptitle())
    box = title.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= fig13.bbox.x1 and box.y1 <= fig13.bbox.y1
    assert "\n" in fig13.get_suptitle()
    assert [t.get_text() for t in fig13.axes[0].get_xticklabels()] == ["A", "B"]
    assert wrap_title("x " * 40, 2.0, TITLE_CHARS_PER_INCH).count("\n") >= 2


def test_hunger_section_shows_what_the_battery_met_and_hunger_learned(tmp_path) -> None:
    from dataclasses import replace

    runs = []
    for t in range(3):
        for s in range(2):
            r = run_result("humaq", t, s, 4, reached=False, mission="low_battery")
            runs.append(
                replace(
                    r,
                    end_reason="hunger_shutdown",
                    low_battery_updates=3 - 2 * s,  # set A drove on a while, set B did not
                    hunger_low_q=[-5.0 - s, 4.0 + s],
                )
            )
    runs += [run_result("humaq", t, s, 20) for t in range(3) for s in range(2)]  # indoor: no low
    text = build_report(tmp_path, runs, default_settings(), plots=False).read_text()
    section = text.split("## Hunger")[1].split("\n## ")[0]
    assert "low_battery" in section and "indoor" not in section
    rows = [
        line for line in section.splitlines() if line.startswith("| A") or line.startswith("| B")
    ]
    assert rows[0].split("|")[2:8] == [" 3/3 ", " 3.0 ", " 3 ", " 0 ", " -5.0 ", " +4.0 "]
    assert rows[1].split("|")[2:8] == [" 3/3 ", " 1.0 ", " 3 ", " 0 ", " -6.0 ", " +5.0 "]


def test_without_a_low_battery_the_report_says_hunger_never_acted(tmp_path) -> None:
    runs = [run_result("humaq", t, s, 20) for t in range(3) for s in range(2)]
    text = build_report(tmp_path, runs, default_settings(), plots=False).read_text()
    assert "never acted" in text.split("## Hunger")[1]


def test_summary_json_shape_for_two_methods() -> None:
    results = [r for r in campaign(trials=3, sets=2) if r.method in ("humaq", "fresh")]
    out = summary_json(results, default_settings(), [("indoor", "humaq"), ("indoor", "fresh")])
    assert set(out) == {"confidence", "reference", "report", "missions", "paired"}
    methods = out["missions"]["indoor"]["methods"]
    assert list(methods) == ["humaq", "fresh"]
    h = methods["humaq"]
    assert h["set_names"] == ["A", "B"] and h["sets"] == 2 and h["trials"] == 3
    assert len(h["updates_mean"]) == 2 and h["update_limit"] == LIMIT
    assert h["last_over_first"]["value"] == pytest.approx(
        h["updates_mean"][1] / h["updates_mean"][0]
    )
    assert [(p["method"], p["set"]) for p in out["paired"]] == [("fresh", "A"), ("fresh", "B")]
    assert out["paired"][0]["wilcoxon_p"] is None and out["paired"][0]["note"]
    json.dumps(out, allow_nan=False)  # valid JSON: no NaN anywhere
    assert not math.isnan(out["paired"][1]["diff_mean"])
