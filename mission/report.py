"""The paper's tables from campaign results: DIR/report.md and one CSV per table.

Every number is computed from the run results under DIR (results.jsonl of each mission ×
method), never typed in. Runs that did not reach the goal by ground truth count at their
update limit (censored: `mission.metrics.effective_updates`), so a mean is a lower bound of the
true cost; the median and the success rate (Wilson interval) stand beside it. Methods meet the
same seeds, so they are compared paired by seed (`paired.csv`, the "Paired comparison" section),
HuMAQ (`humaq`) against every other method present, the paper preset `humaq_paper` included.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mission.metrics import (
    Cell,
    Interval,
    PairedDiff,
    intervals_apart,
    paired_comparisons,
    set_name,
    summarize,
)
from mission.plots import all_plots
from mission.runner import RunResult

REFERENCE_METHOD = "humaq"  # the method every other is compared against, paired by seed
PAPER_METHOD = "humaq_paper"  # the paper's preset: compared against humaq like any method
PHOTOTAXIS_METHOD = "phototaxis"  # the greedy rule that tells a trap mission from an easy one
METHOD_NOTES = {PAPER_METHOD: "paper preset"}  # shown beside a method's name in tables


def method_label(method: str) -> str:
    """A method's name as tables show it: 'humaq_paper (paper preset)'."""
    note = METHOD_NOTES.get(method)
    return f"{method} ({note})" if note else method


def method_order(settings: dict[str, Any]) -> dict[str, int]:
    """Report order: campaign.all_methods, with humaq_paper right after humaq if not listed."""
    names = list(settings["campaign"]["all_methods"])
    if PAPER_METHOD not in names:
        at = names.index(REFERENCE_METHOD) + 1 if REFERENCE_METHOD in names else len(names)
        names.insert(at, PAPER_METHOD)
    return {m: i for i, m in enumerate(names)}


@dataclass(frozen=True)
class TargetCheck:
    """One target of the issue, checked against the data, with the numbers behind it."""

    name: str
    met: bool | None  # None: not enough data to judge
    detail: str


def check_learning_targets(cells: Sequence[Cell], targets: dict[str, Any]) -> list[TargetCheck]:
    """The indoor learning targets: last set <= ratio x first, and below the baseline."""
    mission = targets["learning_mission"]
    baseline = targets["baseline_method"]
    ratio_max = float(targets["last_over_first_max"])
    min_trials = int(targets["min_trials"])
    by_key = {(c.mission, c.method): c for c in cells}
    humaq = by_key.get((mission, REFERENCE_METHOD))
    checks: list[TargetCheck] = []
    if humaq is None:
        return [TargetCheck("learning", None, f"no `humaq` runs on `{mission}` in this report")]
    first, last = humaq.sets[0].updates, humaq.sets[-1].updates
    last_name = humaq.last_name
    enough = humaq.trials >= min_trials
    note = "" if enough else f" (only {humaq.trials} trials; the target asks for ≥ {min_trials})"
    name = f"{mission}: humaq last set ≤ {ratio_max} × set A"
    ratio = humaq.last_over_first
    if ratio is None:
        checks.append(TargetCheck(name, None, "one set only: a last/first ratio needs ≥ 2 sets"))
    else:
        checks.append(
            TargetCheck(
                f"{mission}: humaq set {last_name} ≤ {ratio_max} × set A",
                (ratio.value <= ratio_max) if enough and not math.isnan(ratio.value) else None,
                f"set A {first.format()} updates, set {last_name} {last.format()}: "
                f"{last_name}/A {ratio.format()}{note}",
            )
        )
    base = by_key.get((mission, baseline))
    if base is None:
        checks.append(TargetCheck(f"{mission}: humaq below {baseline}", None, "no baseline runs"))
    else:
        b_last = base.sets[-1].updates
        apart = intervals_apart(last, b_last) and last.mean < b_last.mean
        checks.append(
            TargetCheck(
                f"{mission}: humaq below `{baseline}` at the last set, 95% intervals apart",
                apart if enough else None,
                f"humaq {last.format()} vs {baseline} {b_last.format()}{note}",
            )
        )
    return checks


