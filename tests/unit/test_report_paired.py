"""The report's paired comparison, learner targets, one-set reports, figure bounds and the
--json shape, on hand-made run results written and read the way a campaign does."""

from __future__ import annotations

import copy
import csv

import numpy as np
import pytest
from matplotlib.collections import LineCollection

from mission.campaign import default_settings
from mission.metrics import paired_comparisons, summarize
from mission.plots import TITLE_CHARS_PER_INCH, fig10_figure, fig13_figure, wrap_title
from mission.report import build_report, check_learner_targets, method_label, report_cells
from mission.runner import RunResult

LIMIT = 200


def _run(method: str, trial: int, s: int, updates: int, reached: bool = True,
         mission: str = "indoor") -> RunResult:  # fmt: skip
    return RunResult(
        mission=mission,
        method=method,
        trial=trial,
        set_index=s,
        sim_seed=5000 + 10 * trial + s,  # the same for every method, as in a campaign
        policy_seed=9,
        reached_goal=reached,
        updates=updates,
        sim_time_s=3.0 * updates,
        contacts=0,
        end_reason="goal" if reached else "update_limit",
        final_distance_m=0.4,
        wall_s=0.05,
        run_dir="",
        q_changes={"goal": (s + 1, 1)},
        update_limit=LIMIT,
    )


def _campaign(trials: int, sets: int, mission: str = "indoor", trapped: bool = False) -> list:
    """humaq learns (60 -> 15), fresh does not (60), humaq_paper halfway, phototaxis 10
    updates, or (trapped) never reaches the goal."""
    rng = np.random.default_rng(1)
    out = []
    for t in range(trials):
        noise = int(rng.integers(0, 6))
        for s in range(sets):
            h = 60 - (45 * s) // max(1, sets - 1) + noise
            out += [_run("humaq", t, s, h, mission=mission)]
            out += [_run("fresh", t, s, 60 + noise if s else h, mission=mission)]
            out += [_run("humaq_paper", t, s, (h + 60 + noise) // 2, mission=mission)]
            out += [_run("phototaxis", t, s, 30 if trapped else 10, reached=not trapped,
                         mission=mission)]  # fmt: skip
    return out


def _settings(min_trials: int = 20) -> dict:
    s = copy.deepcopy(default_settings())
    s["targets"]["min_trials"] = min_trials
    return s


def test_one_set_report_has_no_ratio(tmp_path) -> None:
    results = _campaign(trials=3, sets=1)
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
    results = _campaign(trials=6, sets=5)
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
    results = _campaign(trials=20, sets=5) + _campaign(trials=20, sets=5, mission="trap_slit",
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
    few = check_learner_targets(summarize(_campaign(3, 5)), [], settings)
    assert all(c.met is None for c in few) and "only 3 trials" in few[0].detail
    battery = check_learner_targets(
        summarize(_campaign(20, 5, mission="low_battery")), [], settings
    )
    assert battery[0].met is None and "target mission" in battery[0].detail  # reported, not judged


def test_figure_error_bars_stay_in_range_and_titles_fit() -> None:
    results = []
    for t in range(3):  # set A: 2, 3 or the limit (wide interval past 0 and past 200)
        results += [_run("humaq", t, 0, (2, 3, 150)[t], reached=t < 2)]
        results += [_run("humaq", t, 1, 4)]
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
    long = summarize([_run("humaq", 0, s, 9, mission="a_rather_long_mission_name") for s in (0, 1)])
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
            r = _run("humaq", t, s, 4, reached=False, mission="low_battery")
            runs.append(
                replace(
                    r,
                    end_reason="hunger_shutdown",
                    low_battery_updates=3 - 2 * s,  # set A drove on a while, set B did not
                    hunger_low_q=[-5.0 - s, 4.0 + s],
                )
            )
    runs += [_run("humaq", t, s, 20) for t in range(3) for s in range(2)]  # indoor: no low
    text = build_report(tmp_path, runs, default_settings(), plots=False).read_text()
    section = text.split("## Hunger")[1].split("\n## ")[0]
    assert "low_battery" in section and "indoor" not in section
    rows = [
        line for line in section.splitlines() if line.startswith("| A") or line.startswith("| B")
    ]
    assert rows[0].split("|")[2:8] == [" 3/3 ", " 3.0 ", " 3 ", " 0 ", " -5.0 ", " +4.0 "]
    assert rows[1].split("|")[2:8] == [" 3/3 ", " 1.0 ", " 3 ", " 0 ", " -6.0 ", " +5.0 "]


def test_without_a_low_battery_the_report_says_hunger_never_acted(tmp_path) -> None:
    runs = [_run("humaq", t, s, 20) for t in range(3) for s in range(2)]
    text = build_report(tmp_path, runs, default_settings(), plots=False).read_text()
    assert "never acted" in text.split("## Hunger")[1]
