"""The hand-coded baseline: drive toward the brightest sector that is not blocked.

No learning at all: if a greedy light-follower reaches the goal as fast as HuMAQ does, the
mission does not need learning. "Blocked" (zone 0) and the speed cap per zone are HuMAQ's own
(Rule I, Rule II), so the only difference is the missing tables.
"""

from __future__ import annotations

import numpy as np

from companion.humaq.config import HumaqConfig
from companion.humaq.states import Percepts
from companion.humaq.types import Observation
from mission.methods.base import BaselinePolicy, Choice


def check_speed_level(config: HumaqConfig, speed_level: int, what: str) -> int:
    """A configured speed level (Table VI), or a clear error."""
    levels = len(config.speed.levels_rpm)
    if not 0 <= speed_level < levels:
        raise ValueError(f"{what}: expected 0..{levels - 1}, got {speed_level!r}")
    return int(speed_level)


class Phototaxis(BaselinePolicy):
    """Brightest sector beyond zone 0 (all 8 in brightness order), at a safe speed level."""

    def __init__(self, config: HumaqConfig, seed: int, speed_level: int) -> None:
        super().__init__(config, seed)
        self.speed_level = check_speed_level(config, speed_level, "phototaxis speed_level")

    def choose(self, obs: Observation, percepts: Percepts) -> Choice:
        for sector in np.argsort(-np.asarray(obs.sweep.light, dtype=float), kind="stable"):
            zone = percepts.sector_zones[sector]
            if zone > 0:
                speed = min(self.speed_level, self.config.zones.speed_cap_by_zone[zone])
                return Choice(int(sector), speed, info={"rule": "brightest unblocked sector"})
        return Choice(None, 0, info={"rule": "every sector blocked: stand still"})
