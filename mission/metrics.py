"""The paper's measures, computed from campaign results, with their spread.

The paper ran every set once and printed bare numbers; a campaign runs N seeded trials, so each
measure here comes with a two-sided Student-t confidence interval. scipy is not a dependency, so
the t quantile is computed from the exact closed form of Student's t CDF for integer degrees of
freedom (Abramowitz & Stegun 26.7.3/26.7.4), inverted by bisection: exact to the bisection
tolerance, with no series truncation or table lookup.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mission.runner import RunResult

_BISECTION_STEPS = 200  # halves the bracket 200 times: far below float resolution


def _t_central_probability(t: float, df: int) -> float:
    """P(|T| < t) for Student's t with `df` integer degrees of freedom (A&S 26.7.3/4)."""
    theta = math.atan(t / math.sqrt(df))
    c2 = math.cos(theta) ** 2
    if df % 2 == 1:
        if df == 1:
            return 2.0 * theta / math.pi
        term, total = 1.0, 1.0
        for k in range(1, (df - 3) // 2 + 1):  # 2·4…(2k) / 3·5…(2k+1) · cos^(2k)
            term *= c2 * (2 * k) / (2 * k + 1)
            total += term
        return 2.0 / math.pi * (theta + math.sin(theta) * math.cos(theta) * total)
    term, total = 1.0, 1.0
    for k in range(1, (df - 2) // 2 + 1):  # 1·3…(2k−1) / 2·4…(2k) · cos^(2k)
        term *= c2 * (2 * k - 1) / (2 * k)
        total += term
    return math.sin(theta) * total


def t_quantile_two_sided(confidence: float, df: int) -> float:
    """The t with P(|T| < t) = confidence: the half-width multiplier of a t-interval."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if df < 1 or int(df) != df:
        raise ValueError(f"degrees of freedom must be a positive integer, got {df!r}")
    lo, hi = 0.0, 1.0
    while _t_central_probability(hi, int(df)) < confidence:
        hi *= 2.0
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if _t_central_probability(mid, int(df)) < confidence:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Interval:
    """A sample mean with the half-width of its t-interval (NaN when n < 2: undefined)."""

    mean: float
    half_width: float
    n: int

    @property
    def low(self) -> float:
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        return self.mean + self.half_width

    def format(self, digits: int = 1) -> str:
        """'m ± h' for tables; '–' when there is no data, the bare mean when n = 1."""
        if self.n == 0 or math.isnan(self.mean):
            return "–"
        if math.isnan(self.half_width):
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.half_width:.{digits}f}"


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> Interval:
    """Mean ± the two-sided t-interval half-width (sample standard deviation, n − 1 dof)."""
    data = np.asarray(values, dtype=float)
    if data.ndim != 1:
        raise ValueError(f"expected a 1-D sequence of numbers, got shape {data.shape}")
    n = int(data.size)
    if n == 0:
        return Interval(math.nan, math.nan, 0)
    mean = float(data.mean())
    if n == 1:
        return Interval(mean, math.nan, 1)
    sem = float(data.std(ddof=1)) / math.sqrt(n)
    return Interval(mean, t_quantile_two_sided(confidence, n - 1) * sem, n)


def intervals_apart(a: Interval, b: Interval) -> bool:
    """True when the two intervals do not overlap (the report's 'clearly different')."""
    if any(math.isnan(v) for v in (a.low, a.high, b.low, b.high)):
        return False
    return a.high < b.low or b.high < a.low


def convergence_speeds(sequence: Sequence[float]) -> list[float | None]:
    """Table XIII: μ_k = |a_{k+1} − L| / |a_k − L| with L = min(sequence); None = undefined.

    The paper's plain-grassland trial (69, 60, 39, 45, 39) gives 0.7, 0, –, 0, – : the last
    set has no successor and a set already at L has a zero denominator.
    """
    values = [float(v) for v in sequence]
    if not values:
        return []
    limit = min(values)
    speeds: list[float | None] = []
    for k, a_k in enumerate(values):
        if k + 1 >= len(values) or a_k == limit:
            speeds.append(None)
        else:
            speeds.append(abs(values[k + 1] - limit) / abs(a_k - limit))
    return speeds


@dataclass(frozen=True)
class QChange:
    """Tables VIII/IX/XI/XII: how many Q entries rose / fell relative to the initial table."""

    increased: int
    decreased: int

    @property
    def total(self) -> int:
        return self.increased + self.decreased


def q_change(initial: np.ndarray, final: np.ndarray, tolerance: float = 0.0) -> QChange:
    """Count entries of `final` above / below `initial` by more than `tolerance`."""
    a = np.asarray(initial, dtype=float)
    b = np.asarray(final, dtype=float)
    if a.shape != b.shape:
        raise ValueError(
            f"Q-tables differ in shape: initial {a.shape}, final {b.shape} (same agent expected)"
        )
    delta = b - a
    return QChange(
        int(np.count_nonzero(delta > tolerance)), int(np.count_nonzero(delta < -tolerance))
    )


def success_rate(flags: Sequence[bool]) -> float:
    """Fraction of runs that reached the goal (NaN for no runs)."""
    return float(np.mean(np.asarray(flags, dtype=bool))) if len(flags) else math.nan


# --- aggregation of campaign runs into the paper's per-set measures -------------------

SET_NAMES = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"


def set_name(index: int) -> str:
    """Set 0 -> 'A' as in the paper (beyond Z: 'S27')."""
    return SET_NAMES[index] if index < len(SET_NAMES) else f"S{index + 1}"


@dataclass(frozen=True)
class SetStats:
    """One mission × method × set over all trials."""

    updates: Interval
    time_s: Interval
    success: float
    contacts: Interval
    q_increased: dict[str, Interval]
    q_decreased: dict[str, Interval]
    q_total: dict[str, Interval]  # the paper's "Total Change": increased + decreased


@dataclass(frozen=True)
class Cell:
    """All sets of one mission × method."""

    mission: str
    method: str
    trials: int
    sets: list[SetStats]
    speeds_of_mean: list[float | None]  # Table XIII on the mean updates per set
    speeds_per_trial: list[Interval]  # Table XIII per trial, averaged where defined


def _group(results: Iterable[RunResult]) -> dict[tuple[str, str], list[RunResult]]:
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.mission, r.method), []).append(r)
    return groups


def summarize(results: Sequence[RunResult], confidence: float = 0.95) -> list[Cell]:
    """Aggregate runs into per-set statistics for every mission × method present."""
    cells = []
    for (mission, method), runs in _group(results).items():
        n_sets = 1 + max(r.set_index for r in runs)
        trials = sorted({r.trial for r in runs})
        by_set = [[r for r in runs if r.set_index == s] for s in range(n_sets)]
        agents = sorted({a for r in runs for a in r.q_changes})
        sets = []
        for rs in by_set:
            sets.append(
                SetStats(
                    updates=mean_interval([r.updates for r in rs], confidence),
                    time_s=mean_interval([r.sim_time_s for r in rs], confidence),
                    success=success_rate([r.reached_goal for r in rs]),
                    contacts=mean_interval([r.contacts for r in rs], confidence),
                    q_increased={
                        a: mean_interval(
                            [r.q_changes[a][0] for r in rs if a in r.q_changes], confidence
                        )
                        for a in agents
                    },
                    q_decreased={
                        a: mean_interval(
                            [r.q_changes[a][1] for r in rs if a in r.q_changes], confidence
                        )
                        for a in agents
                    },
                    q_total={
                        a: mean_interval(
                            [sum(r.q_changes[a]) for r in rs if a in r.q_changes], confidence
                        )
                        for a in agents
                    },
                )
            )
        per_trial: list[list[float]] = [[] for _ in range(n_sets)]
        for t in trials:
            seq = sorted((r for r in runs if r.trial == t), key=lambda r: r.set_index)
            if len(seq) != n_sets:
                continue
            for k, mu in enumerate(convergence_speeds([r.updates for r in seq])):
                if mu is not None:
                    per_trial[k].append(mu)
        cells.append(
            Cell(
                mission=mission,
                method=method,
                trials=len(trials),
                sets=sets,
                speeds_of_mean=convergence_speeds([s.updates.mean for s in sets]),
                speeds_per_trial=[mean_interval(v, confidence) for v in per_trial],
            )
        )
    return cells