def _find_paired(
    paired: Sequence[PairedDiff], mission: str, method: str, set_index: int
) -> PairedDiff | None:
    for d in paired:
        if (d.mission, d.method, d.set_index) == (mission, method, set_index):
            return d
    return None


def check_learner_targets(
    cells: Sequence[Cell], paired: Sequence[PairedDiff], settings: dict[str, Any]
) -> list[TargetCheck]:
    """Issue "learner"'s targets for `humaq` at the last set, on every mission it ran:
    last ≤ first; ≥ target_reached_min reached; against phototaxis where phototaxis reaches
    the goal (≤ target_vs_phototaxis_max × its mean), against `fresh` paired by seed where
    phototaxis is trapped; and last ≤ target_last_over_first_max × first on the learning
    mission. Judged only with ≥ [targets] min_trials trials; the numbers are always shown."""
    camp, targets = settings["campaign"], settings["targets"]
    min_trials = int(targets["min_trials"])
    reached_min = float(camp["target_reached_min"])
    photo_max = float(camp["target_vs_phototaxis_max"])
    ratio_max = float(camp["target_last_over_first_max"])
    baseline = targets["baseline_method"]
    confidence = float(camp["confidence"])
    by_key = {(c.mission, c.method): c for c in cells}
    judged_missions = set(camp["learner_target_missions"])
    mine = [c for c in cells if c.method == REFERENCE_METHOD and c.mission in judged_missions]
    if not mine:
        return [TargetCheck("learner targets", None, "no `humaq` runs on a target mission")]
    checks: list[TargetCheck] = []
    for h in mine:
        m, k, last_name = h.mission, len(h.sets) - 1, h.last_name
        first, last = h.sets[0], h.sets[-1]
        enough = h.trials >= min_trials
        note = "" if enough else f" (only {h.trials} trials; the target asks for ≥ {min_trials})"

        def judged(ok: bool, enough: bool = enough) -> bool | None:
            return ok if enough else None

        if k == 0:
            checks.append(
                TargetCheck(f"{m}: humaq last set ≤ set A", None, "one set only: needs ≥ 2 sets")
            )
        else:
            checks.append(
                TargetCheck(
                    f"{m}: humaq set {last_name} mean ≤ set A mean",
                    judged(last.updates.mean <= first.updates.mean),
                    f"set A {first.format_updates()}, set {last_name} {last.format_updates()} "
                    f"updates{note}",
                )
            )
        checks.append(
            TargetCheck(
                f"{m}: humaq reached the goal in ≥ {100 * reached_min:.0f}% of set {last_name}",
                judged(last.success >= reached_min),
                f"{last.format_reached()} (Wilson {_pct(confidence)}){note}",
            )
        )
        photo = by_key.get((m, PHOTOTAXIS_METHOD))
        if photo is None:
            checks.append(TargetCheck(f"{m}: humaq against phototaxis", None, "no phototaxis runs"))
        else:
            p_set = photo.sets[min(k, len(photo.sets) - 1)]
            if p_set.success >= reached_min:
                limit = photo_max * p_set.updates.mean
                checks.append(
                    TargetCheck(
                        f"{m}: phototaxis reaches the goal, so humaq set {last_name} mean "
                        f"≤ {photo_max:g} × phototaxis's",
                        judged(last.updates.mean <= limit),
                        f"humaq {last.updates.format()} vs phototaxis "
                        f"{p_set.updates.format()} (reached {p_set.format_reached()}): "
                        f"limit {limit:.1f}{note}",
                    )
                )
            else:
                checks.append(_trapped_check(m, k, paired, baseline, p_set.format_reached(),
                                             enough, note))  # fmt: skip
        if m == targets["learning_mission"]:
            ratio = h.last_over_first
            name = f"{m}: humaq set {last_name} ≤ {ratio_max:g} × set A"
            if ratio is None or math.isnan(ratio.value):
                why = "one set only: needs ≥ 2 sets" if ratio is None else ratio.format()
                checks.append(TargetCheck(name, None, why))
            else:
                checks.append(
                    TargetCheck(
                        name,
                        judged(ratio.value <= ratio_max),
                        f"set A {first.updates.format()}, set {last_name} "
                        f"{last.updates.format()}: {last_name}/A {ratio.format()} "
                        f"(paired bootstrap {_pct(confidence)}){note}",
                    )
                )
    return checks


