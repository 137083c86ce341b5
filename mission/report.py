"""The paper's tables from campaign results: DIR/report.md, one CSV per table, --json.

Every number is computed from the run results under DIR, never typed in. Runs that did not
reach the goal by ground truth count at their update limit (censored:
`mission.metrics.effective_updates`), so a mean is a lower bound of the true cost; the median
and the success rate (Wilson interval) stand beside it. Methods meet the same seeds, so HuMAQ
(`humaq`) is compared with every other method present paired by seed, the paper preset
`humaq_paper` included.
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
    PairedDiff,
    by_cell,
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
HUNGER_END = "hunger_shutdown"  # companion.controller's end reason for a shutdown decision
UPDATES_NOTE = "Updates: mean ± t half-width (median), unreached runs counted at the update limit."
ONE_SET_NOTE = "One set only: no last/first ratio (it needs ≥ 2 sets)."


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


def report_cells(results: Sequence[RunResult], settings: dict[str, Any]) -> list[Cell]:
    """summarize() with the campaign's settings, by mission, then in method_order."""
    camp = settings["campaign"]
    order = method_order(settings)
    cells = summarize(results, float(camp["confidence"]), int(camp["bootstrap_resamples"]),
                      int(camp["bootstrap_seed"]))  # fmt: skip
    return sorted(cells, key=lambda c: (c.mission, order.get(c.method, len(order)), c.method))


# --- targets ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TargetCheck:
    """One target of the issue, checked against the data, with the numbers behind it."""

    name: str
    met: bool | None  # None: not enough data to judge
    detail: str


def _check(name: str, ok: bool | None, detail: str, note: str = "") -> TargetCheck:
    """`ok` None: the data cannot judge it (`detail` says why); a `note` (too few trials,
    appended to the numbers) leaves it unjudged too."""
    if ok is None:
        return TargetCheck(name, None, detail)
    return TargetCheck(name, None if note else ok, detail + note)


def _trials_note(cell: Cell, min_trials: int) -> str:
    if cell.trials >= min_trials:
        return ""
    return f" (only {cell.trials} trials; the target asks for ≥ {min_trials})"


def _pct(confidence: float) -> str:
    return f"{100 * confidence:g}% CI"


def check_learning_targets(cells: Sequence[Cell], targets: dict[str, Any]) -> list[TargetCheck]:
    """The indoor learning targets: last set <= ratio x first, and below the baseline."""
    mission, baseline = targets["learning_mission"], targets["baseline_method"]
    ratio_max = float(targets["last_over_first_max"])
    by_key = {(c.mission, c.method): c for c in cells}
    h = by_key.get((mission, REFERENCE_METHOD))
    if h is None:
        return [TargetCheck("learning", None, f"no `humaq` runs on `{mission}` in this report")]
    note = _trials_note(h, int(targets["min_trials"]))
    first, last, k = h.sets[0].updates, h.sets[-1].updates, h.last_name
    ratio = h.last_over_first
    if ratio is None:
        checks = [_check(f"{mission}: humaq last set ≤ {ratio_max} × set A", None,
                         "one set only: a last/first ratio needs ≥ 2 sets")]  # fmt: skip
    else:
        checks = [
            _check(
                f"{mission}: humaq set {k} ≤ {ratio_max} × set A",
                None if math.isnan(ratio.value) else ratio.value <= ratio_max,
                f"set A {first.format()} updates, set {k} {last.format()}: {k}/A {ratio.format()}",
                note,
            )
        ]
    base = by_key.get((mission, baseline))
    if base is None:
        return [*checks, _check(f"{mission}: humaq below {baseline}", None, "no baseline runs")]
    b_last = base.sets[-1].updates
    return [
        *checks,
        _check(
            f"{mission}: humaq below `{baseline}` at the last set, 95% intervals apart",
            intervals_apart(last, b_last) and last.mean < b_last.mean,
            f"humaq {last.format()} vs {baseline} {b_last.format()}",
            note,
        ),
    ]


