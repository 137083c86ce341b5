"""PNG figures like the paper's Figs. 10, 11 and 13, drawn headless (Agg) from report cells.

Fig. 10: updates, time to goal and the share of runs that reached it, per set (one line per
method; updates are effective: unreached runs count at the update limit).
Fig. 11: the goal-seeking agent's individual (per-set) change of Q entries.
Fig. 13: learning time per set for every method side by side (the paper: MC and DP against
HuMAQ).

The figures stay right at any size: constrained layout with titles wrapped to the figure's
width, error bars cut to what is possible (no fewer than 0 updates, no more than the update
limit, success rates within [0, 1]) and sets labelled A, B, C… as in the tables.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: campaigns run on servers and in CI

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from mission.metrics import Cell, set_name

DPI = 110  # readable in a markdown viewer, small files
TITLE_CHARS_PER_INCH = 11  # characters of a ~12 pt suptitle that fit in one inch of width
SUBTITLE_CHARS_PER_INCH = 13  # the same for a 10 pt panel title
PANEL_WIDTH_IN, PANEL_HEIGHT_IN = 3.4, 3.0  # one panel of a figure, inches
MAX_COLUMNS = 4  # Fig. 13 panels per row
DODGE = 0.04  # x shift between methods' markers (in sets): equal points stay visible


def wrap_title(text: str, width_in: float, chars_per_inch: float) -> str:
    """The title broken into lines that fit `width_in` inches (never cut off)."""
    return "\n".join(textwrap.wrap(text, max(10, int(width_in * chars_per_inch))))


def _bars(ax: plt.Axes, cell: Cell, y: np.ndarray, lo: np.ndarray, hi: np.ndarray,
          shift: float = 0.0) -> None:  # fmt: skip
    """Means with error bars from lo to hi (a NaN end draws no bar)."""
    err = np.vstack([np.nan_to_num(y - lo), np.nan_to_num(hi - y)]).clip(0.0, None)
    ax.errorbar(np.arange(len(y)) + shift, y, yerr=err, marker="o", capsize=3, label=cell.method)


def _interval_bars(
    ax: plt.Axes, cell: Cell, attr: str, highest: float = math.inf, shift: float = 0.0
) -> None:
    """The sets' `attr` intervals, cut to what the data can be: [0, highest]."""
    ivs = [getattr(s, attr) for s in cell.sets]
    lo, hi = np.array([iv.clipped(0.0, highest) for iv in ivs]).T
    _bars(ax, cell, np.array([iv.mean for iv in ivs]), lo, hi, shift)


def _set_axis(ax: plt.Axes, n_sets: int) -> None:
    ax.set_xticks(range(n_sets), [set_name(k) for k in range(n_sets)])
    ax.set_xlabel("set (tables carried over within a trial)")
    ax.grid(alpha=0.3)


def fig10_figure(cells: Sequence[Cell], mission: str, confidence: float = 0.95) -> Figure:
    """Updates, time and reached-goal share per set, every method on `mission`."""
    mine = [c for c in cells if c.mission == mission]
    width = 3 * PANEL_WIDTH_IN
    fig, (ax_u, ax_t, ax_s) = plt.subplots(
        1, 3, figsize=(width, PANEL_HEIGHT_IN + 0.6), layout="constrained"
    )
    for i, c in enumerate(mine):
        shift = DODGE * (i - (len(mine) - 1) / 2)
        _interval_bars(ax_u, c, "updates", float(c.update_limit or math.inf), shift)
        _interval_bars(ax_t, c, "time_s", shift=shift)
        lo, hi = np.array([s.success_ci for s in c.sets]).T
        _bars(ax_s, c, np.array([s.success for s in c.sets]), lo, hi, shift)
    n = max(len(c.sets) for c in mine)
    for ax, label in ((ax_u, "updates to goal (unreached: the limit)"),
                      (ax_t, "time (s, as run)"), (ax_s, "reached the goal")):  # fmt: skip
        _set_axis(ax, n)
        ax.set_ylabel(label)
    limit = max(c.update_limit for c in mine)
    if limit:
        ax_u.axhline(limit, color="grey", linestyle="--", linewidth=0.8, label="update limit")
        ax_u.set_ylim(0, 1.05 * limit)
    ax_t.set_ylim(bottom=0)
    ax_s.set_ylim(-0.02, 1.02)
    ax_u.legend(fontsize=8)
    pct = f"{100 * confidence:g}%"
    title = f"Fig. 10 — {mission}: mean ± {pct} CI over trials (reached: Wilson {pct} interval)"
    fig.suptitle(wrap_title(title, width, TITLE_CHARS_PER_INCH))
    return fig