def _pct(confidence: float) -> str:
    return f"{100 * confidence:g}% CI"


def _trapped_check(
    mission: str,
    set_index: int,
    paired: Sequence[PairedDiff],
    baseline: str,
    photo_reached: str,
    enough: bool,
    note: str,
) -> TargetCheck:
    """Where phototaxis is trapped: humaq below `fresh` at the last set, paired by seed,
    the interval of the mean difference below 0."""
    name = (
        f"{mission}: phototaxis trapped (reached {photo_reached}), so humaq below `{baseline}` "
        f"at set {set_name(set_index)}, paired by seed"
    )
    d = _find_paired(paired, mission, baseline, set_index)
    if d is None or d.n == 0:
        return TargetCheck(name, None, f"no `{baseline}` runs paired with humaq at this set")
    significant = d.n >= 2 and d.mean < 0 and d.high < 0
    verdict = "" if significant else "; not significant"
    return TargetCheck(
        name,
        significant if enough else None,
        f"humaq − {baseline} {d.format_diff()} updates, Wilcoxon p {d.format_p()}, "
        f"{d.n} pairs{verdict}{note}",
    )


def _fmt_speed(mu: float | None) -> str:
    return "–" if mu is None else f"{mu:.2f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return [*lines, ""]


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def _ci(iv: Interval) -> float:
    return iv.half_width


def _num(x: float | None) -> float | str:
    """A CSV cell: '' for a missing or NaN number."""
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else x


def _bounds(iv: Interval, limit: int) -> tuple[float | str, float | str]:
    """The interval's ends within [0, limit] (no limit on record: [0, ∞))."""
    lo, hi = iv.clipped(0.0, float(limit) if limit else math.inf)
    return (_num(lo), _num(hi))


def write_csvs(
    cells: Sequence[Cell], out_dir: Path, paired: Sequence[PairedDiff] = ()
) -> list[Path]:
    """updates_time.csv (VII, X), q_changes.csv (VIII, IX, XI, XII), convergence.csv (XIII),
    paired.csv (reference − method per set, by seed) and last_over_first.csv (E/A ratios).
    Updates are effective (censored at the update limit); sets are named A, B, C…"""
    names = ("updates_time.csv", "q_changes.csv", "convergence.csv", "paired.csv",
             "last_over_first.csv")  # fmt: skip
    paths = [out_dir / n for n in names]
    _write_csv(
        paths[0],
        ["mission", "method", "set", "trials", "updates_mean", "updates_ci95", "updates_ci_low",
         "updates_ci_high", "updates_median", "update_limit", "censored_runs", "time_mean_s",
         "time_ci95_s", "success_rate", "reached", "runs", "success_ci_low", "success_ci_high",
         "contacts_mean"],
        (
            [c.mission, c.method, set_name(k), s.updates.n, s.updates.mean, _num(_ci(s.updates)),
             *_bounds(s.updates, c.update_limit), s.median_updates, c.update_limit or "",
             s.censored, s.time_s.mean,
             _num(_ci(s.time_s)), s.success, s.reached, s.runs, _num(s.success_ci[0]),
             _num(s.success_ci[1]), s.contacts.mean]
            for c in cells
            for k, s in enumerate(c.sets)
        ),
    )  # fmt: skip
    _write_csv(
        paths[1],
        ["mission", "method", "agent", "set", "increased_mean", "increased_ci95",
         "decreased_mean", "decreased_ci95"],
        (
            [c.mission, c.method, a, set_name(k), s.q_increased[a].mean, _ci(s.q_increased[a]),
             s.q_decreased[a].mean, _ci(s.q_decreased[a])]
            for c in cells
            for k, s in enumerate(c.sets)
            for a in s.q_increased
        ),
    )  # fmt: skip
    _write_csv(
        paths[2],
        ["mission", "method", "set", "mu_of_mean_updates", "mu_per_trial_mean",
         "mu_per_trial_ci95", "mu_trials_defined"],
        (
            [c.mission, c.method, set_name(k), "" if mu is None else mu,
             c.speeds_per_trial[k].mean, _ci(c.speeds_per_trial[k]), c.speeds_per_trial[k].n]
            for c in cells
            for k, mu in enumerate(c.speeds_of_mean)
        ),
    )  # fmt: skip
    _write_csv(
        paths[3],
        ["mission", "reference", "method", "set", "n_pairs", "diff_mean", "diff_ci_low",
         "diff_ci_high", "wilcoxon_p", "note", "pairs_dropped_seed_mismatch"],
        (
            [d.mission, d.reference, d.method, set_name(d.set_index), d.n, _num(d.mean),
             _num(d.low), _num(d.high), _num(d.wilcoxon_p), d.note, d.dropped]
            for d in paired
        ),
    )  # fmt: skip
    _write_csv(
        paths[4],
        ["mission", "method", "first_set", "last_set", "trials", "ratio_of_means", "ci_low",
         "ci_high", "note"],
        (
            [c.mission, c.method, "A", c.last_name, r.n, _num(r.value), _num(r.low),
             _num(r.high), r.note]
            for c in cells
            if (r := c.last_over_first) is not None
        ),
    )  # fmt: skip
    return paths