def check_learner_targets(
    cells: Sequence[Cell], paired: Sequence[PairedDiff], settings: dict[str, Any]
) -> list[TargetCheck]:
    """Issue "learner"'s targets for `humaq` at the last set, on every mission it ran:
    last ≤ first; ≥ target_reached_min reached; against phototaxis where phototaxis reaches
    the goal (≤ target_vs_phototaxis_max × its mean), against `fresh` paired by seed where
    phototaxis is trapped; and last ≤ target_last_over_first_max × first on the learning
    mission. Judged only with ≥ [targets] min_trials trials; the numbers are always shown."""
    camp, targets = settings["campaign"], settings["targets"]
    reached_min = float(camp["target_reached_min"])
    photo_max = float(camp["target_vs_phototaxis_max"])
    ratio_max = float(camp["target_last_over_first_max"])
    baseline = targets["baseline_method"]
    pct = _pct(float(camp["confidence"]))
    by_key = {(c.mission, c.method): c for c in cells}
    diffs = {(d.mission, d.method, d.set_index): d for d in paired}
    judged_missions = set(camp["learner_target_missions"])
    mine = [c for c in cells if c.method == REFERENCE_METHOD and c.mission in judged_missions]
    if not mine:
        return [TargetCheck("learner targets", None, "no `humaq` runs on a target mission")]
    checks: list[TargetCheck] = []
    for h in mine:
        m, k, name = h.mission, len(h.sets) - 1, h.last_name
        first, last = h.sets[0], h.sets[-1]
        note = _trials_note(h, int(targets["min_trials"]))
        if k == 0:
            checks.append(
                _check(f"{m}: humaq last set ≤ set A", None, "one set only: needs ≥ 2 sets")
            )
        else:
            checks.append(_check(
                f"{m}: humaq set {name} mean ≤ set A mean",
                last.updates.mean <= first.updates.mean,
                f"set A {first.format_updates()}, set {name} {last.format_updates()} updates",
                note,
            ))  # fmt: skip
        checks.append(_check(
            f"{m}: humaq reached the goal in ≥ {100 * reached_min:.0f}% of set {name}",
            last.success >= reached_min, f"{last.format_reached()} (Wilson {pct})", note,
        ))  # fmt: skip
        photo = by_key.get((m, PHOTOTAXIS_METHOD))
        if photo is None:
            checks.append(_check(f"{m}: humaq against phototaxis", None, "no phototaxis runs"))
        elif (p := photo.sets[min(k, len(photo.sets) - 1)]).success >= reached_min:
            limit = photo_max * p.updates.mean
            checks.append(_check(
                f"{m}: phototaxis reaches the goal, so humaq set {name} mean "
                f"≤ {photo_max:g} × phototaxis's",
                last.updates.mean <= limit,
                f"humaq {last.updates.format()} vs phototaxis {p.updates.format()} "
                f"(reached {p.format_reached()}): limit {limit:.1f}",
                note,
            ))  # fmt: skip
        else:  # trapped: humaq below `fresh`, paired by seed, the interval below 0
            title = (f"{m}: phototaxis trapped (reached {p.format_reached()}), so humaq below "
                     f"`{baseline}` at set {name}, paired by seed")  # fmt: skip
            d = diffs.get((m, baseline, k))
            if d is None or d.n == 0:
                why = f"no `{baseline}` runs paired with humaq at this set"
                checks.append(_check(title, None, why))
            else:
                significant = d.n >= 2 and d.mean < 0 and d.high < 0
                checks.append(_check(
                    title, significant,
                    f"humaq − {baseline} {d.format_diff()} updates, Wilcoxon p {d.format_p()}, "
                    f"{d.n} pairs{'' if significant else '; not significant'}",
                    note,
                ))  # fmt: skip
        if m == targets["learning_mission"]:
            ratio = h.last_over_first
            title = f"{m}: humaq set {name} ≤ {ratio_max:g} × set A"
            if ratio is None or math.isnan(ratio.value):
                why = "one set only: needs ≥ 2 sets" if ratio is None else ratio.format()
                checks.append(_check(title, None, why))
            else:
                checks.append(_check(
                    title, ratio.value <= ratio_max,
                    f"set A {first.updates.format()}, set {name} {last.updates.format()}: "
                    f"{name}/A {ratio.format()} (paired bootstrap {pct})",
                    note,
                ))  # fmt: skip
    return checks


# --- CSVs and --json --------------------------------------------------------------------------

