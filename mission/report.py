"""The paper's tables from campaign results: DIR/report.md and one CSV per table.

Every number is computed from the run results under DIR (results.jsonl of each mission ×
method), never typed in. Runs that did not reach the goal count with the updates and time they
used up to their limit (a censored value: the mean is then a lower bound of the true cost) and
the success rate beside each mean says how many did.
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

from mission.metrics import Cell, Interval, intervals_apart, set_name, summarize
from mission.plots import all_plots
from mission.runner import RunResult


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
    humaq = by_key.get((mission, "humaq"))
    checks: list[TargetCheck] = []
    if humaq is None:
        return [TargetCheck("learning", None, f"no `humaq` runs on `{mission}` in this report")]
    first, last = humaq.sets[0].updates, humaq.sets[-1].updates
    ratio = last.mean / first.mean if first.mean else math.nan
    enough = humaq.trials >= min_trials
    note = "" if enough else f" (only {humaq.trials} trials; the target asks for ≥ {min_trials})"
    checks.append(
        TargetCheck(
            f"{mission}: humaq set {set_name(len(humaq.sets) - 1)} ≤ {ratio_max} × set A",
            (ratio <= ratio_max) if enough else None,
            f"set A {first.format()} updates, set {set_name(len(humaq.sets) - 1)} "
            f"{last.format()}: ratio {ratio:.2f}{note}",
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


def write_csvs(cells: Sequence[Cell], out_dir: Path) -> list[Path]:
    """updates_time.csv (VII, X), q_changes.csv (VIII, IX, XI, XII), convergence.csv (XIII)."""
    paths = [out_dir / n for n in ("updates_time.csv", "q_changes.csv", "convergence.csv")]
    _write_csv(
        paths[0],
        ["mission", "method", "set", "trials", "updates_mean", "updates_ci95", "time_mean_s",
         "time_ci95_s", "success_rate", "contacts_mean"],
        (
            [c.mission, c.method, set_name(k), s.updates.n, s.updates.mean, _ci(s.updates),
             s.time_s.mean, _ci(s.time_s), s.success, s.contacts.mean]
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
    return paths


def _updates_section(cells: Sequence[Cell]) -> list[str]:
    lines = ["## Updates and time to goal per set (Tables VII, X)", ""]
    for c in cells:
        names = [set_name(k) for k in range(len(c.sets))]
        lines += [f"### {c.mission} — {c.method} ({c.trials} trials)", ""]
        lines += _md_table(
            ["", *(f"Set {n}" for n in names)],
            [
                ["Updates", *(s.updates.format() for s in c.sets)],
                ["Time (s)", *(s.time_s.format(0) for s in c.sets)],
                ["Reached goal", *(f"{100 * s.success:.0f}%" for s in c.sets)],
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
            lines += [f"### {c.mission} — {c.method} — agent `{a}`", ""]
            lines += _md_table(
                ["", *(f"Set {set_name(k)}" for k in range(len(c.sets)))],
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
        rows.append([f"{c.mission} — {c.method} (of mean)", *map(_fmt_speed, c.speeds_of_mean)])
        rows.append(
            [f"{c.mission} — {c.method} (per trial)", *(iv.format(2) for iv in c.speeds_per_trial)]
        )
    return lines + _md_table(["", *(f"Set {set_name(k)}" for k in range(n))], rows)


def _methods_section(cells: Sequence[Cell]) -> list[str]:
    lines = ["## Method comparison", ""]
    rows = []
    for c in sorted(cells, key=lambda c: (c.mission, c.method)):
        first, last = c.sets[0], c.sets[-1]
        ratio = last.updates.mean / first.updates.mean if first.updates.mean else math.nan
        rows.append(
            [c.mission, c.method, str(c.trials), first.updates.format(), last.updates.format(),
             f"{ratio:.2f}", last.time_s.format(0), f"{100 * last.success:.0f}%",
             last.contacts.format()]
        )  # fmt: skip
    header = ["mission", "method", "trials", "updates A", "updates last", "last/A",
              "time last (s)", "reached goal (last)", "contacts (last)"]  # fmt: skip
    return lines + _md_table(header, rows)


def _targets_section(checks: Sequence[TargetCheck]) -> list[str]:
    lines = ["## Targets", ""]
    for chk in checks:
        verdict = {True: "MET", False: "FALLS SHORT", None: "NOT JUDGED"}[chk.met]
        lines.append(f"- **{verdict}** — {chk.name}: {chk.detail}")
    return [*lines, ""]


def _throughput_section(results: Sequence[RunResult], per_worker_target: float) -> list[str]:
    """How fast the runs went: each run's simulated time over the wall time its worker
    spent on it. The rate depends on the machine, its load and the build (plain Python or
    the compiled build, and the CPython): bench/bench_throughput.py compares those."""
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
        f"{per_worker_target:g} per worker). The rate depends on the machine, its load and "
        "the build: `bench/bench_throughput.py` compares builds side by side.",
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
                "runs reached the goal (failed runs count at their limit)."
            )
        if len(c.sets) > 1 and not (last.updates.mean < first.updates.mean):
            notes.append(
                f"- {c.mission} / {c.method}: no improvement from set A to the last set "
                f"({first.updates.format()} → {last.updates.format()} updates)."
            )
    by_key = {(c.mission, c.method): c for c in cells}
    for (mission, method), c in by_key.items():
        photo = by_key.get((mission, "phototaxis"))
        if method != "humaq" or photo is None:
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
) -> str:
    """The whole report.md text."""
    lines = ["# HuMAQ campaign report", ""]
    lines += [
        "Mean ± 95% t-interval half-width over trials. Success is judged by ground truth "
        "(distance to the lamp ≤ the mission's goal radius).",
        "",
    ]
    lines += _targets_section(checks)
    lines += _methods_section(cells)
    lines += _updates_section(cells)
    lines += _q_section(cells)
    lines += _convergence_section(cells)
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
        "Learning core defaults now (companion/humaq/defaults.toml, the core engineer's): "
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
        over = m.get("humaq") or {}
        own = {k: v for k, v in m.items() if k not in ("humaq", "carry_over")}
        lines.append(
            f"- {mission} / `{method}`: carry_over={m.get('carry_over')}; core overrides "
            f"{over if over else 'none'}; own parameters {own if own else 'none'}"
        )
    return lines


def build_report(
    out_dir: Path, results: Sequence[RunResult], settings: dict[str, Any], plots: bool = True
) -> Path:
    """Write DIR/report.md, the CSVs and (optionally) the PNG plots; return report.md."""
    out_dir = Path(out_dir)
    confidence = float(settings["campaign"]["confidence"])
    order = {m: i for i, m in enumerate(settings["campaign"]["all_methods"])}
    cells = sorted(
        summarize(results, confidence), key=lambda c: (c.mission, order.get(c.method, 99))
    )
    checks = check_learning_targets(cells, settings["targets"])
    write_csvs(cells, out_dir)
    figures = all_plots(cells, out_dir) if plots else []
    throughput = _throughput_section(
        results, float(settings["targets"]["sim_s_per_wall_s_per_worker"])
    )
    text = render_report(cells, checks, _settings_lines(out_dir), figures, out_dir, throughput)
    path = out_dir / "report.md"
    path.write_text(text, encoding="utf-8")
    return path
