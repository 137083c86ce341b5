"""`--verify`: compare what the replayed controller did with what the recorded one did.

Commands are compared in order, field by field (floats within a tolerance: they travel as
float32), ignoring the companion HEARTBEAT (wall-clock driven, so not reproducible) and the
MAVLink sequence numbers (they count heartbeats too). Q-tables are compared entry by entry.
Every difference becomes a `Mismatch` naming the update it happened in and both values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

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
        return {
            "kind": self.kind,
            "update": self.update,
            "where": self.where,
            "recorded": _jsonable(self.recorded),
            "replayed": _jsonable(self.replayed),
        }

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


def fields_of(msg: Any) -> dict[str, Any]:
    """A message's fields as a plain dict (pymavlink's to_dict without the type tag)."""
    d = msg.to_dict()
    d.pop("mavpackettype", None)
    return d


def _payload(msg: Any) -> tuple[int, bytes]:
    """Message id and payload bytes as sent (the header's sequence number is left out)."""
    buf = msg.get_msgbuf()
    start = mavlink.HEADER_LEN_V2 if buf[0] == mavlink.PROTOCOL_MARKER_V2 else mavlink.HEADER_LEN_V1
    return msg.get_msgId(), bytes(buf[start : len(buf) - 2 - _signature_len(buf)])


def _signature_len(buf: bytes) -> int:
    signed = buf[0] == mavlink.PROTOCOL_MARKER_V2 and buf[2] & mavlink.MAVLINK_IFLAG_SIGNED
    return mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0


def _same(a: Any, b: Any, tol: float) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=0.0, abs_tol=tol) or (
            math.isnan(float(a)) and math.isnan(float(b))
        )
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, tol) for x, y in zip(a, b, strict=True))
    return a == b


def compare_commands(
    recorded: Sequence[Any],
    replayed: Sequence[Any],
    update_of: Sequence[int],
    tolerance: float,
) -> list[Mismatch]:
    """Pairwise comparison of two command sequences (HEARTBEATs already removed).

    `update_of[i]` is the update the i-th replayed command belongs to; commands past its end
    take the last update number.
    """
    out: list[Mismatch] = []
    last = update_of[-1] if update_of else 0

    def upd(i: int) -> int:
        return update_of[i] if i < len(update_of) else last

    for i, (rec, rep) in enumerate(zip(recorded, replayed, strict=False)):
        if _payload(rec) == _payload(rep):
            continue  # identical payload bytes: every field equal, nothing to look at
        rtype, ptype = rec.get_type(), rep.get_type()
        if rtype != ptype:
            out.append(Mismatch("command", upd(i), f"command #{i + 1} type", rtype, ptype))
            continue
        fr, fp = fields_of(rec), fields_of(rep)
        for name in fr:
            if not _same(fr[name], fp.get(name), tolerance):
                out.append(
                    Mismatch(
                        "command",
                        upd(i),
                        f"command #{i + 1} {rtype}.{name}",
                        fr[name],
                        fp.get(name),
                    )
                )
    for i in range(len(replayed), len(recorded)):
        out.append(Mismatch("missing", upd(i), f"command #{i + 1}", recorded[i].get_type(), None))
    for i in range(len(recorded), len(replayed)):
        out.append(Mismatch("extra", upd(i), f"command #{i + 1}", None, replayed[i].get_type()))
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
            out.append(
                Mismatch("table", update, f"{name} shape", None if a is None else np.shape(a),
                         None if b is None else np.shape(b))
            )  # fmt: skip
            continue
        a, b = np.atleast_1d(a), np.atleast_1d(b)
        differ = ~np.isclose(a, b, rtol=0.0, atol=tolerance, equal_nan=True)
        for idx in list(zip(*np.nonzero(differ), strict=True))[:limit]:
            key = ",".join(str(int(i)) for i in idx)
            out.append(Mismatch("table", update, f"{name}[{key}]", a[idx].item(), b[idx].item()))
        if int(differ.sum()) > limit:
            out.append(
                Mismatch("table", update, f"{name}: {int(differ.sum())} entries differ", None, None)
            )
    return out


def compare_updates(
    recorded: list[dict[str, Any]], steps: Sequence[Any], tolerance: float
) -> list[Mismatch]:
    """The per-update log (updates.jsonl) against the replayed steps (`policy.Step`):
    sweep, decision and rewards of each update."""
    out: list[Mismatch] = []
    if not recorded:
        return out
    for rec, step in zip(recorded, steps, strict=False):
        n = step.record.index
        pairs = {
            "sweep.light": (rec["sweep"]["light"], list(step.obs.sweep.light)),
            "sweep.range_cm": (rec["sweep"]["range_cm"], list(step.obs.sweep.range_cm)),
            "decision.sector": (rec["decision"]["sector"], step.decision.sector),
            "decision.speed_level": (rec["decision"]["speed_level"], step.decision.speed_level),
            "decision.shutdown": (rec["decision"]["shutdown"], step.decision.shutdown),
            "rewards": (rec["rewards"], step.record.rewards),
        }
        for what, (a, b) in pairs.items():
            if not _close(a, b, tolerance):
                out.append(Mismatch("update", n, what, a, b))
    if len(recorded) != len(steps):
        out.append(
            Mismatch("update", min(len(recorded), len(steps)), "number of updates",
                     len(recorded), len(steps))
        )  # fmt: skip
    return out


def _close(a: Any, b: Any, tol: float) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return set(a) == set(b) and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return abs(float(a) - float(b)) <= tol
    return a == b
