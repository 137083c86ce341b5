"""The paper's measures from campaign results, each with its spread.

The paper ran every set once; a campaign runs N seeded trials, so means come with Student-t
intervals and success rates with Wilson intervals. Every method meets the same worlds (trial t,
set s have the same seeds for every method), so methods are compared paired by seed: the
per-seed difference with a Wilcoxon signed-rank p, and the last/first ratio of means with a
paired bootstrap interval.

Censoring: a run that did not reach the goal by ground truth counts at its update limit
(`effective_updates`), whatever stopped it, so means are lower bounds of the true cost and
medians stand beside them.
"""

from __future__ import annotations

import math
import string
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats

if TYPE_CHECKING:
    from mission.runner import RunResult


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

    def clipped(self, lowest: float, highest: float) -> tuple[float, float]:
        """(low, high) cut to what the data can be: a t-interval is symmetric and can pass
        0 updates or the update limit."""
        if math.isnan(self.half_width):
            return (self.mean, self.mean)
        return (max(lowest, self.low), min(highest, self.high))

    def format(self, digits: int = 1) -> str:
        """'m ± h'; '–' without data, the bare mean when n = 1."""
        if self.n == 0 or math.isnan(self.mean):
            return "–"
        if math.isnan(self.half_width):
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.half_width:.{digits}f}"


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> Interval:
    """Mean ± the two-sided t-interval half-width (sample standard deviation, n − 1 dof)."""
    data = np.asarray(values, dtype=float)
    n = data.size
    if n < 2:
        return Interval(float(data.mean()) if n else math.nan, math.nan, n)
    sem = float(data.std(ddof=1)) / math.sqrt(n)
    return Interval(float(data.mean()), float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sem, n)


def intervals_apart(a: Interval, b: Interval) -> bool:
    """True when the two intervals do not overlap (NaN ends never do)."""
    return a.high < b.low or b.high < a.low


def convergence_speeds(sequence: Sequence[float]) -> list[float | None]:
    """Table XIII: μ_k = |a_{k+1} − L| / |a_k − L| with L = min(sequence); None = undefined.

    The paper's plain-grassland trial (69, 60, 39, 45, 39) gives 0.7, 0, –, 0, – : the last
    set has no successor and a set already at L has a zero denominator.
    """
    a = [float(v) for v in sequence]
    low = min(a, default=0.0)
    return [
        None if k + 1 == len(a) or a[k] == low else abs(a[k + 1] - low) / abs(a[k] - low)
        for k in range(len(a))
    ]


