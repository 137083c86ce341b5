"""One run, simulator and companion in one process on the virtual clock.

The companion talks to `sitl.virtual.VirtualSitl` through its own `VirtualLink` over the
in-memory byte transport, so every MAVLink frame is encoded and decoded as over a socket, but
time advances only when the companion waits: nothing sleeps and the same seeds give the same
run bit for bit. Success is judged by ground truth (distance from the rover to the lamp), not
by what the companion believes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class RunResult:
    """What a campaign keeps of one run (the full record lies in `run_dir`)."""

    mission: str
    method: str
    trial: int
    set_index: int  # 0 = set A
    sim_seed: int
    policy_seed: int
    reached_goal: bool  # ground truth: distance to the lamp <= the mission's goal radius
    updates: int
    sim_time_s: float
    contacts: int
    end_reason: str
    final_distance_m: float
    wall_s: float
    run_dir: str
    # agent -> (entries increased, entries decreased) vs the trial's initial (set A) table
    q_changes: dict[str, tuple[int, int]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly dict (results.jsonl line)."""
        data = asdict(self)
        data["q_changes"] = {k: list(v) for k, v in self.q_changes.items()}
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunResult:
        """Inverse of `to_json`; a missing field is a clear error."""
        try:
            q = {k: (int(v[0]), int(v[1])) for k, v in data.get("q_changes", {}).items()}
            return cls(**{**data, "q_changes": q})
        except TypeError as exc:
            raise ValueError(f"run result: {exc} (got keys {sorted(data)})") from exc


def write_results(path: Path, results: list[RunResult]) -> None:
    """One JSON object per line, in (trial, set) order."""
    ordered = sorted(results, key=lambda r: (r.trial, r.set_index))
    path.write_text("".join(json.dumps(r.to_json(), sort_keys=True) + "\n" for r in ordered))


def read_results(path: Path) -> list[RunResult]:
    """Read a results.jsonl, naming the file and line of a damaged record."""
    results = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            results.append(RunResult.from_json(json.loads(line)))
        except ValueError as exc:
            raise ValueError(f"{path}:{n}: {exc}") from exc
    return results
