"""The paper's measures on hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.metrics import (
    Interval,
    convergence_speeds,
    intervals_apart,
    mean_interval,
    q_change,
)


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