def q_change(initial: np.ndarray, final: np.ndarray, tolerance: float = 0.0) -> tuple[int, int]:
    """(entries of `final` above, below `initial` by more than `tolerance`): Tables VIII-XII."""
    a, b = np.asarray(initial, dtype=float), np.asarray(final, dtype=float)
    if a.shape != b.shape:
        raise ValueError(
            f"Q-tables differ in shape: initial {a.shape}, final {b.shape} (same agent expected)"
        )
    return int(np.count_nonzero(b - a > tolerance)), int(np.count_nonzero(b - a < -tolerance))


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate: sensible at 0 % and 100 %, where the normal
    approximation collapses to zero width."""
    ci = stats.binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return (max(0.0, float(ci.low)), min(1.0, float(ci.high)))


def effective_updates(run: RunResult) -> int:
    """A run's own updates if it reached the goal (ground truth), else its update limit, so a
    run stopped early on a false goal or by the clock does not look cheap. A run whose limit
    is unknown (0) counts with its own updates."""
    return run.updates if run.reached_goal else max(run.updates, run.update_limit)


def set_name(index: int) -> str:
    """Set 0 -> 'A' as in the paper (beyond Z: 'S27')."""
    return string.ascii_uppercase[index] if index < 26 else f"S{index + 1}"


def by_cell(results: Iterable[RunResult]) -> dict[tuple[str, str], list[RunResult]]:
    """(mission, method) -> its runs, in the order met."""
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.mission, r.method), []).append(r)
    return groups


@dataclass(frozen=True)
class SetStats:
    """One mission × method × set over all trials; updates are effective (censored)."""

    updates: Interval
    median_updates: float  # beside the mean: censored runs pull the mean, less the median
    time_s: Interval
    contacts: Interval
    runs: int
    reached: int
    success_ci: tuple[float, float]  # Wilson
    q_increased: dict[str, Interval]
    q_decreased: dict[str, Interval]
    q_total: dict[str, Interval]  # the paper's "Total Change": increased + decreased

    @property
    def success(self) -> float:
        return self.reached / self.runs

    @property
    def censored(self) -> int:
        """Runs that did not reach the goal, counted at the update limit."""
        return self.runs - self.reached

    def format_updates(self, digits: int = 1) -> str:
        return f"{self.updates.format(digits)} (median {self.median_updates:.{digits}f})"

    def format_reached(self) -> str:
        """'k/n = p% [lo–hi%]' with the Wilson interval."""
        lo, hi = self.success_ci
        return (
            f"{self.reached}/{self.runs} = {100 * self.success:.0f}% "
            f"[{100 * lo:.0f}–{100 * hi:.0f}%]"
        )


@dataclass(frozen=True)
class Ratio:
    """Last-set / first-set ratio of mean updates with its paired bootstrap interval."""

    value: float
    low: float
    high: float
    n: int  # trials with both sets
    note: str = ""  # why the interval (or the ratio) is not available

    def format(self, digits: int = 2) -> str:
        if math.isnan(self.value):
            return f"n/a ({self.note})"
        if math.isnan(self.low):
            return f"{self.value:.{digits}f} (no interval: {self.note})"
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


@dataclass(frozen=True)
class Cell:
    """All sets of one mission × method."""

    mission: str
    method: str
    trials: int
    sets: list[SetStats]
    speeds_of_mean: list[float | None]  # Table XIII on the mean updates per set
    speeds_per_trial: list[Interval]  # Table XIII per trial, averaged where defined
    update_limit: int  # the largest update limit of its runs (0: unknown)
    last_over_first: Ratio | None  # None with a single set: no ratio against itself

    @property
    def set_names(self) -> list[str]:
        return [set_name(k) for k in range(len(self.sets))]

    @property
    def last_name(self) -> str:
        return set_name(len(self.sets) - 1)


def _set_stats(rs: Sequence[RunResult], agents: Sequence[str], confidence: float) -> SetStats:
    eff = [float(effective_updates(r)) for r in rs]
    reached = sum(r.reached_goal for r in rs)

    def q(a: str, pick: slice) -> Interval:
        values = [sum(r.q_changes[a][pick]) for r in rs if a in r.q_changes]
        return mean_interval(values, confidence)

    return SetStats(
        updates=mean_interval(eff, confidence),
        median_updates=float(np.median(eff)),
        time_s=mean_interval([r.sim_time_s for r in rs], confidence),
        contacts=mean_interval([r.contacts for r in rs], confidence),
        runs=len(rs),
        reached=reached,
        success_ci=wilson_interval(reached, len(rs), confidence),
        q_increased={a: q(a, slice(0, 1)) for a in agents},
        q_decreased={a: q(a, slice(1, 2)) for a in agents},
        q_total={a: q(a, slice(None)) for a in agents},
    )


def summarize(
    results: Sequence[RunResult],
    confidence: float = 0.95,
    bootstrap_resamples: int = 10_000,
    bootstrap_seed: int = 0,
) -> list[Cell]:
    """Per-set statistics of every mission × method present."""
    cells = []
    for (mission, method), runs in by_cell(results).items():
        n_sets = 1 + max(r.set_index for r in runs)
        table: dict[int, dict[int, int]] = {}  # trial -> set -> effective updates
        for r in sorted(runs, key=lambda r: (r.trial, r.set_index)):
            table.setdefault(r.trial, {})[r.set_index] = effective_updates(r)
        agents = sorted({a for r in runs for a in r.q_changes})
        sets = [
            _set_stats([r for r in runs if r.set_index == s], agents, confidence)
            for s in range(n_sets)
        ]
        speeds = [convergence_speeds(list(t.values())) for t in table.values() if len(t) == n_sets]
        ratio = None
        if n_sets >= 2:
            both = [t for t in table.values() if 0 in t and n_sets - 1 in t]
            ratio = last_over_first([t[0] for t in both], [t[n_sets - 1] for t in both],
                                    confidence, bootstrap_resamples, bootstrap_seed)  # fmt: skip
        cells.append(
            Cell(
                mission=mission,
                method=method,
                trials=len(table),
                sets=sets,
                speeds_of_mean=convergence_speeds([s.updates.mean for s in sets]),
                speeds_per_trial=[
                    mean_interval([mu[k] for mu in speeds if mu[k] is not None], confidence)
                    for k in range(n_sets)
                ],
                update_limit=max(r.update_limit for r in runs),
                last_over_first=ratio,
            )
        )
    return cells


def last_over_first(
    first: Sequence[float],
    last: Sequence[float],
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Ratio:
    """mean(last) / mean(first) over the same trials, with a paired percentile bootstrap.

    Each resample draws trials with replacement (the same draw for both sets, so a trial's
    pair stays together); the interval is read off the percentiles of the resampled ratios.
    The seeded Generator gives every report of the same data the same interval. Resamples
    whose first-set mean is 0 are dropped.
    """
    a, b = np.asarray(first, dtype=float), np.asarray(last, dtype=float)
    if a.mean() == 0:
        return Ratio(math.nan, math.nan, math.nan, a.size, "first-set mean is 0")
    value = float(b.mean() / a.mean())
    if a.size < 2:
        return Ratio(value, math.nan, math.nan, a.size, "one trial")
    idx = np.random.default_rng(seed).integers(0, a.size, size=(int(resamples), a.size))
    den = a[idx].mean(axis=1)
    ok = den > 0
    tail = 50.0 * (1.0 - confidence)
    lo, hi = np.percentile(b[idx].mean(axis=1)[ok] / den[ok], [tail, 100.0 - tail])
    return Ratio(value, float(lo), float(hi), a.size)


@dataclass(frozen=True)
class PairedDiff:
    """reference − method in effective updates, one set, paired by trial (same seeds)."""

    mission: str
    reference: str
    method: str
    set_index: int
    n: int  # pairs
    mean: float  # mean of the per-seed differences (negative: the reference needs fewer)
    low: float  # t interval of that mean (NaN when n < 2)
    high: float
    wilcoxon_p: float | None  # None: not computable, `note` says why
    note: str = ""
    dropped: int = 0  # trials present in both but run with different seeds: not paired
    differences: tuple[float, ...] = ()  # in trial order

    def format_diff(self, digits: int = 1) -> str:
        if self.n == 0:
            return "n/a (no pairs)"
        if math.isnan(self.low):
            return f"{self.mean:+.{digits}f} (no interval: {self.n} pair)"
        return f"{self.mean:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"

    def format_p(self) -> str:
        if self.wilcoxon_p is None:
            return f"n/a ({self.note})"
        text = f"{self.wilcoxon_p:.3g}"
        return f"{text} ({self.note})" if self.note else text


def wilcoxon_p(differences: Sequence[float], confidence: float = 0.95) -> tuple[float | None, str]:
    """Two-sided Wilcoxon signed-rank p of paired differences, or (None, why).

    Zero differences (the same run, e.g. set A of two methods that start alike) are dropped
    (zero_method='wilcox'). With k non-zero pairs the exact test cannot go below 2 / 2^k:
    the note says so when that is above 1 − confidence."""
    d = np.asarray(differences, dtype=float)
    if d.size < 2:
        return None, f"{d.size} pair{'s' if d.size != 1 else ''}: too few"
    nonzero = int(np.count_nonzero(d))
    if nonzero == 0:
        return None, "all differences are 0"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            p = float(stats.wilcoxon(d, zero_method="wilcox").pvalue)
        except ValueError as exc:
            return None, str(exc)
    if math.isnan(p):
        return None, "undefined for these data"
    floor = 2.0 / 2.0**nonzero
    if floor > 1.0 - confidence:
        return p, f"{nonzero} non-zero pairs: p cannot go below {floor:.2g}"
    return p, ""


def paired_difference(
    reference: Sequence[RunResult],
    other: Sequence[RunResult],
    set_index: int,
    confidence: float = 0.95,
) -> PairedDiff:
    """reference − other at one set, paired by trial; a pair counts only if both runs had
    the same simulator seed (the same world), so results of two campaign seeds never mix."""
    ref = {r.trial: r for r in reference if r.set_index == set_index}
    oth = {r.trial: r for r in other if r.set_index == set_index}
    common = sorted(set(ref) & set(oth))
    same = [t for t in common if ref[t].sim_seed == oth[t].sim_seed]
    diffs = [float(effective_updates(ref[t]) - effective_updates(oth[t])) for t in same]
    iv = mean_interval(diffs, confidence)
    p, note = wilcoxon_p(diffs, confidence)
    return PairedDiff(
        mission=reference[0].mission,
        reference=reference[0].method,
        method=other[0].method,
        set_index=set_index,
        n=len(diffs),
        mean=iv.mean,
        low=iv.low,
        high=iv.high,
        wilcoxon_p=p,
        note=note,
        dropped=len(common) - len(same),
        differences=tuple(diffs),
    )


def paired_comparisons(
    results: Sequence[RunResult], reference: str = "humaq", confidence: float = 0.95
) -> list[PairedDiff]:
    """reference − every other method, every mission where both ran, every set both have."""
    groups = by_cell(results)
    out = []
    for (mission, method), runs in sorted(groups.items()):
        ref = groups.get((mission, reference))
        if method == reference or ref is None:
            continue
        n_sets = 1 + min(max(r.set_index for r in ref), max(r.set_index for r in runs))
        out += [paired_difference(ref, runs, s, confidence) for s in range(n_sets)]
    return out