UPDATES_COLUMNS = (
    "mission", "method", "set", "trials", "updates_mean", "updates_ci95", "updates_ci_low",
    "updates_ci_high", "updates_median", "update_limit", "censored_runs", "time_mean_s",
    "time_ci95_s", "success_rate", "reached", "runs", "success_ci_low", "success_ci_high",
    "contacts_mean",
)  # fmt: skip
PAIRED_COLUMNS = ("mission", "reference", "method", "set", "n_pairs", "diff_mean",
                  "diff_ci_low", "diff_ci_high", "wilcoxon_p", "note", "pairs_dropped")  # fmt: skip


def _set_rows(c: Cell) -> list[dict[str, Any]]:
    """updates_time.csv's rows of one cell (NaN where undefined)."""
    rows = []
    for k, s in enumerate(c.sets):
        low, high = s.updates.clipped(0.0, float(c.update_limit) if c.update_limit else math.inf)
        values = (c.mission, c.method, set_name(k), s.runs, s.updates.mean, s.updates.half_width,
                  low, high, s.median_updates, c.update_limit or None, s.censored, s.time_s.mean,
                  s.time_s.half_width, s.success, s.reached, s.runs, *s.success_ci,
                  s.contacts.mean)  # fmt: skip
        rows.append(dict(zip(UPDATES_COLUMNS, values, strict=True)))
    return rows


def _paired_row(d: PairedDiff) -> list[Any]:
    return [d.mission, d.reference, d.method, set_name(d.set_index), d.n, d.mean, d.low, d.high,
            d.wilcoxon_p, d.note, d.dropped]  # fmt: skip


