"""The paper's measures, computed from campaign results, with their spread.

The paper ran every set once and printed bare numbers; a campaign runs N seeded trials, so each
measure here comes with a confidence interval: Student-t for means, Wilson for success rates.
Every method meets the same worlds (trial t, set s have the same seeds for every method), so
methods are compared PAIRED by seed (`paired_comparisons`): the per-seed difference with its
t interval and a Wilcoxon signed-rank p-value, and each method's last-set / first-set ratio of
means with a paired bootstrap interval (`last_over_first`).

Censoring: a run that did not reach the goal by ground truth counts at its update limit
(`effective_updates`), whatever stopped it (the update limit, the time limit, hunger, a goal
the companion believed in but was not at). Means are then lower bounds of the true cost, so
medians are given beside them.
"""

from __future__ import annotations

import math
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
        """(low, high) cut to the possible range [lowest, highest]: a t-interval is symmetric
        and can pass 0 updates or the update limit, the data cannot."""
        if math.isnan(self.half_width):
            return (self.mean, self.mean)
        return (max(lowest, self.low), min(highest, self.high))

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
    return Interval(mean, float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * sem, n)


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


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate: inside [0, 1] and sensible at 0 % and 100 %,
    where the normal approximation collapses to zero width. (NaN, NaN) for no runs."""
    if n == 0:
        return (math.nan, math.nan)
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence, method="wilson")
    return (max(0.0, float(ci.low)), min(1.0, float(ci.high)))


def effective_updates(run: RunResult) -> int:
    """The updates a run counts with: its own if it reached the goal (ground truth), else
    its update limit (censored), so a run stopped early on a false goal or by the clock
    does not look cheap. A run whose limit is unknown (0) counts with its own updates."""
    if run.reached_goal:
        return run.updates
    return max(run.updates, run.update_limit)


# --- aggregation of campaign runs into the paper's per-set measures -------------------

SET_NAMES = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"


def set_name(index: int) -> str:
    """Set 0 -> 'A' as in the paper (beyond Z: 'S27')."""
    return SET_NAMES[index] if index < len(SET_NAMES) else f"S{index + 1}"


@dataclass(frozen=True)
class SetStats:
    """One mission × method × set over all trials; updates are effective (censored)."""

    updates: Interval
    time_s: Interval
    success: float
    contacts: Interval
    q_increased: dict[str, Interval]
    q_decreased: dict[str, Interval]
    q_total: dict[str, Interval]  # the paper's "Total Change": increased + decreased
    median_updates: float  # beside the mean: censored runs pull the mean, less the median
    runs: int
    reached: int
    success_ci: tuple[float, float]  # Wilson
    censored: int  # runs that did not reach the goal, counted at the update limit

    def format_updates(self, digits: int = 1) -> str:
        """'mean ± h (median m)' for tables."""
        if self.runs == 0:
            return "–"
        return f"{self.updates.format(digits)} (median {self.median_updates:.{digits}f})"

    def format_reached(self) -> str:
        """'k/n = p% [lo–hi%]' with the Wilson interval."""
        if self.runs == 0:
            return "–"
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
        """'r [lo, hi]', or the note when there is nothing to show."""
        if math.isnan(self.value):
            return f"n/a ({self.note})" if self.note else "n/a"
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


def _group(results: Iterable[RunResult]) -> dict[tuple[str, str], list[RunResult]]:
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.mission, r.method), []).append(r)
    return groups


def _set_stats(rs: Sequence[RunResult], agents: Sequence[str], confidence: float) -> SetStats:
    eff = [float(effective_updates(r)) for r in rs]
    reached = sum(1 for r in rs if r.reached_goal)

    def q(pick: int | None, a: str) -> Interval:
        values = [
            sum(r.q_changes[a]) if pick is None else r.q_changes[a][pick]
            for r in rs
            if a in r.q_changes
        ]
        return mean_interval(values, confidence)

    return SetStats(
        updates=mean_interval(eff, confidence),
        time_s=mean_interval([r.sim_time_s for r in rs], confidence),
        success=success_rate([r.reached_goal for r in rs]),
        contacts=mean_interval([r.contacts for r in rs], confidence),
        q_increased={a: q(0, a) for a in agents},
        q_decreased={a: q(1, a) for a in agents},
        q_total={a: q(None, a) for a in agents},
        median_updates=float(np.median(eff)) if eff else math.nan,
        runs=len(rs),
        reached=reached,
        success_ci=wilson_interval(reached, len(rs), confidence),
        censored=len(rs) - reached,
    )


def per_trial_updates(runs: Iterable[RunResult]) -> dict[int, dict[int, RunResult]]:
    """trial -> set index -> run, for pairing sets within a trial or trials across methods."""
    table: dict[int, dict[int, RunResult]] = {}
    for r in runs:
        table.setdefault(r.trial, {})[r.set_index] = r
    return table


def summarize(
    results: Sequence[RunResult],
    confidence: float = 0.95,
    bootstrap_resamples: int = 10_000,
    bootstrap_seed: int = 0,
) -> list[Cell]:
    """Aggregate runs into per-set statistics for every mission × method present."""
    cells = []
    for (mission, method), runs in _group(results).items():
        n_sets = 1 + max(r.set_index for r in runs)
        trials = sorted({r.trial for r in runs})
        by_set = [[r for r in runs if r.set_index == s] for s in range(n_sets)]
        agents = sorted({a for r in runs for a in r.q_changes})
        sets = [_set_stats(rs, agents, confidence) for rs in by_set]
        table = per_trial_updates(runs)
        per_trial: list[list[float]] = [[] for _ in range(n_sets)]
        for t in trials:
            seq = [table[t].get(k) for k in range(n_sets)]
            if any(r is None for r in seq):
                continue
            speeds = convergence_speeds([effective_updates(r) for r in seq if r is not None])
            for k, mu in enumerate(speeds):
                if mu is not None:
                    per_trial[k].append(mu)
        ratio = None
        if n_sets >= 2:
            both = [t for t in trials if 0 in table[t] and n_sets - 1 in table[t]]
            ratio = last_over_first(
                [effective_updates(table[t][0]) for t in both],
                [effective_updates(table[t][n_sets - 1]) for t in both],
                confidence,
                bootstrap_resamples,
                bootstrap_seed,
            )
        cells.append(
            Cell(
                mission=mission,
                method=method,
                trials=len(trials),
                sets=sets,
                speeds_of_mean=convergence_speeds([s.updates.mean for s in sets]),
                speeds_per_trial=[mean_interval(v, confidence) for v in per_trial],
                update_limit=max(r.update_limit for r in runs),
                last_over_first=ratio,
            )
        )
    return cells


# --- paired statistics: every method meets the same seeds ----------------------------------


def last_over_first(
    first: Sequence[float],
    last: Sequence[float],
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Ratio:
    """mean(last) / mean(first) over the same trials, with a paired percentile bootstrap.

    A plain resample: draw the trials with replacement (the same draw for both sets, so each
    trial's pair stays together), take the ratio of the two means, and read the interval off
    the percentiles of `resamples` such ratios. A seeded numpy Generator makes the interval the
    same in every report of the same data. Resamples whose first-set mean is 0 are dropped.
    """
    a = np.asarray(first, dtype=float)
    b = np.asarray(last, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"first and last must pair up: shapes {a.shape} and {b.shape}")
    n = int(a.size)
    if n == 0:
        return Ratio(math.nan, math.nan, math.nan, 0, "no trial has both sets")
    if a.mean() == 0:
        return Ratio(math.nan, math.nan, math.nan, n, "first-set mean is 0")
    value = float(b.mean() / a.mean())
    if n < 2:
        return Ratio(value, math.nan, math.nan, n, "one trial")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(int(resamples), n))
    den = a[idx].mean(axis=1)
    ok = den > 0
    boot = b[idx].mean(axis=1)[ok] / den[ok]
    tail = 50.0 * (1.0 - confidence)
    lo, hi = np.percentile(boot, [tail, 100.0 - tail])
    return Ratio(value, float(lo), float(hi), n)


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
        """'d [lo, hi]' for tables."""
        if self.n == 0:
            return "n/a (no pairs)"
        if math.isnan(self.low):
            return f"{self.mean:+.{digits}f} (no interval: {self.n} pair)"
        return f"{self.mean:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"

    def format_p(self) -> str:
        """The p-value, or 'n/a (why)'."""
        if self.wilcoxon_p is None:
            return f"n/a ({self.note})"
        text = f"{self.wilcoxon_p:.3g}"
        return f"{text} ({self.note})" if self.note else text


def wilcoxon_p(differences: Sequence[float], confidence: float = 0.95) -> tuple[float | None, str]:
    """Two-sided Wilcoxon signed-rank p of paired differences, or (None, why).

    Zero differences (the same run, e.g. set A of two methods that start alike) are dropped
    (scipy's zero_method='wilcox'). With k non-zero pairs the exact test cannot go below
    2 / 2^k: the note says so when that is above 1 − confidence."""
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
    note = ""
    if floor > 1.0 - confidence:
        note = f"{nonzero} non-zero pairs: p cannot go below {floor:.2g}"
    return p, note


def paired_difference(
    reference: Sequence[RunResult],
    other: Sequence[RunResult],
    set_index: int,
    confidence: float = 0.95,
) -> PairedDiff:
    """reference − other at one set, paired by trial; a pair counts only if both runs had
    the same simulator seed (the same world), so results of two campaign seeds never mix."""
    if not reference or not other:
        raise ValueError("paired_difference needs runs of both methods")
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
    groups = _group(results)
    out = []
    for (mission, method), runs in sorted(groups.items()):
        ref = groups.get((mission, reference))
        if method == reference or ref is None:
            continue
        n_sets = 1 + min(max(r.set_index for r in ref), max(r.set_index for r in runs))
        out += [paired_difference(ref, runs, s, confidence) for s in range(n_sets)]
    return out
