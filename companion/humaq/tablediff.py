"""How a policy's tables moved away from an earlier state (paper Tables VIII, IX, XI, XII).

The paper counts, per agent, the Q entries whose value increased or decreased relative to
set A's initial table; campaigns compare every set's final state against that one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class TableChange:
    """Counts of one agent's entries relative to a reference table."""

    increased: int
    decreased: int
    unchanged: int
    visited: int  # entries updated at least once since the reference (visit count grew)

    @property
    def total_changed(self) -> int:
        """The paper's "Total Change": increased + decreased."""
        return self.increased + self.decreased


def table_changes(reference: dict[str, Any], current: dict[str, Any]) -> dict[str, TableChange]:
    """Per agent, entries of `current` above / below / equal to `reference` (two state dicts
    of the same policy shape, e.g. set A's initial state and set E's final state)."""
    changes = {}
    ref_agents, cur_agents = reference["agents"], current["agents"]
    if set(ref_agents) != set(cur_agents):
        raise ValueError(
            f"cannot compare tables of agents {sorted(ref_agents)} with {sorted(cur_agents)}"
        )
    for name in ref_agents:
        before, after = np.asarray(ref_agents[name]["q"]), np.asarray(cur_agents[name]["q"])
        if before.shape != after.shape:
            raise ValueError(
                f"agent {name!r}: reference table is {before.shape}, current is {after.shape}"
            )
        visits = np.asarray(cur_agents[name]["visits"]) - np.asarray(ref_agents[name]["visits"])
        changes[name] = TableChange(
            increased=int((after > before).sum()),
            decreased=int((after < before).sum()),
            unchanged=int((after == before).sum()),
            visited=int((visits > 0).sum()),
        )
    return changes