def _missing(x: Any) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """A table; a missing or NaN number is an empty cell."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(["" if _missing(x) else x for x in row] for row in rows)


def write_csvs(
    cells: Sequence[Cell], out_dir: Path, paired: Sequence[PairedDiff] = ()
) -> list[Path]:
    """updates_time.csv (VII, X), q_changes.csv (VIII, IX, XI, XII), convergence.csv (XIII),
    paired.csv (reference − method per set, by seed) and last_over_first.csv (E/A ratios).
    Updates are effective (censored at the update limit); sets are named A, B, C…"""
    tables = {
        "updates_time.csv": (
            UPDATES_COLUMNS,
            [list(row.values()) for c in cells for row in _set_rows(c)],
        ),
        "q_changes.csv": (
            ("mission", "method", "agent", "set", "increased_mean", "increased_ci95",
             "decreased_mean", "decreased_ci95"),
            [[c.mission, c.method, a, set_name(k), s.q_increased[a].mean,
              s.q_increased[a].half_width, s.q_decreased[a].mean, s.q_decreased[a].half_width]
             for c in cells for k, s in enumerate(c.sets) for a in s.q_increased],
        ),
        "convergence.csv": (
            ("mission", "method", "set", "mu_of_mean_updates", "mu_per_trial_mean",
             "mu_per_trial_ci95", "mu_trials_defined"),
            [[c.mission, c.method, set_name(k), mu, iv.mean, iv.half_width, iv.n]
             for c in cells
             for k, (mu, iv) in enumerate(zip(c.speeds_of_mean, c.speeds_per_trial, strict=True))],
        ),
        "paired.csv": (
            (*PAIRED_COLUMNS[:-1], "pairs_dropped_seed_mismatch"),  # --json: pairs_dropped
            [_paired_row(d) for d in paired],
        ),
        "last_over_first.csv": (
            ("mission", "method", "first_set", "last_set", "trials", "ratio_of_means", "ci_low",
             "ci_high", "note"),
            [[c.mission, c.method, "A", c.last_name, r.n, r.value, r.low, r.high, r.note]
             for c in cells if (r := c.last_over_first) is not None],
        ),
    }  # fmt: skip
    for name, (header, rows) in tables.items():
        _write_csv(out_dir / name, header, rows)
    return [out_dir / name for name in tables]


def _json_value(x: Any) -> Any:
    return None if _missing(x) else x


def _method_json(cell: Cell) -> dict[str, Any]:
    """One mission × method of summary_json: lists with one entry per set."""
    rows = _set_rows(cell)

    def column(*keys: str) -> dict[str, list[Any]]:
        return {k: [_json_value(r[k]) for r in rows] for k in keys}

    ratio = cell.last_over_first
    return {
        "trials": cell.trials,
        "sets": len(cell.sets),
        "set_names": cell.set_names,
        "update_limit": cell.update_limit or None,
        **column("updates_mean", "updates_ci95", "updates_median", "censored_runs",
                 "time_mean_s", "time_ci95_s", "success_rate"),
        "success_ci": [[_json_value(r["success_ci_low"]), _json_value(r["success_ci_high"])]
                       for r in rows],
        **column("reached", "runs", "contacts_mean"),
        "last_over_first": None if ratio is None else {
            "value": _json_value(ratio.value), "ci_low": _json_value(ratio.low),
            "ci_high": _json_value(ratio.high), "trials": ratio.n, "note": ratio.note,
        },
    }  # fmt: skip


def summary_json(
    results: Sequence[RunResult],
    settings: dict[str, Any],
    pairs: Sequence[tuple[str, str]] | None = None,
    report: Path | None = None,
) -> dict[str, Any]:
    """The CLI's --json object, one entry per mission × method and no field repeated:

    {"confidence": 0.95, "reference": "humaq", "report": PATH,
     "missions": {MISSION: {"methods": {METHOD: {per-set lists, see _method_json}}}},
     "paired": [{"mission", "reference", "method", "set", "n_pairs", "diff_mean",
                 "diff_ci_low", "diff_ci_high", "wilcoxon_p", "note", "pairs_dropped"}, ...]}

    `pairs` picks and orders the (mission, method) entries (default: all, as found); the paired
    list compares humaq with every other picked method of the same mission. Updates are
    effective (unreached runs at the update limit); NaN becomes null."""
    camp = settings["campaign"]
    confidence = float(camp["confidence"])
    if pairs is None:
        pairs = list(by_cell(results))
    picked = set(pairs)
    chosen = [r for r in results if (r.mission, r.method) in picked]
    cells = {
        (c.mission, c.method): c
        for c in summarize(chosen, confidence, int(camp["bootstrap_resamples"]),
                           int(camp["bootstrap_seed"]))
    }  # fmt: skip
    missions: dict[str, Any] = {}
    for mission, method in pairs:
        if (mission, method) in cells:
            entry = missions.setdefault(mission, {"methods": {}})
            entry["methods"][method] = _method_json(cells[(mission, method)])
    paired = [
        dict(zip(PAIRED_COLUMNS, map(_json_value, _paired_row(d)), strict=True))
        for d in paired_comparisons(chosen, REFERENCE_METHOD, confidence)
    ]
    return {
        "confidence": confidence,
        "reference": REFERENCE_METHOD,
        "report": None if report is None else str(report),
        "missions": missions,
        "paired": paired,
    }


# --- report.md --------------------------------------------------------------------------------


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return [*lines, *("| " + " | ".join(row) + " |" for row in rows), ""]


def _set_header(n_sets: int, first: str = "") -> list[str]:
    return [first, *(f"Set {set_name(k)}" for k in range(n_sets))]


def _intro(cells: Sequence[Cell], confidence: float) -> list[str]:
    pct = f"{100 * confidence:g}%"
    limits = sorted({(c.mission, c.update_limit) for c in cells})
    unknown = [m for m, lim in limits if lim == 0]
    lines = [
        "# HuMAQ campaign report",
        "",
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
            f"No update limit is on record for {', '.join(unknown)} (results written before "
            "runs kept their limit): their unreached runs count at their own length.",
            "",
        ]
    return lines


def _targets_section(checks: Sequence[TargetCheck]) -> list[str]:
    verdicts = {True: "MET", False: "MISSED", None: "NOT JUDGED"}
    lines = [f"- **{verdicts[c.met]}** — {c.name}: {c.detail}" for c in checks]
    return ["## Targets", "", *lines, ""]


def _methods_section(cells: Sequence[Cell]) -> list[str]:
    """One row per mission × method: set A, the last set, and (≥ 2 sets) their ratio."""
    multi = any(len(c.sets) > 1 for c in cells)
    lasts = {c.last_name for c in cells}
    last = lasts.pop() if len(lasts) == 1 else "last"
    rows = []
    for c in cells:
        first, end = c.sets[0], c.sets[-1]
        row = [c.mission, method_label(c.method), str(c.trials)]
        if multi:
            tag = "" if last != "last" else f" ({c.last_name})"
            ratio = "–" if c.last_over_first is None else c.last_over_first.format()
            row += [first.format_updates(), end.format_updates() + tag, ratio]
        else:
            row.append(end.format_updates())
        rows.append([*row, end.time_s.format(0), end.format_reached(), end.contacts.format()])
    header = ["mission", "method", "trials", "updates A"]
    if multi:
        header += [f"updates {last}", f"{last}/A (bootstrap CI)"]
    header += [f"time {last} (s)", f"reached goal ({last})", f"contacts ({last})"]
    lines = ["## Method comparison", "", UPDATES_NOTE, ""]
    if not multi:
        lines += [ONE_SET_NOTE, ""]
    return lines + _md_table(header, rows)


def _paired_section(
    cells: Sequence[Cell], paired: Sequence[PairedDiff], settings: dict[str, Any]
) -> list[str]:
    """Per mission: every method at the reference's last set beside HuMAQ − method by seed;
    the same differences at every set; each method's last/first ratio."""
    camp = settings["campaign"]
    pct = f"{100 * float(camp['confidence']):g}%"
    intro = (
        "Every method meets the same worlds: trial t, set s has the same simulator and policy "
        "seeds for every method, so each trial is a pair. A difference is HuMAQ's effective "
        "updates minus the method's in the same trial and set (negative: HuMAQ needed fewer); "
        f"unreached runs count at the update limit. Shown: the mean difference with its {pct} t "
        "interval, and the two-sided Wilcoxon signed-rank p (zero differences dropped; 'n/a' "
        "with fewer than 2 pairs or when every difference is 0, e.g. set A of methods that "
        "start alike)."
    )
    if any(c.method == PAPER_METHOD for c in cells):
        intro += f" `{PAPER_METHOD}` is the paper's preset, compared like any other method."
    lines = [f"## Paired comparison (HuMAQ = `{REFERENCE_METHOD}` − each method, same seeds)",
             "", intro, ""]  # fmt: skip
    diffs = {(d.mission, d.method, d.set_index): d for d in paired}
    for m in sorted({c.mission for c in cells}):
        mine = [c for c in cells if c.mission == m]
        ref = next((c for c in mine if c.method == REFERENCE_METHOD), None)
        k = len(ref.sets) - 1 if ref is not None else max(len(c.sets) for c in mine) - 1
        last = set_name(k)
        rows = []
        for c in mine:
            s = c.sets[k] if k < len(c.sets) else None
            d = diffs.get((m, c.method, k))
            if c.method == REFERENCE_METHOD:
                diff, p, n = "—", "—", str(s.runs if s else 0)
            elif ref is None:
                diff, p, n = f"no `{REFERENCE_METHOD}` runs", "n/a", "0"
            elif d is None:
                diff, p, n = f"no set {last}", "n/a", "0"
            else:
                diff, p, n = d.format_diff(), d.format_p(), str(d.n)
                n += f" ({d.dropped} dropped: other seeds)" if d.dropped else ""
            rows.append([method_label(c.method), s.format_updates() if s else f"no set {last}",
                         s.format_reached() if s else "–", diff, p, n])  # fmt: skip
        lines += [f"### {m} — set {last}", ""]
        lines += _md_table(
            ["method", f"set {last} mean ± h (median)", f"reached (Wilson {pct} CI)",
             f"HuMAQ − method ({pct} CI)", "Wilcoxon p", "n pairs"],
            rows,
        )  # fmt: skip
        if ref is not None and len(ref.sets) > 1 and any(d.mission == m for d in paired):
            lines += [f"HuMAQ − method by set ({pct} CI; Wilcoxon p):", ""]
            lines += _md_table(
                _set_header(len(ref.sets), "method"),
                [[method_label(c.method),
                  *("–" if (d := diffs.get((m, c.method, j))) is None
                    else f"{d.format_diff()}; p {d.format_p()}" for j in range(len(ref.sets)))]
                 for c in mine if c.method != REFERENCE_METHOD],
            )  # fmt: skip
        ratios = [(c, c.last_over_first) for c in mine if c.last_over_first is not None]
        if not ratios:
            lines += [ONE_SET_NOTE, ""]
            continue
        lines += [
            f"Last set / set A, ratio of mean updates, paired bootstrap {pct} interval "
            f"(trials resampled with replacement, {int(camp['bootstrap_resamples'])} "
            f"resamples, numpy Generator seed {int(camp['bootstrap_seed'])}):",
            "",
        ]
        lines += _md_table(
            ["method", "set A mean", "last set mean", "last/A [CI]", "trials"],
            [[method_label(c.method), c.sets[0].updates.format(),
              f"{c.sets[-1].updates.format()} ({c.last_name})", r.format(), str(r.n)]
             for c, r in ratios],
        )  # fmt: skip
    return lines


