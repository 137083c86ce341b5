"""The agents' state encodings (paper Tables II, IV, V) and the repetition percept.

Goal-seeking: (b1, b2, b3, rep) with b1..b3 the sectors of the brightest, 2nd and 3rd
brightest light readings -> ((b1*8 + b2)*8 + b3)*2 + rep, 1024 states (combinations with
repeated sectors are never produced but keep the paper's numbering).
Obstacle-avoidance: (zone(range[b1]), zone(range[b2]), zone(range[b3]), rep) ->
((z1*5 + z2)*5 + z3)*2 + rep, 250 states.
Hunger: 0 battery fine, 1 battery low.

Ties between equal light readings go to the lower sector number, so a sweep always maps to
one state whatever the order it was taken in (sweeps alternate direction).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.humaq.config import HumaqConfig
from companion.humaq.types import N_SECTORS, Observation, Sweep

N_RANKED = 3  # the paper keeps the three brightest sectors
N_ZONES = 5  # Table IV
N_GOAL_STATES = N_SECTORS**N_RANKED * 2  # 1024
N_OBSTACLE_STATES = N_ZONES**N_RANKED * 2  # 250
N_HUNGER_STATES = 2


MAD_TO_SIGMA = 1.4826  # a normal distribution's sigma per median absolute deviation


def dark_margin_of(
    light: tuple[float, ...] | list[float], counts: float = 0.0, sigmas: float = 0.0
) -> float:
    """How far above the sweep's median a reading must be to count as lit: `counts`, or
    `sigmas` times the sweep's own noise (its median absolute deviation, as a sigma) if that
    is more. The noise differs sixfold between the terrains (1 count at night, 10 on
    laterite): a fixed margin either hides a faint lamp at night or lets noise light a
    sector by day."""
    if sigmas <= 0.0:
        return counts
    values = np.asarray(light, dtype=float)
    spread = MAD_TO_SIGMA * float(np.median(np.abs(values - np.median(values))))
    return max(counts, sigmas * spread)


def brightest_sectors(
    light: tuple[float, ...] | list[float], dark_margin: float = 0.0
) -> tuple[int, int, int]:
    """Sectors of the three brightest readings, brightest first; ties -> lower sector first.

    With `dark_margin` > 0, readings not above the sweep's median by more than the margin are
    dark: they rank after every lit sector, in sector order (defaults.toml [ranks])."""
    values = np.asarray(light, dtype=float)
    if values.shape != (N_SECTORS,):
        raise ValueError(f"expected {N_SECTORS} light readings (one per sector), got {len(values)}")
    if dark_margin > 0.0:
        values = np.where(lit_sectors(values, dark_margin), values, -np.inf)  # dark ones tie
    order = np.argsort(-values, kind="stable")  # stable: equal readings keep sector order
    return int(order[0]), int(order[1]), int(order[2])


def lit_sectors(
    light: tuple[float, ...] | list[float] | np.ndarray, dark_margin: float
) -> np.ndarray:
    """Which readings stand above the sweep's median by more than `dark_margin`."""
    values = np.asarray(light, dtype=float)
    return values > np.median(values) + dark_margin


def any_lit(light: tuple[float, ...] | list[float], dark_margin: float = 0.0) -> bool:
    """Whether some sector is lit (with no margin every sweep counts as lit: the paper ranks
    every sector)."""
    return dark_margin <= 0.0 or bool(lit_sectors(light, dark_margin).any())


def glimmer_sector(sweep: Sweep, previous: Sweep | None, counts: float) -> int | None:
    """The sector of a faint light that two sweeps agree on, or None.

    In a dark view (no sector above the dark margin) a far lamp may still be the brightest
    sector, sweep after sweep, where noise is brightest in a new direction each time. So the
    brightest sector counts when it points where the previous sweep's brightest pointed and
    the two readings stand above their sweeps' medians by more than `counts` together: two
    agreeing sweeps halve the noise one sweep is judged against (0 = never)."""
    if counts <= 0.0 or previous is None:
        return None
    here, before = (np.asarray(s.light, dtype=float) for s in (sweep, previous))
    sector, was = int(np.argmax(here)), int(np.argmax(before))
    if sector_toward(sweep.heading_deg, previous.heading_deg, was) != sector:
        return None
    excess = here[sector] - np.median(here) + before[was] - np.median(before)
    return sector if excess > counts else None


