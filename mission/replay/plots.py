"""`humaq replay --plot DIR`: trajectory, light and range per update, Q changes per agent.

Figures are drawn on matplotlib `Figure` objects (Agg canvas, no pyplot state), so plotting
works headless on a laptop or a CI machine and never touches a display.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Polygon, Rectangle

if TYPE_CHECKING:
    from mission.replay.run import ReplayResult
    from mission.replay.settings import PlotSettings
    from sitl.missions import Mission

AGENT_ORDER = ("hunger", "obstacle", "goal")


def _figure(settings: PlotSettings, rows: int = 1, cols: int = 1) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=settings.figsize, dpi=settings.dpi, layout="constrained")
    return fig, np.atleast_1d(fig.subplots(rows, cols))


def draw_mission(ax: Any, mission: Mission) -> None:
    """Arena, obstacles, lamps and their goal radius in the map frame (east right, north up);
    also the env's top view (`mission.gym.render`)."""
    from sitl.world import Box, Circle, Wall

    a = mission.arena
    ax.add_patch(Rectangle((a.y_min, a.x_min), a.y_max - a.y_min, a.x_max - a.x_min,
                           fill=False, edgecolor="0.3", linewidth=1.5, label="arena"))  # fmt: skip
    for ob in mission.obstacles:
        if isinstance(ob, Circle):
            ax.add_patch(CirclePatch((ob.y, ob.x), ob.radius, color="0.45"))
        elif isinstance(ob, Box):
            ax.add_patch(Polygon([(y, x) for x, y in ob.corners()], closed=True, color="0.45"))
        elif isinstance(ob, Wall):
            style = ":" if ob.transparent else "-"
            ax.plot([ob.y1, ob.y2], [ob.x1, ob.x2], style, color="0.2", linewidth=2)
    for lamp in mission.lamps:
        ax.plot(lamp.y, lamp.x, marker="*", markersize=16, color="gold",
                markeredgecolor="darkorange", linestyle="none", label="lamp")  # fmt: skip
        ax.add_patch(CirclePatch((lamp.y, lamp.x), mission.goal.radius_m, fill=False,
                                 linestyle="--", edgecolor="darkorange"))  # fmt: skip


def plot_trajectory(
    result: ReplayResult, path: Path, settings: PlotSettings, mission: Mission | None = None
) -> None:
    tel = result.telemetry
    fig, axes = _figure(settings)
    ax = axes[0]
    if mission is not None:
        draw_mission(ax, mission)
    if tel.positions:
        xs = np.array([p[1] for p in tel.positions])
        ys = np.array([p[2] for p in tel.positions])
        ax.plot(ys, xs, color="tab:blue", linewidth=1.2, label="rover")
        ax.plot(ys[0], xs[0], "o", color="tab:green", label="start")
        ax.plot(ys[-1], xs[-1], "s", color="tab:red", label="end")
    frame = (
        "LOCAL_POSITION_NED" if tel.positions_source == "LOCAL_POSITION_NED" else "from first fix"
    )
    ax.set_xlabel(f"east (m, {frame})")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    title = f"trajectory: {len(tel.positions)} positions"
    if mission is not None:
        title += f", mission {mission.name}"
    ax.set_title(title)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), loc="best", fontsize="small")
    fig.savefig(path)


def _sweep_matrix(result: ReplayResult) -> tuple[np.ndarray, np.ndarray, str]:
    """Light and range per update (rows) and sector, or per sweep seen when not re-run."""
    if result.steps:
        sweeps, what = [s.obs.sweep for s in result.steps], "update"
    else:
        sweeps, what = result.telemetry.sweeps, "sweep seen in the log"
    light, rng = ([[np.nan if v is None else v for v in getattr(s, name)] for s in sweeps]
                  for name in ("light", "range_cm"))  # fmt: skip
    return np.array(light, dtype=float), np.array(rng, dtype=float), what


def plot_sweeps(result: ReplayResult, path: Path, settings: PlotSettings) -> None:
    """Light and range per sector (columns) for each update (rows), as two heat maps."""
    light, rng, what = _sweep_matrix(result)
    fig, axes = _figure(settings, 1, 2)
    for ax, data, label, cmap in (
        (axes[0], light, "light (counts)", "inferno"),
        (axes[1], rng, "range (cm)", "viridis"),
    ):
        if data.size == 0:
            ax.text(0.5, 0.5, "no sweeps", ha="center", va="center", transform=ax.transAxes)
        else:
            extent = (-0.5, data.shape[1] - 0.5, data.shape[0] + 0.5, 0.5)
            im = ax.imshow(data, aspect="auto", cmap=cmap, interpolation="nearest", extent=extent)
            fig.colorbar(im, ax=ax, label=label)
        ax.set_xlabel("sector (x45 deg clockwise from the bow)")
        ax.set_ylabel(what)
        ax.set_title(label)
    fig.savefig(path)


def plot_q_changes(result: ReplayResult, path: Path, settings: PlotSettings) -> None:
    """Per agent: the summed |ΔQ| of each update, and how many entries stand above / below
    their value at the start of the run (the paper's Tables VIII-IX measure, as it grows)."""
    fig, axes = _figure(settings, 2, 1)
    updates = [s.record.index for s in result.steps]
    for k, name in enumerate(AGENT_ORDER):
        color = f"C{k}"
        start: dict[tuple[int, int], float] = {}
        now: dict[tuple[int, int], float] = {}
        deltas, above, below = [], [], []
        for s in result.steps:
            changes = s.record.q_changes.get(name, [])
            deltas.append(sum(abs(new - old) for _state, _action, old, new in changes))
            for state, action, old, new in changes:
                start.setdefault((state, action), old)
                now[(state, action)] = new
            above.append(sum(1 for key, v in now.items() if v > start[key]))
            below.append(sum(1 for key, v in now.items() if v < start[key]))
        if updates:
            axes[0].plot(updates, deltas, marker=".", color=color, label=name)
            axes[1].plot(updates, above, color=color, label=f"{name} increased")
            axes[1].plot(updates, below, color=color, linestyle="--", label=f"{name} decreased")
    axes[0].set_ylabel("|ΔQ| per update")
    axes[1].set_ylabel("Q entries vs run start")
    axes[1].set_xlabel("update")
    for ax in axes:
        if updates:
            ax.legend(loc="best", fontsize="small")
        else:
            ax.text(0.5, 0.5, "no updates replayed", ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
    axes[0].set_title("Q changes per agent")
    fig.savefig(path)


def write_plots(
    result: ReplayResult, out_dir: Path, settings: PlotSettings, mission: Mission | None = None
) -> Sequence[Path]:
    """All replay figures into `out_dir` (created); returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "trajectory.png", out_dir / "sweeps.png", out_dir / "q_changes.png"]
    plot_trajectory(result, paths[0], settings, mission)
    plot_sweeps(result, paths[1], settings)
    plot_q_changes(result, paths[2], settings)
    return paths