def _updates_section(cells: Sequence[Cell]) -> list[str]:
    lines = [
        "## Updates and time to goal per set (Tables VII, X)",
        "",
        f"{UPDATES_NOTE} Time: as run (a run stopped early keeps its short time). Reached: "
        "runs at the goal, with the Wilson interval.",
        "",
    ]
    for c in cells:
        lines += [f"### {c.mission} — {method_label(c.method)} ({c.trials} trials)", ""]
        lines += _md_table(_set_header(len(c.sets)), [
            ["Updates", *(s.format_updates() for s in c.sets)],
            ["Time (s)", *(s.time_s.format(0) for s in c.sets)],
            ["Reached goal", *(s.format_reached() for s in c.sets)],
            ["Counted at the limit", *(str(s.censored) for s in c.sets)],
            ["Contacts", *(s.contacts.format() for s in c.sets)],
        ])  # fmt: skip
    return lines


def _q_section(cells: Sequence[Cell]) -> list[str]:
    lines = [
        "## Q entries changed vs the initial table, per agent (Tables VIII, IX, XI, XII)",
        "",
        "Cumulative: set k's final table compared with set A's initial table, as in the paper.",
        "",
    ]
    for c in cells:
        for a in c.sets[0].q_increased:
            lines += [f"### {c.mission} — {method_label(c.method)} — agent `{a}`", ""]
            lines += _md_table(_set_header(len(c.sets)), [
                ["Value increased", *(s.q_increased[a].format() for s in c.sets)],
                ["Value decreased", *(s.q_decreased[a].format() for s in c.sets)],
                ["Total change", *(s.q_total[a].format() for s in c.sets)],
            ])  # fmt: skip
    return lines


