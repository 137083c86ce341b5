"""Frames for `render()`: a text line per step, or a top view of the world (matplotlib, Agg).

Imported only when rendering, so training without frames never loads matplotlib.
"""

from __future__ import annotations

import math

import numpy as np

from companion.humaq.types import N_SECTORS, Observation
from mission.gym.spaces import ActionSet
from sitl.missions import Mission

DPI = 100  # figure size in pixels = inches x DPI


def text_frame(
    obs: Observation,
    updates: int,
    action: int | None,
    reward: float,
    actions: ActionSet,
    distance_m: float | None,
) -> str:
    """One line: the update, the sweep (light and range per sector), action, reward, truth."""
    s = obs.sweep
    light = " ".join(f"{x:4.0f}" for x in s.light)
    rng = " ".join(f"{x:3.0f}" for x in s.range_cm)
    batt = "?" if obs.battery_v is None else f"{obs.battery_v:.2f}V"
    did = "-" if action is None else actions.describe(action)
    dist = "" if distance_m is None else f" lamp={distance_m:.2f}m"
    return (
        f"update {updates:3d} t={s.time_s:7.1f}s hdg={s.heading_deg:5.1f} batt={batt} "
        f"light[{light}] range[{rng}] | {did} reward={reward:+.1f}{dist}\n"
    )


def top_view(
    mission: Mission | None,
    trajectory: list[tuple[float, float]],
    obs: Observation,
    range_max_cm: float,
    size_px: tuple[int, int],
) -> np.ndarray:
    """An RGB image (height, width, 3, uint8): arena, obstacles, lamps and the goal radius,
    the ground-truth track and the last sweep's range rays (brighter = more light). Without
    a mission (a real link) only the sweep is drawn, around the origin."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from mission.replay.plots import draw_mission

    width, height = size_px
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    canvas = FigureCanvasAgg(fig)  # no pyplot: no global figure state, no GUI backend
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.96))
    ax.set_aspect("equal")
    ax.axis("off")
    # plotted with east (y) to the right and north (x) up, as on a map
    here = trajectory[-1] if trajectory else (0.0, 0.0)
    if mission is not None:
        draw_mission(ax, mission)
        a = mission.arena
        ax.set_xlim(a.y_min - 0.2, a.y_max + 0.2)
        ax.set_ylim(a.x_min - 0.2, a.x_max + 0.2)
        if trajectory:
            xs, ys = zip(*trajectory, strict=True)
            ax.plot(ys, xs, "-", color="tab:blue", lw=1)
    else:
        reach = range_max_cm / 100.0
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
    s = obs.sweep
    light = np.asarray(s.light, dtype=float)
    top = max(float(light.max()), 1.0)
    for k in range(N_SECTORS):
        bearing = math.radians(s.heading_deg + k * 360.0 / N_SECTORS)
        r = min(s.range_cm[k], range_max_cm) / 100.0
        dx, dy = r * math.cos(bearing), r * math.sin(bearing)
        ax.plot([here[1], here[1] + dy], [here[0], here[0] + dx], "-",
                color=(1.0, 0.6 * light[k] / top, 0.0), lw=1 + 2 * light[k] / top)  # fmt: skip
    ax.plot([here[1]], [here[0]], "s", color="tab:blue", ms=6)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3]
    return np.ascontiguousarray(image)
