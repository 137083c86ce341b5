"""PNG figures like the paper's Figs. 10, 11 and 13, drawn headless (Agg) from report cells.

Fig. 10: updates and time to goal per set (one line per method, 95% error bars).
Fig. 11: the goal-seeking agent's individual (per-set) change of Q entries.
Fig. 13: learning time per iteration for every method side by side (the paper: MC and DP
against HuMAQ).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: campaigns run on servers and in CI

import matplotlib.pyplot as plt
import numpy as np

from mission.metrics import Cell, set_name

DPI = 110  # readable in a markdown viewer, small files


def _errorbar(ax: plt.Axes, cell: Cell, attr: str) -> None:
    ivs = [getattr(s, attr) for s in cell.sets]
    x = np.arange(len(ivs))
    y = np.array([iv.mean for iv in ivs])
    err = np.nan_to_num(np.array([iv.half_width for iv in ivs]))
    ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=cell.method)


def _set_axis(ax: plt.Axes, n_sets: int) -> None:
    ax.set_xticks(range(n_sets), [set_name(k) for k in range(n_sets)])
    ax.set_xlabel("set (tables carried over within a trial)")
    ax.grid(alpha=0.3)


def fig10(cells: Sequence[Cell], mission: str, path: Path) -> Path:
    """Updates (left) and time (right) to goal per set, every method on `mission`."""
    mine = [c for c in cells if c.mission == mission]
    fig, (ax_u, ax_t) = plt.subplots(1, 2, figsize=(10, 4))
    for c in mine:
        _errorbar(ax_u, c, "updates")
        _errorbar(ax_t, c, "time_s")
    n = max(len(c.sets) for c in mine)
    for ax, label in ((ax_u, "updates to goal"), (ax_t, "time to goal (s)")):
        _set_axis(ax, n)
        ax.set_ylabel(label)
    ax_u.legend(fontsize=8)
    fig.suptitle(f"Fig. 10 — {mission}: mean ± 95% CI over trials")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig11(cells: Sequence[Cell], mission: str, agent: str, path: Path) -> Path | None:
    """Individual change of Q entries per set (cumulative totals differenced), per method."""
    mine = [c for c in cells if c.mission == mission and agent in c.sets[0].q_increased]
    if not mine:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in mine:
        totals = np.array([s.q_total[agent].mean for s in c.sets])
        individual = np.diff(totals, prepend=0.0)
        ax.plot(range(len(totals)), individual, marker="o", label=c.method)
    _set_axis(ax, max(len(c.sets) for c in mine))
    ax.set_ylabel(f"Q entries changed in the set ({agent})")
    ax.legend(fontsize=8)
    ax.set_title(f"Fig. 11 — {mission}: per-set change of the {agent} agent's Q entries")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig13(cells: Sequence[Cell], mission: str, path: Path) -> Path:
    """Learning time vs iteration, one panel per method (the paper's MC / DP comparison)."""
    mine = sorted((c for c in cells if c.mission == mission), key=lambda c: c.method)
    cols = min(4, len(mine))
    rows = -(-len(mine) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.8 * rows), squeeze=False)
    top = max(s.time_s.mean + np.nan_to_num(s.time_s.half_width) for c in mine for s in c.sets)
    for ax, c in zip(axes.flat, mine, strict=False):
        _errorbar(ax, c, "time_s")
        ax.set_title(c.method, fontsize=10)
        ax.set_ylim(0, 1.05 * top)
        ax.set_xticks(range(len(c.sets)), [str(k + 1) for k in range(len(c.sets))])
        ax.set_xlabel("iteration (set)")
        ax.set_ylabel("time to goal (s)")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(mine) :]:
        ax.set_visible(False)
    fig.suptitle(f"Fig. 13 — {mission}: learning time per iteration, by method")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def all_plots(cells: Sequence[Cell], out_dir: Path, goal_agent: str = "goal") -> list[Path]:
    """Every figure for every mission in `cells`, written under out_dir/plots/."""
    plot_dir = out_dir / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for mission in sorted({c.mission for c in cells}):
        paths.append(fig10(cells, mission, plot_dir / f"fig10_{mission}.png"))
        p11 = fig11(cells, mission, goal_agent, plot_dir / f"fig11_{mission}.png")
        if p11 is not None:
            paths.append(p11)
        paths.append(fig13(cells, mission, plot_dir / f"fig13_{mission}.png"))
    return paths