def goal_state(b1: int, b2: int, b3: int, rep: int) -> int:
    """Index of the goal-seeking state (Table II)."""
    for name, value in (("b1", b1), ("b2", b2), ("b3", b3)):
        if not 0 <= value < N_SECTORS:
            raise ValueError(f"{name} must be a sector 0..{N_SECTORS - 1}, got {value!r}")
    _check_rep(rep)
    return ((b1 * N_SECTORS + b2) * N_SECTORS + b3) * 2 + rep


def decode_goal_state(index: int) -> tuple[int, int, int, int]:
    """(b1, b2, b3, rep) of a goal-seeking state index."""
    if not 0 <= index < N_GOAL_STATES:
        raise ValueError(f"goal-seeking state must be 0..{N_GOAL_STATES - 1}, got {index!r}")
    rest, rep = divmod(index, 2)
    rest, b3 = divmod(rest, N_SECTORS)
    b1, b2 = divmod(rest, N_SECTORS)
    return b1, b2, b3, rep


def zone_of(range_cm: float, edges_cm: tuple[float, ...]) -> int:
    """Table IV zone of a distance; a reading on an edge belongs to the nearer zone."""
    return int(np.searchsorted(np.asarray(edges_cm), range_cm, side="left"))


def obstacle_state(z1: int, z2: int, z3: int, rep: int) -> int:
    """Index of the obstacle-avoidance state (Table V)."""
    for name, value in (("z1", z1), ("z2", z2), ("z3", z3)):
        if not 0 <= value < N_ZONES:
            raise ValueError(f"{name} must be a zone 0..{N_ZONES - 1}, got {value!r}")
    _check_rep(rep)
    return ((z1 * N_ZONES + z2) * N_ZONES + z3) * 2 + rep


def decode_obstacle_state(index: int) -> tuple[int, int, int, int]:
    """(z1, z2, z3, rep) of an obstacle-avoidance state index."""
    if not 0 <= index < N_OBSTACLE_STATES:
        raise ValueError(
            f"obstacle-avoidance state must be 0..{N_OBSTACLE_STATES - 1}, got {index!r}"
        )
    rest, rep = divmod(index, 2)
    rest, z3 = divmod(rest, N_ZONES)
    z1, z2 = divmod(rest, N_ZONES)
    return z1, z2, z3, rep


def n_goal_states(config: HumaqConfig) -> int:
    """Goal-seeking states: the paper's 1024, times the clearance classes of b1's range
    (`ranks.b1_clearance_edges_cm`; one class, the paper's table, when there are no edges)."""
    return N_GOAL_STATES * config.ranks.clearance_classes


def split_goal_state(index: int) -> tuple[int, int]:
    """(clearance class, the paper's state index 0..1023) of a goal-seeking state index."""
    if index < 0:
        raise ValueError(f"goal-seeking state must be >= 0, got {index!r}")
    return divmod(index, N_GOAL_STATES)


def hunger_state(battery_low: bool) -> int:
    """Hunger state: 0 battery above the threshold, 1 below."""
    return 1 if battery_low else 0


def _check_rep(rep: int) -> None:
    if rep not in (0, 1):
        raise ValueError(f"rep must be 0 or 1, got {rep!r}")


