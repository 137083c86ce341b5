"""`--verify`: compare what the replayed controller did with what the recorded one did.

Commands are compared in order, field by field (floats within a tolerance: they travel as
float32), ignoring the companion HEARTBEAT (wall-clock driven, so not reproducible) and the
MAVLink sequence numbers (they count heartbeats too). Q-tables are compared entry by entry.
Every difference becomes a `Mismatch` naming the update it happened in and both values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

NOT_COMPARED = frozenset({"HEARTBEAT"})


@dataclass(frozen=True)
class Mismatch:
    """One difference between the recording and the replay."""

    kind: str  # "command", "missing", "extra", "table", "update"
    update: int  # the update it belongs to (0 = before the first update)
    where: str  # e.g. "command #12 SET_ATTITUDE_TARGET.thrust" or "goal Q[513,2]"
    recorded: Any
    replayed: Any

    def to_json(self) -> dict[str, Any]:
        values = {"recorded": _jsonable(self.recorded), "replayed": _jsonable(self.replayed)}
        return {**asdict(self), **values}

    def __str__(self) -> str:
        return (
            f"update {self.update}: {self.where}: "
            f"recorded {self.recorded!r}, replayed {self.replayed!r}"
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("ascii", "replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _close(a: Any, b: Any, tol: float) -> bool:
    """Equal, numbers within `tol` (NaN equal to NaN), containers element by element."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a == b or abs(a - b) <= tol or (math.isnan(a) and math.isnan(b))
    return a == b


def compare_commands(
    recorded: Sequence[Any], replayed: Sequence[Any], update_of: Sequence[int], tolerance: float
) -> list[Mismatch]:
    """Pairwise comparison of two command sequences (HEARTBEATs already removed).

    `update_of[i]` is the update the i-th replayed command belongs to; commands past its end
    take the last update number.
    """
    out: list[Mismatch] = []

    def upd(i: int) -> int:
        return update_of[min(i, len(update_of) - 1)] if update_of else 0

    for i, (rec, rep) in enumerate(zip(recorded, replayed, strict=False)):
        rtype, ptype = rec.get_type(), rep.get_type()
        if rtype != ptype:
            out.append(Mismatch("command", upd(i), f"command #{i + 1} type", rtype, ptype))
            continue
        fr, fp = rec.to_dict(), rep.to_dict()
        if fr == fp:
            continue  # every field equal: nothing to look at
        for name, value in fr.items():
            if not _close(value, fp.get(name), tolerance):
                where = f"command #{i + 1} {rtype}.{name}"
                out.append(Mismatch("command", upd(i), where, value, fp.get(name)))
    for i in range(len(replayed), len(recorded)):
        out.append(Mismatch("missing", upd(i), f"command #{i + 1}", recorded[i].get_type(), None))
    for i in range(len(recorded), len(replayed)):
        out.append(Mismatch("extra", upd(i), f"command #{i + 1}", None, replayed[i].get_type()))
    return out


def state_tables(state: dict[str, Any]) -> dict[str, np.ndarray]:
    """Flat name -> array view of a policy state (Q values and visit counts per agent)."""
    out: dict[str, np.ndarray] = {}
    for agent, entry in state.get("agents", {}).items():
        out[f"{agent} Q"] = np.asarray(entry["q"])
        out[f"{agent} visits"] = np.asarray(entry["visits"])
    for key in ("runs_completed", "updates_total"):
        if key in state:
            out[key] = np.asarray(state[key])
    return out


def compare_tables(
    recorded: Mapping[str, np.ndarray],
    replayed: Mapping[str, np.ndarray],
    update: int,
    tolerance: float,
    limit: int,
) -> list[Mismatch]:
    """Entry-by-entry comparison of named arrays (Q values, visit counts), at most `limit`
    mismatches per array (a diverged run differs everywhere; the count says how far)."""
    out: list[Mismatch] = []
    for name in sorted(set(recorded) | set(replayed)):
        a, b = recorded.get(name), replayed.get(name)
        if a is None or b is None or np.shape(a) != np.shape(b):
            shapes = [None if x is None else np.shape(x) for x in (a, b)]
            out.append(Mismatch("table", update, f"{name} shape", *shapes))
            continue
        a, b = np.atleast_1d(a), np.atleast_1d(b)
        differ = ~np.isclose(a, b, rtol=0.0, atol=tolerance, equal_nan=True)
        for idx in list(zip(*np.nonzero(differ), strict=True))[:limit]:
            key = ",".join(str(int(i)) for i in idx)
            out.append(Mismatch("table", update, f"{name}[{key}]", a[idx].item(), b[idx].item()))
        if int(differ.sum()) > limit:
            where = f"{name}: {int(differ.sum())} entries differ"
            out.append(Mismatch("table", update, where, None, None))
    return out


def compare_updates(
    recorded: list[dict[str, Any]], steps: Sequence[Any], tolerance: float
) -> list[Mismatch]:
    """The per-update log (updates.jsonl) against the replayed steps (`policy.Step`):
    sweep, decision and rewards of each update."""
    if not recorded:
        return []
    out: list[Mismatch] = []
    for rec, step in zip(recorded, steps, strict=False):
        pairs = {
            "sweep.light": (rec["sweep"]["light"], list(step.obs.sweep.light)),
            "sweep.range_cm": (rec["sweep"]["range_cm"], list(step.obs.sweep.range_cm)),
            **{f"decision.{k}": (rec["decision"][k], getattr(step.decision, k))
               for k in ("sector", "speed_level", "shutdown")},
            "rewards": (rec["rewards"], step.record.rewards),
        }  # fmt: skip
        for what, (a, b) in pairs.items():
            if not _close(a, b, tolerance):
                out.append(Mismatch("update", step.record.index, what, a, b))
    if len(recorded) != len(steps):
        n = min(len(recorded), len(steps))
        out.append(Mismatch("update", n, "number of updates", len(recorded), len(steps)))
    return out