def _updates_section(cells: Sequence[Cell]) -> list[str]:
    lines = [
        "## Updates and time to goal per set (Tables VII, X)",
        "",
        "Updates: mean ± t half-width (median), unreached runs counted at the update limit. "
        "Time: as run (a run stopped early keeps its short time). Reached: runs at the goal, "
        "with the Wilson interval.",
        "",
    ]
    for c in cells:
        lines += [f"### {c.mission} — {method_label(c.method)} ({c.trials} trials)", ""]
        lines += _md_table(
            ["", *(f"Set {n}" for n in c.set_names)],
            [
                ["Updates", *(s.format_updates() for s in c.sets)],
                ["Time (s)", *(s.time_s.format(0) for s in c.sets)],
                ["Reached goal", *(s.format_reached() for s in c.sets)],
                ["Counted at the limit", *(str(s.censored) for s in c.sets)],
                ["Contacts", *(s.contacts.format() for s in c.sets)],
            ],
        )
    return lines


def _q_section(cells: Sequence[Cell]) -> list[str]:
    lines = [
        "## Q entries changed vs the initial table, per agent (Tables VIII, IX, XI, XII)",
        "",
        "Cumulative: set k's final table compared with set A's initial table, as in the paper.",
        "",
    ]
    for c in cells:
        agents = list(c.sets[0].q_increased)
        if not agents:
            continue
        for a in agents:
            lines += [f"### {c.mission} — {method_label(c.method)} — agent `{a}`", ""]
            lines += _md_table(
                ["", *(f"Set {n}" for n in c.set_names)],
                [
                    ["Value increased", *(s.q_increased[a].format() for s in c.sets)],
                    ["Value decreased", *(s.q_decreased[a].format() for s in c.sets)],
                    ["Total change", *(s.q_total[a].format() for s in c.sets)],
                ],
            )
    return lines


def _convergence_section(cells: Sequence[Cell]) -> list[str]:
    lines = [
        "## Speed of convergence μ_k = |a_{k+1} − L| / |a_k − L| (Table XIII)",
        "",
        "On the mean updates per set (L = the best set's mean), and averaged over the trials "
        "where it is defined ('–': no next set, or a_k = L).",
        "",
    ]
    n = max(len(c.sets) for c in cells)
    rows = []
    for c in cells:
        label = f"{c.mission} — {method_label(c.method)}"
        pad = ["–"] * (n - len(c.sets))
        rows.append([f"{label} (of mean)", *map(_fmt_speed, c.speeds_of_mean), *pad])
        rows.append([f"{label} (per trial)", *(iv.format(2) for iv in c.speeds_per_trial), *pad])
    return lines + _md_table(["", *(f"Set {set_name(k)}" for k in range(n))], rows)


