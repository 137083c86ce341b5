"""Terrain profiles: the six environments of the paper's experiments (sitl/environments/*.toml).

A terrain is what changes between the paper's sets besides the layout: how much speed and turn
the wheels lose, how much the heading wanders, how bright the background is and how noisy
the two sensors are.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from typing import Any


class EnvironmentError_(ValueError):
    """A terrain table is malformed (raised through MissionError by the mission loader)."""


@dataclass(frozen=True)
class Terrain:
    """What one of the paper's environments does to the rover and its sensors."""

    name: str
    description: str
    traction: float  # fraction of commanded speed achieved (speed loss), 0 < t <= 1
    turn_traction: float  # fraction of commanded turn rate achieved
    heading_noise_dps: float  # heading random walk, deg / sqrt(s), while moving or turning
    ambient_counts: float  # light sensor background (10-bit counts)
    light_noise_counts: float  # light sensor noise, 1 sigma
    range_noise_cm: float  # rangefinder noise, 1 sigma
    range_dropout: float  # probability that a ping returns no echo


_RANGES: dict[str, tuple[float, float]] = {
    "traction": (0.05, 1.0),
    "turn_traction": (0.05, 1.0),
    "heading_noise_dps": (0.0, 90.0),
    "ambient_counts": (0.0, 1023.0),
    "light_noise_counts": (0.0, 1023.0),
    "range_noise_cm": (0.0, 255.0),
    "range_dropout": (0.0, 1.0),
}


def terrain_from_table(table: dict[str, Any], where: str) -> Terrain:
    """Build and check a Terrain; errors name `where`, the key and the expected value."""
    names = [f.name for f in fields(Terrain)]
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise EnvironmentError_(f"{where}: unknown key(s) {unknown}; expected {names}")
    missing = [n for n in names if n not in table]
    if missing:
        raise EnvironmentError_(f"{where}: missing key(s) {missing}")
    values: dict[str, Any] = {}
    for n in names:
        v = table[n]
        if n in ("name", "description"):
            if not isinstance(v, str):
                raise EnvironmentError_(f"{where}.{n}: expected a string, got {v!r}")
            values[n] = v
            continue
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise EnvironmentError_(f"{where}.{n}: expected a number, got {v!r}")
        lo, hi = _RANGES[n]
        if not lo <= v <= hi:
            raise EnvironmentError_(f"{where}.{n}: expected {lo}..{hi}, got {v}")
        values[n] = float(v)
    return Terrain(**values)


def list_environments() -> list[str]:
    """Names of the embedded terrains."""
    folder = resources.files("sitl").joinpath("environments")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_environment(name: str) -> Terrain:
    """An embedded terrain by name."""
    folder = resources.files("sitl").joinpath("environments")
    res = folder.joinpath(f"{name}.toml")
    if not res.is_file():
        raise EnvironmentError_(
            f"environment {name!r}: not embedded; expected one of {list_environments()}"
        )
    return terrain_from_table(tomllib.loads(res.read_text(encoding="utf-8")), f"{name}.toml")
