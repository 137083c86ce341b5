"""The learning core's `HuMAQ` as a campaign method, remembering its initial tables.

`humaq`, `fresh`, `sumq` and `wlearning` are all the core's policy; they differ in the
arbiter (a core config override) and in whether the campaign carries the state over between
sets. Subclassing adds only what a campaign needs on top: the tables at creation, so Tables
VIII-XII can compare every set's final tables with set A's initial ones.
"""

from __future__ import annotations

import numpy as np

from companion.humaq.config import HumaqConfig
from companion.humaq.learner import HuMAQ


class TrackedHuMAQ(HuMAQ):
    """The core's HuMAQ policy, unchanged, plus `q_pairs()` for the Q-change tables."""

    def __init__(self, config: HumaqConfig, seed: int) -> None:
        super().__init__(config, np.random.default_rng(int(seed)))
        self._initial = self.tables()

    def q_pairs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """agent -> (table when this policy was created, table now)."""
        now = self.tables()
        return {name: (self._initial[name], now[name]) for name in now}
