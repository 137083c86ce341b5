"""The paper's measures on hand-computed numbers, and the paired statistics, censoring and
Wilson intervals on hand-made run results, checked against scipy called directly (the report
must say what scipy says, in the right pairing order)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy import stats

from mission.metrics import (
    Interval,
    convergence_speeds,
    effective_updates,
    intervals_apart,
    last_over_first,
    mean_interval,
    paired_comparisons,
    paired_difference,
    q_change,
    summarize,
    wilcoxon_p,
    wilson_interval,
)
from mission.runner import read_results
from tests.unit.runs import LIMIT, run_result


def test_mean_interval_hand_computed() -> None:
    # 2, 4, 6, 8: mean 5, s = sqrt(20/3) = 2.5820, sem = 1.2910, t(3) = 3.1824 -> 4.1085
    iv = mean_interval([2, 4, 6, 8])
    assert iv.mean == 5.0
    assert iv.n == 4
    assert iv.half_width == pytest.approx(3.18245 * math.sqrt(20 / 3) / 2, rel=1e-5)
    assert iv.format(1) == "5.0 ± 4.1"


def test_mean_interval_degenerate_cases() -> None:
    assert mean_interval([]).format() == "–"
    one = mean_interval([7.0])
    assert one.mean == 7.0 and math.isnan(one.half_width)
    assert one.format(0) == "7"
    assert mean_interval([3, 3, 3]).half_width == 0.0


def test_intervals_apart() -> None:
    assert intervals_apart(Interval(10, 1, 5), Interval(13, 1, 5))
    assert not intervals_apart(Interval(10, 2, 5), Interval(13, 1.5, 5))
    assert not intervals_apart(Interval(10, math.nan, 1), Interval(20, 1, 5))


def test_convergence_speed_reproduces_paper_table_xiii() -> None:
    # the paper's first outdoor trial (plain grassland): 69, 60, 39, 45, 39 -> 0.7, 0, –, 0, –
    assert convergence_speeds([69, 60, 39, 45, 39]) == [pytest.approx(0.7), 0.0, None, 0.0, None]
    # a monotone sequence reaching L before the end: defined, defined, 0, then undefined
    speeds = convergence_speeds([110, 70, 49, 28, 28])
    assert speeds[:3] == [pytest.approx(42 / 82), pytest.approx(21 / 42), 0.0]
    assert speeds[3:] == [None, None]
    assert convergence_speeds([]) == []


def test_q_change_counts_rises_and_falls() -> None:
    initial = np.array([[0.0, 1.0], [2.0, 3.0]])
    final = np.array([[0.5, 1.0], [1.0, 3.0 + 1e-12]])
    assert q_change(initial, final) == (2, 1)
    assert q_change(initial, final, tolerance=1e-9) == (1, 1)


def test_q_change_rejects_mismatched_tables() -> None:
    with pytest.raises(ValueError, match=r"initial \(2,\), final \(3,\)"):
        q_change(np.zeros(2), np.zeros(3))


def test_unreached_runs_count_at_the_update_limit() -> None:
    assert effective_updates(run_result("humaq", 0, 0, 37)) == 37
    # stopped on a false goal after 12 updates: counts at the limit, not at 12
    assert effective_updates(run_result("humaq", 0, 0, 12, reached=False)) == LIMIT
    # limit unknown (0): the run's own length is all there is
    unknown = dataclasses.replace(run_result("humaq", 0, 0, 12, reached=False), update_limit=0)
    assert effective_updates(unknown) == 12


def test_summarize_censors_and_gives_median_and_wilson() -> None:
    runs = [run_result("humaq", t, 0, u) for t, u in enumerate((10, 20, 30))]
    runs.append(run_result("humaq", 3, 0, 12, reached=False))  # a false goal after 12 updates
    (cell,) = summarize(runs)
    s = cell.sets[0]
    assert s.updates.mean == pytest.approx((10 + 20 + 30 + LIMIT) / 4)
    assert s.median_updates == 25.0
    assert (s.reached, s.runs, s.censored) == (3, 4, 1)
    ci = stats.binomtest(3, 4).proportion_ci(0.95, method="wilson")
    assert s.success_ci == pytest.approx((ci.low, ci.high))
    assert cell.update_limit == LIMIT
    assert cell.last_over_first is None  # one set: no ratio against itself


def test_wilson_interval_edges() -> None:
    lo, hi = wilson_interval(0, 5)
    assert lo == 0.0 and 0.0 < hi < 1.0
    lo, hi = wilson_interval(5, 5)
    assert 0.0 < lo < 1.0 and hi == 1.0


def test_paired_difference_is_reference_minus_method_by_trial() -> None:
    h = [6, 9, 11, 4, 30, 8, 15]
    f = [20, 18, 9, 25, 40, 22, 35]
    ref = [run_result("humaq", t, 1, u) for t, u in enumerate(h)]
    # the other method's runs in reverse order: pairing goes by trial, not by position
    other = [run_result("fresh", t, 1, u) for t, u in reversed(list(enumerate(f)))]
    d = paired_difference(ref, other, 1)
    diffs = np.array(h, float) - np.array(f, float)
    assert d.differences == tuple(diffs)
    assert (d.reference, d.method, d.n, d.dropped) == ("humaq", "fresh", 7, 0)
    assert d.mean == pytest.approx(diffs.mean()) and d.mean < 0
    lo, hi = stats.t.interval(0.95, 6, loc=diffs.mean(), scale=stats.sem(diffs))
    assert (d.low, d.high) == (pytest.approx(lo), pytest.approx(hi))
    assert d.wilcoxon_p == pytest.approx(stats.wilcoxon(diffs).pvalue)
    assert d.wilcoxon_p == pytest.approx(2 * 2 / 2**7)  # 6 of 7 negative, rank 1 positive
    assert d.note == ""


def test_paired_difference_counts_the_censored_value_and_drops_other_seeds() -> None:
    ref = [
        run_result("humaq", 0, 0, 10),
        run_result("humaq", 1, 0, 12, reached=False),
        run_result("humaq", 2, 0, 5),
    ]
    other = [
        run_result("fresh", 0, 0, 30),
        run_result("fresh", 1, 0, 50),
        run_result("fresh", 2, 0, 9, sim_seed=1),
    ]
    d = paired_difference(ref, other, 0)
    assert d.differences == (-20.0, LIMIT - 50.0)  # trial 1 at the limit, trial 2 not paired
    assert d.dropped == 1


def test_wilcoxon_says_why_when_there_is_no_p() -> None:
    assert wilcoxon_p([0.0, 0.0, 0.0]) == (None, "all differences are 0")
    p, note = wilcoxon_p([3.0])
    assert p is None and "too few" in note
    p, note = wilcoxon_p([1.0, 2.0, 0.0])
    assert p == pytest.approx(stats.wilcoxon([1.0, 2.0, 0.0]).pvalue)
    assert "2 non-zero pairs" in note and "0.5" in note


def test_paired_comparisons_cover_every_set_and_method_against_humaq() -> None:
    runs = []
    for t in range(4):
        for s in range(2):
            runs += [run_result("humaq", t, s, 40 - 10 * s + t), run_result("fresh", t, s, 40 + t)]
            runs += [run_result("humaq_paper", t, s, 45 - 5 * s + t)]
    out = paired_comparisons(runs, "humaq")
    keys = [(d.method, d.set_index) for d in out]
    assert keys == [("fresh", 0), ("fresh", 1), ("humaq_paper", 0), ("humaq_paper", 1)]
    by = {(d.method, d.set_index): d for d in out}
    assert by[("fresh", 0)].wilcoxon_p is None  # set A: the same runs
    assert by[("fresh", 1)].mean == -10.0
    assert by[("humaq_paper", 1)].mean == -10.0 and by[("humaq_paper", 0)].mean == -5.0


def test_last_over_first_bootstrap_is_paired_and_reproducible() -> None:
    first = [10.0, 20.0, 30.0, 40.0, 80.0]
    last = [5.0, 10.0, 15.0, 20.0, 40.0]
    r = last_over_first(first, last, 0.95, 2000, seed=3)
    # every trial halves: a paired resample always gives 0.5; an unpaired one would not
    assert (r.value, r.low, r.high, r.n) == (0.5, pytest.approx(0.5), pytest.approx(0.5), 5)
    noisy = last_over_first(first, [9.0, 4.0, 25.0, 12.0, 60.0], 0.95, 2000, seed=3)
    again = last_over_first(first, [9.0, 4.0, 25.0, 12.0, 60.0], 0.95, 2000, seed=3)
    assert noisy == again  # seeded: the same report every time
    assert noisy.low < noisy.value < noisy.high
    assert noisy.value == pytest.approx(110 / 180)
    assert math.isnan(last_over_first([0.0, 0.0], [1.0, 2.0]).value)
    one = last_over_first([10.0], [5.0])
    assert one.value == 0.5 and math.isnan(one.low) and "one trial" in one.format()


def test_interval_clipped_to_the_possible_range() -> None:
    assert Interval(10.0, 25.0, 3).clipped(0.0, 200.0) == (0.0, 35.0)
    assert Interval(190.0, 25.0, 3).clipped(0.0, 200.0) == (165.0, 200.0)
    assert Interval(7.0, math.nan, 1).clipped(0.0, 200.0) == (7.0, 7.0)


def test_old_results_without_update_limit_count_as_unknown(tmp_path) -> None:
    old = run_result("humaq", 0, 0, 12, reached=False).to_json()
    del old["update_limit"]  # written before runs kept their limit
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(old) + "\n")
    (run,) = read_results(path)
    assert run.update_limit == 0 and effective_updates(run) == 12