def _methods_section(cells: Sequence[Cell]) -> list[str]:
    """One row per mission × method: set A, the last set, and (≥ 2 sets) their ratio."""
    lines = ["## Method comparison", ""]
    multi = any(len(c.sets) > 1 for c in cells)
    lasts = {c.last_name for c in cells}
    last = lasts.pop() if len(lasts) == 1 else "last"
    rows = []
    for c in cells:
        first, end = c.sets[0], c.sets[-1]
        tag = "" if last != "last" else f" ({c.last_name})"
        row = [c.mission, method_label(c.method), str(c.trials)]
        if multi:
            ratio = c.last_over_first
            row += [first.format_updates(), end.format_updates() + tag,
                    "–" if ratio is None else ratio.format()]  # fmt: skip
        else:
            row.append(end.format_updates())
        row += [end.time_s.format(0), end.format_reached(), end.contacts.format()]
        rows.append(row)
    if multi:
        header = ["mission", "method", "trials", "updates A", f"updates {last}",
                  f"{last}/A (bootstrap CI)"]  # fmt: skip
    else:
        header = ["mission", "method", "trials", "updates A"]
    header += [f"time {last} (s)", f"reached goal ({last})", f"contacts ({last})"]
    note = [
        "Updates: mean ± t half-width (median), unreached runs counted at the update limit.",
        "",
    ]
    if not multi:
        note += ["One set only: no last/first ratio (it needs ≥ 2 sets).", ""]
    return lines + note + _md_table(header, rows)


def _paired_section(
    cells: Sequence[Cell], paired: Sequence[PairedDiff], settings: dict[str, Any]
) -> list[str]:
    """Per mission: every method at the reference's last set beside HuMAQ − method by seed;
    the same differences at every set; each method's last/first ratio."""
    camp = settings["campaign"]
    conf = float(camp["confidence"])
    pct = f"{100 * conf:g}%"
    lines = [
        f"## Paired comparison (HuMAQ = `{REFERENCE_METHOD}` − each method, same seeds)",
        "",
        "Every method meets the same worlds: trial t, set s has the same simulator and policy "
        "seeds for every method, so each trial is a pair. A difference is HuMAQ's effective "
        "updates minus the method's in the same trial and set (negative: HuMAQ needed fewer); "
        f"unreached runs count at the update limit. Shown: the mean difference with its {pct} t "
        "interval, and the two-sided Wilcoxon signed-rank p (zero differences dropped; 'n/a' "
        "with fewer than 2 pairs or when every difference is 0, e.g. set A of methods that "
        "start alike).",
        "",
    ]
    if any(c.method == PAPER_METHOD for c in cells):
        lines[-2] += f" `{PAPER_METHOD}` is the paper's preset, compared like any other method."
    missions = sorted({c.mission for c in cells})
    for m in missions:
        mine = [c for c in cells if c.mission == m]
        ref = next((c for c in mine if c.method == REFERENCE_METHOD), None)
        k = len(ref.sets) - 1 if ref is not None else max(len(c.sets) for c in mine) - 1
        last = set_name(k)
        lines += [f"### {m} — set {last}", ""]
        rows = []
        for c in mine:
            s = c.sets[k] if k < len(c.sets) else None
            d = _find_paired(paired, m, c.method, k)
            if c.method == REFERENCE_METHOD:
                diff, p, n = "—", "—", str(s.runs if s else 0)
            elif ref is None:
                diff, p, n = f"no `{REFERENCE_METHOD}` runs", "n/a", "0"
            elif d is None:
                diff, p, n = f"no set {last}", "n/a", "0"
            else:
                diff, p, n = d.format_diff(), d.format_p(), str(d.n)
                if d.dropped:
                    n += f" ({d.dropped} dropped: other seeds)"
            rows.append(
                [method_label(c.method), s.format_updates() if s else f"no set {last}",
                 s.format_reached() if s else "–", diff, p, n]
            )  # fmt: skip
        lines += _md_table(
            ["method", f"set {last} mean ± h (median)", f"reached (Wilson {pct} CI)",
             f"HuMAQ − method ({pct} CI)", "Wilcoxon p", "n pairs"],
            rows,
        )  # fmt: skip
        mine_d = [d for d in paired if d.mission == m]
        if ref is not None and len(ref.sets) > 1 and mine_d:
            lines += [f"HuMAQ − method by set ({pct} CI; Wilcoxon p):", ""]
            others = [c for c in mine if c.method != REFERENCE_METHOD]
            by_set_rows = []
            for c in others:
                cells_txt = []
                for j in range(len(ref.sets)):
                    d = _find_paired(paired, m, c.method, j)
                    cells_txt.append("–" if d is None else f"{d.format_diff()}; p {d.format_p()}")
                by_set_rows.append([method_label(c.method), *cells_txt])
            lines += _md_table(
                ["method", *(f"Set {set_name(j)}" for j in range(len(ref.sets)))], by_set_rows
            )
        ratios = [c for c in mine if c.last_over_first is not None]
        if ratios:
            lines += [
                f"Last set / set A, ratio of mean updates, paired bootstrap {pct} interval "
                f"(trials resampled with replacement, {int(camp['bootstrap_resamples'])} "
                f"resamples, numpy Generator seed {int(camp['bootstrap_seed'])}):",
                "",
            ]
            lines += _md_table(
                ["method", "set A mean", "last set mean", "last/A [CI]", "trials"],
                [
                    [method_label(c.method), c.sets[0].updates.format(),
                     f"{c.sets[-1].updates.format()} ({c.last_name})",
                     c.last_over_first.format(), str(c.last_over_first.n)]
                    for c in ratios
                    if c.last_over_first is not None
                ],
            )  # fmt: skip
        else:
            lines += ["One set only: no last/first ratio (it needs ≥ 2 sets).", ""]
    return lines


