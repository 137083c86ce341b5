"""Terrain profiles: the six environments of the paper's experiments (sitl/environments/*.toml).

A terrain is what changes between the paper's sets besides the layout: how much speed and turn
the wheels lose, how much the heading wanders, how bright the background is and how noisy
the two sensors are.
"""

from __future__ import annotations

from importlib import resources
from typing import Annotated, Any

from msgspec import Meta

import tomlconf
from tomlconf import Fraction, Section

Traction = Annotated[float, Meta(ge=0.05, le=1.0)]
Counts = Annotated[float, Meta(ge=0.0, le=1023.0)]  # 10-bit light sensor


class EnvironmentError_(tomlconf.ConfigError):
    """A terrain table is malformed (raised through MissionError by the mission loader)."""


class Terrain(Section):
    """What one of the paper's environments does to the rover and its sensors."""

    name: str
    description: str
    traction: Traction  # fraction of commanded speed achieved (speed loss), 0 < t <= 1
    turn_traction: Traction  # fraction of commanded turn rate achieved
    heading_noise_dps: Annotated[float, Meta(ge=0.0, le=90.0)]  # heading random walk, deg/sqrt(s)
    ambient_counts: Counts  # light sensor background (10-bit counts)
    light_noise_counts: Counts  # light sensor noise, 1 sigma
    range_noise_cm: Annotated[float, Meta(ge=0.0, le=255.0)]  # rangefinder noise, 1 sigma
    range_dropout: Fraction  # probability a ping returns no echo


def list_environments() -> list[str]:
    """Names of the embedded terrains."""
    folder = resources.files("sitl").joinpath("environments")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def environment_table(name: str) -> dict[str, Any]:
    """An embedded terrain's table, by name."""
    names = list_environments()
    if name not in names:
        choices = ", ".join(map(repr, names))
        raise EnvironmentError_(f"environment: expected one of {choices}, got {name!r}")
    return tomlconf.packaged("sitl", f"environments/{name}.toml")


def load_environment(name: str) -> Terrain:
    """An embedded terrain by name."""
    return tomlconf.build(Terrain, [(f"{name}.toml", environment_table(name))], EnvironmentError_)