def _convergence_section(cells: Sequence[Cell]) -> list[str]:
    n = max(len(c.sets) for c in cells)
    rows = []
    for c in cells:
        label, pad = f"{c.mission} — {method_label(c.method)}", ["–"] * (n - len(c.sets))
        of_mean = ("–" if mu is None else f"{mu:.2f}" for mu in c.speeds_of_mean)
        rows.append([f"{label} (of mean)", *of_mean, *pad])
        rows.append([f"{label} (per trial)", *(iv.format(2) for iv in c.speeds_per_trial), *pad])
    return [
        "## Speed of convergence μ_k = |a_{k+1} − L| / |a_k − L| (Table XIII)",
        "",
        "On the mean updates per set (L = the best set's mean), and averaged over the trials "
        "where it is defined ('–': no next set, or a_k = L).",
        "",
        *_md_table(_set_header(n), rows),
    ]


def _hunger_section(results: Sequence[RunResult]) -> list[str]:
    """What the Hunger agent met and learned, wherever a battery ran low (Case I)."""
    lows = [(key, runs) for key, runs in sorted(by_cell(results).items())
            if any(r.low_battery_updates for r in runs)]  # fmt: skip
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
    header = ["set", "runs with low battery", "low-battery updates (mean)", "hunger shutdowns",
              "reached", "Q(low, continue)", "Q(low, shut down)"]  # fmt: skip
    for (mission, method), runs in lows:
        rows = []
        for s in sorted({r.set_index for r in runs}):
            rs = [r for r in runs if r.set_index == s]
            q = [r.hunger_low_q for r in rs if len(r.hunger_low_q) == 2]
            rows.append([
                set_name(s),
                f"{sum(1 for r in rs if r.low_battery_updates)}/{len(rs)}",
                f"{np.mean([r.low_battery_updates for r in rs]):.1f}",
                str(sum(r.end_reason == HUNGER_END for r in rs)),
                str(sum(r.reached_goal for r in rs)),
                *([f"{v:+.1f}" for v in np.mean(q, axis=0)] if q else ["–", "–"]),
            ])  # fmt: skip
        lines += [f"### {mission} — {method_label(method)}", "", *_md_table(header, rows), ""]
    return lines