HUNGER_END = "hunger_shutdown"  # companion.controller's end reason for a shutdown decision


def _hunger_section(results: Sequence[RunResult]) -> list[str]:
    """What the Hunger agent met and learned, wherever a battery ran low (Case I)."""
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.mission, r.method), []).append(r)
    lows = {key: runs for key, runs in groups.items() if any(r.low_battery_updates for r in runs)}
    if not lows:
        return [
            "## Hunger",
            "",
            "No run of this campaign met a low battery, so the Hunger agent and the "
            "Co-ordinator's Case I never acted (the low_battery mission makes them act).",
            "",
        ]
    lines = [
        "## Hunger",
        "",
        "Runs in which the filtered pack voltage fell below the Hunger threshold. Per set: "
        "the runs that met a low battery, the updates decided on it (Case I: Hunger alone "
        "learns), how many runs Hunger ended by shutting down and how many reached the lamp, "
        "and the Hunger agent's values of (battery low, continue) and (battery low, shut "
        "down) at the end of the set, means over trials (methods with that table).",
        "",
    ]
    for (mission, method), runs in sorted(lows.items()):
        lines += [f"### {mission} — {method_label(method)}", ""]
        rows = []
        for s in sorted({r.set_index for r in runs}):
            rs = [r for r in runs if r.set_index == s]
            q = [r.hunger_low_q for r in rs if len(r.hunger_low_q) == 2]
            q_mean = np.mean(q, axis=0) if q else None
            rows.append(
                [
                    set_name(s),
                    f"{sum(1 for r in rs if r.low_battery_updates)}/{len(rs)}",
                    f"{np.mean([r.low_battery_updates for r in rs]):.1f}",
                    str(sum(1 for r in rs if r.end_reason == HUNGER_END)),
                    str(sum(1 for r in rs if r.reached_goal)),
                    "–" if q_mean is None else f"{q_mean[0]:+.1f}",
                    "–" if q_mean is None else f"{q_mean[1]:+.1f}",
                ]
            )
        lines += _md_table(
            [
                "set",
                "runs with low battery",
                "low-battery updates (mean)",
                "hunger shutdowns",
                "reached",
                "Q(low, continue)",
                "Q(low, shut down)",
            ],
            rows,
        )
        lines.append("")
    return lines


def _targets_section(checks: Sequence[TargetCheck]) -> list[str]:
    lines = ["## Targets", ""]
    for chk in checks:
        verdict = {True: "MET", False: "MISSED", None: "NOT JUDGED"}[chk.met]
        lines.append(f"- **{verdict}** — {chk.name}: {chk.detail}")
    return [*lines, ""]