class RepetitionTracker:
    """Remembers the brightest reading of recent sweeps to detect a rover that is not getting
    anywhere (the paper's 4th percept: "five repeated readings")."""

    def __init__(self, window: int, tolerance: float) -> None:
        if window < 2:
            raise ValueError(f"repetition window must be >= 2 sweeps, got {window!r}")
        if tolerance < 0:
            raise ValueError(f"repetition tolerance must be >= 0, got {tolerance!r}")
        self._tolerance = tolerance
        self._recent: deque[float] = deque(maxlen=window)

    def push(self, brightest: float) -> int:
        """Add one sweep's brightest reading; 1 if the window is full and all lie within the
        tolerance of each other, else 0."""
        self._recent.append(float(brightest))
        return self.repeated()

    def repeated(self) -> int:
        """The percept for the readings pushed so far."""
        full = len(self._recent) == self._recent.maxlen
        return int(full and max(self._recent) - min(self._recent) <= self._tolerance)

    def reset(self) -> None:
        """Forget everything (a new run starts somewhere else)."""
        self._recent.clear()


@dataclass(frozen=True)
class Percepts:
    """Everything the agents read off one observation."""

    ranks: tuple[int, int, int]  # b1, b2, b3
    rep: int
    zones: tuple[int, int, int]  # zone of b1, b2, b3
    sector_zones: tuple[int, ...]  # zone of every sector (Rule I/II and the joint arbiters)
    goal: int
    obstacle: int
    hunger: int
    battery_low: bool
    battery_critical: bool
    # some sector reads above the dark margin (always, with the paper's margin of 0): with no
    # lit sector the goal state says nothing about where the goal is
    light_seen: bool = True
    # with no lit sector: the sector of a faint light two sweeps agree on (glimmer_sector)
    glimmer: int | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly view for the run log."""
        return {
            "ranks": list(self.ranks),
            "rep": self.rep,
            "zones": list(self.zones),
            "sector_zones": list(self.sector_zones),
            "states": {"goal": self.goal, "obstacle": self.obstacle, "hunger": self.hunger},
            "battery_low": self.battery_low,
            "battery_critical": self.battery_critical,
            "light_seen": self.light_seen,
            "glimmer": self.glimmer,
        }


def perceive(
    obs: Observation, rep: int, config: HumaqConfig, previous: Sweep | None = None
) -> Percepts:
    """The three agents' states for `obs`, given its repetition percept and the sweep before
    it (`previous`, for the glimmer of a dark view)."""
    sweep = obs.sweep
    if len(sweep.range_cm) != N_SECTORS:
        raise ValueError(
            f"expected {N_SECTORS} range readings (one per sector), got {len(sweep.range_cm)}"
        )
    margin = dark_margin_of(
        sweep.light, config.ranks.dark_margin_counts, config.ranks.dark_margin_sigmas
    )
    ranks = brightest_sectors(sweep.light, margin)
    edges = config.zones.edges_cm
    sector_zones = tuple(zone_of(r, edges) for r in sweep.range_cm)
    zones = (sector_zones[ranks[0]], sector_zones[ranks[1]], sector_zones[ranks[2]])
    clearance = zone_of(sweep.range_cm[ranks[0]], config.ranks.b1_clearance_edges_cm)
    light_seen = any_lit(sweep.light, margin)
    glimmer = None if light_seen else glimmer_sector(sweep, previous, config.ranks.glimmer_counts)
    return Percepts(
        ranks=ranks,
        rep=rep,
        zones=zones,
        sector_zones=sector_zones,
        goal=goal_state(*ranks, rep) + N_GOAL_STATES * clearance,
        obstacle=obstacle_state(*zones, rep),
        hunger=hunger_state(obs.battery_low),
        battery_low=obs.battery_low,
        battery_critical=obs.battery_critical,
        light_seen=light_seen,
        glimmer=glimmer,
    )


def sector_toward(heading_deg: float, from_heading_deg: float, sector: int) -> int:
    """The sector of a sweep taken at `heading_deg` that points where sector `sector` of a
    sweep taken at `from_heading_deg` pointed (both relative to the bow at their time)."""
    absolute = from_heading_deg + sector * (360.0 / N_SECTORS)
    relative = (absolute - heading_deg) % 360.0
    return round(relative / (360.0 / N_SECTORS)) % N_SECTORS