def fig11_figure(cells: Sequence[Cell], mission: str, agent: str) -> Figure | None:
    """Individual change of Q entries per set (cumulative totals differenced), per method;
    None when no method on `mission` has that agent."""
    mine = [c for c in cells if c.mission == mission and agent in c.sets[0].q_increased]
    if not mine:
        return None
    width = 2 * PANEL_WIDTH_IN
    fig, ax = plt.subplots(figsize=(width, PANEL_HEIGHT_IN + 1.0), layout="constrained")
    for c in mine:
        totals = np.array([s.q_total[agent].mean for s in c.sets])
        ax.plot(range(len(totals)), np.diff(totals, prepend=0.0), marker="o", label=c.method)
    _set_axis(ax, max(len(c.sets) for c in mine))
    ax.set_ylabel(f"Q entries changed in the set ({agent})")
    ax.legend(fontsize=8)
    title = f"Fig. 11 — {mission}: per-set change of the {agent} agent's Q entries"
    ax.set_title(wrap_title(title, width, TITLE_CHARS_PER_INCH))
    return fig


def fig13_figure(cells: Sequence[Cell], mission: str) -> Figure:
    """Learning time per set, one panel per method (the paper's MC / DP comparison)."""
    mine = [c for c in cells if c.mission == mission]  # in the report's order
    cols = min(MAX_COLUMNS, len(mine))
    rows = -(-len(mine) // cols)
    width = PANEL_WIDTH_IN * cols
    fig, axes = plt.subplots(rows, cols, figsize=(width, PANEL_HEIGHT_IN * rows + 0.6),
                             squeeze=False, layout="constrained")  # fmt: skip
    top = max(s.time_s.clipped(0.0, math.inf)[1] for c in mine for s in c.sets)
    for ax, c in zip(axes.flat, mine, strict=False):
        _interval_bars(ax, c, "time_s")
        ax.set_title(wrap_title(c.method, PANEL_WIDTH_IN, SUBTITLE_CHARS_PER_INCH), fontsize=10)
        if top > 0:
            ax.set_ylim(0, 1.05 * top)
        _set_axis(ax, len(c.sets))
        ax.set_xlabel("set")
        ax.set_ylabel("time to goal (s)")
    for ax in list(axes.flat)[len(mine) :]:
        ax.set_visible(False)
    title = f"Fig. 13 — {mission}: learning time per set, by method"
    fig.suptitle(wrap_title(title, width, TITLE_CHARS_PER_INCH))
    return fig


def all_plots(
    cells: Sequence[Cell], out_dir: Path, goal_agent: str = "goal", confidence: float = 0.95
) -> list[Path]:
    """Every figure for every mission in `cells`, written under out_dir/plots/."""
    plot_dir = out_dir / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for mission in sorted({c.mission for c in cells}):
        figures = {
            "fig10": fig10_figure(cells, mission, confidence),
            "fig11": fig11_figure(cells, mission, goal_agent),
            "fig13": fig13_figure(cells, mission),
        }
        for name, fig in figures.items():
            if fig is not None:
                paths.append(plot_dir / f"{name}_{mission}.png")
                fig.savefig(paths[-1], dpi=DPI)
                plt.close(fig)
    return paths