def _throughput_section(results: Sequence[RunResult], per_worker_target: float) -> list[str]:
    """How fast the runs went: each run's simulated time over the wall time its worker
    spent on it. The rate depends on the machine and its load: bench/bench_throughput.py
    measures it side by side with another tree."""
    lines = ["## Throughput", ""]
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.mission, r.method), []).append(r)
    rows = []
    for (mission, method), runs in sorted(groups.items()):
        rates = [r.sim_time_s / r.wall_s for r in runs if r.wall_s > 0]
        if not rates:
            continue
        sim, wall = sum(r.sim_time_s for r in runs), sum(r.wall_s for r in runs)
        rows.append(
            [mission, method, str(len(runs)), f"{sim:.0f}", f"{wall:.1f}",
             f"{statistics.median(rates):.0f}", f"{min(rates):.0f}", f"{max(rates):.0f}"]
        )  # fmt: skip
    if not rows:
        return [*lines, "- no run has a wall time on record.", ""]
    header = ["mission", "method", "runs", "simulated s", "wall s (in workers)",
              "sim-s per wall-s, median", "min", "max"]  # fmt: skip
    return [
        *lines,
        f"Each run's simulated time over its worker's wall time for it (target: "
        f"{per_worker_target:g} per worker). The rate depends on the machine and its load: "
        "`bench/bench_throughput.py` measures it side by side with another tree.",
        "",
        *_md_table(header, rows),
    ]


def _shortfalls(cells: Sequence[Cell], checks: Sequence[TargetCheck] = ()) -> list[str]:
    """Plain statements of where a method or environment does not show learning."""
    notes = [f"- target not met — {c.name}: {c.detail}." for c in checks if c.met is False]
    for c in cells:
        first, last = c.sets[0], c.sets[-1]
        if last.success < 1.0:
            notes.append(
                f"- {c.mission} / {c.method}: only {100 * last.success:.0f}% of the last set's "
                f"runs reached the goal ({last.format_reached()}; the others count at the "
                "update limit)."
            )
        if len(c.sets) > 1 and not (last.updates.mean < first.updates.mean):
            notes.append(
                f"- {c.mission} / {c.method}: no improvement from set A to the last set "
                f"({first.updates.format()} → {last.updates.format()} updates)."
            )
    by_key = {(c.mission, c.method): c for c in cells}
    for (mission, method), c in by_key.items():
        photo = by_key.get((mission, PHOTOTAXIS_METHOD))
        if method != REFERENCE_METHOD or photo is None:
            continue
        h_last, p_last = c.sets[-1].updates, photo.sets[-1].updates
        if p_last.mean <= h_last.mean:
            notes.append(
                f"- {mission}: hand-coded phototaxis needs {p_last.format()} updates against "
                f"HuMAQ's {h_last.format()} at the last set — on this layout the light leads "
                "straight to the goal, so learning only recovers what a greedy rule already "
                "does; the trap missions (a light seen past an obstacle) are where it must pay."
            )
    return ["## Where it falls short", "", *(notes or ["- nothing flagged."]), ""]


def render_report(
    cells: Sequence[Cell],
    checks: Sequence[TargetCheck],
    settings_lines: Sequence[str],
    plots: Sequence[Path],
    out_dir: Path,
    throughput_lines: Sequence[str],
    paired_lines: Sequence[str] = (),
    confidence: float = 0.95,
    hunger_lines: Sequence[str] = (),
) -> str:
    """The whole report.md text."""
    pct = f"{100 * confidence:g}%"
    limits = sorted({(c.mission, c.update_limit) for c in cells})
    unknown = [m for m, lim in limits if lim == 0]
    lines = ["# HuMAQ campaign report", ""]
    lines += [
        f"Mean ± {pct} t-interval half-width over trials, median beside it. Success is judged "
        "by ground truth (distance to the lamp ≤ the mission's goal radius), with Wilson "
        f"{pct} intervals.",
        "",
        "**Censoring: every run that did not reach the goal counts at its update limit**, "
        "whatever stopped it (the update limit, the time limit, hunger, or a goal the "
        "companion believed it had reached but had not): the updates in every table, CSV and "
        "figure are these effective updates, so a mean is a lower bound of the true cost. "
        "Update limits: "
        + ", ".join(f"{m} {lim}" if lim else f"{m} unknown" for m, lim in limits)
        + ".",
        "",
    ]
    if unknown:
        lines += [
            f"No update limit is on record for {', '.join(unknown)} (old results whose run "
            "directories and missions are gone): their unreached runs count at their own "
            "length.",
            "",
        ]
    lines += _targets_section(checks)
    lines += _methods_section(cells)
    lines += paired_lines
    lines += _updates_section(cells)
    lines += _q_section(cells)
    lines += _convergence_section(cells)
    lines += hunger_lines
    lines += _shortfalls(cells, checks)
    lines += throughput_lines
    lines += ["## Settings", "", *settings_lines, ""]
    if plots:
        lines += ["## Plots", ""]
        lines += [f"![{p.stem}]({p.relative_to(out_dir)})" for p in plots]
        lines.append("")
    return "\n".join(lines)