def _shortfalls(cells: Sequence[Cell], checks: Sequence[TargetCheck]) -> list[str]:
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
    for c in cells:
        photo = by_key.get((c.mission, PHOTOTAXIS_METHOD))
        if c.method != REFERENCE_METHOD or photo is None:
            continue
        h_last, p_last = c.sets[-1].updates, photo.sets[-1].updates
        if p_last.mean <= h_last.mean:
            notes.append(
                f"- {c.mission}: hand-coded phototaxis needs {p_last.format()} updates against "
                f"HuMAQ's {h_last.format()} at the last set — on this layout the light leads "
                "straight to the goal, so learning only recovers what a greedy rule already "
                "does; the trap missions (a light seen past an obstacle) are where it must pay."
            )
    return ["## Where it falls short", "", *(notes or ["- nothing flagged."]), ""]


def _throughput_section(results: Sequence[RunResult], per_worker_target: float) -> list[str]:
    """Each run's simulated time over the wall time its worker spent on it."""
    rows = []
    for (mission, method), runs in sorted(by_cell(results).items()):
        rates = [r.sim_time_s / r.wall_s for r in runs if r.wall_s > 0]
        if rates:
            sim, wall = sum(r.sim_time_s for r in runs), sum(r.wall_s for r in runs)
            rows.append([mission, method, str(len(runs)), f"{sim:.0f}", f"{wall:.1f}",
                         f"{statistics.median(rates):.0f}", f"{min(rates):.0f}",
                         f"{max(rates):.0f}"])  # fmt: skip
    if not rows:
        return ["## Throughput", "", "- no run has a wall time on record.", ""]
    header = ["mission", "method", "runs", "simulated s", "wall s (in workers)",
              "sim-s per wall-s, median", "min", "max"]  # fmt: skip
    return [
        "## Throughput",
        "",
        f"Each run's simulated time over its worker's wall time for it (target: "
        f"{per_worker_target:g} per worker). The rate depends on the machine and its load: "
        "`bench/bench_throughput.py` measures it side by side with another tree.",
        "",
        *_md_table(header, rows),
    ]


def _settings_lines(out_dir: Path) -> list[str]:
    """Which settings are the learning core's defaults and which the campaign changed (read
    from the trial records: the settings file may have changed since)."""
    from companion.humaq.config import default_config_dict

    core = default_config_dict()
    lr, ex = core["learning"], core["exploration"]
    lines = [
        "## Settings",
        "",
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
    seen = set()
    for trial in sorted(Path(out_dir).glob("*/*/trial-*/trial.json")):
        mission, method = trial.parents[2].name, trial.parents[1].name
        if (mission, method) in seen:
            continue
        seen.add((mission, method))
        m = json.loads(trial.read_text())["spec"]["method_settings"]
        over = dict(m.get("humaq") or {})
        preset = over.pop("preset", "default")
        own = {k: v for k, v in m.items() if k not in ("humaq", "carry_over")}
        lines.append(
            f"- {mission} / `{method}`: HuMAQ preset `{preset}`; carry_over="
            f"{m.get('carry_over')}; core overrides {over or 'none'}; own "
            f"parameters {own or 'none'}"
        )
    return [*lines, ""]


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
    target = float(settings["targets"]["sim_s_per_wall_s_per_worker"])
    lines = [
        *_intro(cells, confidence),
        *_targets_section(checks),
        *_methods_section(cells),
        *_paired_section(cells, paired, settings),
        *_updates_section(cells),
        *_q_section(cells),
        *_convergence_section(cells),
        *_hunger_section(results),
        *_shortfalls(cells, checks),
        *_throughput_section(results, target),
        *_settings_lines(out_dir),
    ]
    if figures:
        lines += ["## Plots", "", *(f"![{p.stem}]({p.relative_to(out_dir)})" for p in figures), ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