def _used_settings(out_dir: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """(mission dir, method) -> the [methods.NAME] settings the runs really used, read from
    the trial records (the settings file may have changed since)."""
    used = {}
    for trial in sorted(Path(out_dir).glob("*/*/trial-*/trial.json")):
        key = (trial.parents[2].name, trial.parents[1].name)
        if key not in used:
            used[key] = json.loads(trial.read_text())["spec"]["method_settings"]
    return used


def _settings_lines(out_dir: Path) -> list[str]:
    """Which settings are the learning core's defaults and which the campaign changed."""
    from companion.humaq.config import default_config_dict

    core = default_config_dict()
    lr, ex = core["learning"], core["exploration"]
    lines = [
        "Learning core defaults now (companion/humaq/defaults.toml, preset `default`; "
        "`paper` is presets/paper.toml laid on top): "
        f"gamma {lr['gamma']}, beta {lr['beta_initial']}/(1 + {lr['beta_decay']}·n) ≥ "
        f"{lr['beta_min']}, initial Q ~ U[{lr['init_low']}, {lr['init_high']}), exploration "
        f"{ex['strategy']} (epsilon {ex['epsilon_initial']} × {ex['epsilon_decay']}^run ≥ "
        f"{ex['epsilon_min']}; temperature {ex['temperature_initial']} × "
        f"{ex['temperature_decay']}^run ≥ {ex['temperature_min']}), weights {core['weights']}.",
        "",
        "What each mission × method's runs used on top of the core defaults (from the trial "
        "records: the campaign's [core] overrides merged with [methods.NAME]):",
        "",
    ]
    for (mission, method), m in _used_settings(out_dir).items():
        over = dict(m.get("humaq") or {})
        preset = over.pop("preset", "default")
        own = {k: v for k, v in m.items() if k not in ("humaq", "carry_over")}
        lines.append(
            f"- {mission} / `{method}`: HuMAQ preset `{preset}`; carry_over="
            f"{m.get('carry_over')}; core overrides {over if over else 'none'}; own "
            f"parameters {own if own else 'none'}"
        )
    return lines


def report_cells(results: Sequence[RunResult], settings: dict[str, Any]) -> list[Cell]:
    """summarize() with the campaign's confidence and bootstrap settings, in report order
    (mission, then campaign.all_methods with humaq_paper after humaq, then by name)."""
    camp = settings["campaign"]
    order = method_order(settings)
    cells = summarize(
        results,
        float(camp["confidence"]),
        int(camp["bootstrap_resamples"]),
        int(camp["bootstrap_seed"]),
    )
    return sorted(cells, key=lambda c: (c.mission, order.get(c.method, len(order)), c.method))


def build_report(
    out_dir: Path, results: Sequence[RunResult], settings: dict[str, Any], plots: bool = True
) -> Path:
    """Write DIR/report.md, the CSVs and (optionally) the PNG plots; return report.md."""
    out_dir = Path(out_dir)
    confidence = float(settings["campaign"]["confidence"])
    cells = report_cells(results, settings)
    paired = paired_comparisons(results, REFERENCE_METHOD, confidence)
    checks = check_learning_targets(cells, settings["targets"])
    checks += check_learner_targets(cells, paired, settings)
    write_csvs(cells, out_dir, paired)
    figures = all_plots(cells, out_dir, confidence=confidence) if plots else []
    throughput = _throughput_section(
        results, float(settings["targets"]["sim_s_per_wall_s_per_worker"])
    )
    text = render_report(
        cells,
        checks,
        _settings_lines(out_dir),
        figures,
        out_dir,
        throughput,
        _paired_section(cells, paired, settings),
        confidence,
        _hunger_section(results),
    )
    path = out_dir / "report.md"
    path.write_text(text, encoding="utf-8")
    return path
