"""The run directory (docs/interfaces.md §5) and the Q-table file between runs.

A run directory holds everything replay needs to re-derive the run: the effective
configuration, the seed, the initial and final tables, the tlog of both directions in the
order the companion saw them, and one JSON line per update.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import tomlconf
from companion.config import CompanionConfig, to_table
from companion.humaq import qtables
from companion.humaq.learner import HuMAQ
from companion.humaq.types import Observation, Policy, UpdateRecord
from companion.tablefile import check_table_archive
from companion.tlog import TlogWriter

RUN_RECORD_VERSION = 1
POLICY_KIND_HUMAQ = "humaq"  # run.json policy.kind of the core's policy (replay rebuilds it)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, set | frozenset):
        return sorted(value)
    raise TypeError(f"cannot write {type(value).__name__} to the run record")


def to_json_line(obj: Any) -> str:
    """One compact JSON line (numpy scalars and dataclasses converted)."""
    return json.dumps(obj, default=_json_default, separators=(",", ":"), allow_nan=False)


class RunPathError(Exception):
    """A file or directory the run must write cannot be written: found before the vehicle is
    touched, so no run takes control and then loses what it learned."""


def _probe(directory: Path, problem: str, *, make: bool = False) -> None:
    """Raise RunPathError(problem) unless a new file can be made in `directory`."""
    try:
        if make:
            directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".probe.")
    except OSError as exc:
        raise RunPathError(f"{problem} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def check_table_path(path: Path) -> None:
    """The Q-table file can be saved where it is: its directory exists and takes a new file
    (the save is a temporary file renamed over it), and the path is not a directory."""
    if path.is_dir():
        raise RunPathError(f"Q-table file {path}: expected a file, found a directory")
    if not path.parent.is_dir():
        raise RunPathError(
            f"Q-table file {path}: directory {path.parent} does not exist "
            "(create it, or give --qtables a path in an existing directory)"
        )
    _probe(path.parent, f"Q-table file {path}: cannot write in {path.parent}")


def check_run_dir(run_dir: Path) -> None:
    """The run directory can be made (or exists) and takes files."""
    _probe(run_dir, f"run directory {run_dir}: cannot create or write it", make=True)


def load_policy(policy: Policy, path: Path | None) -> str:
    """Load the Q-table file into `policy`: 'loaded', or 'fresh' if the file does not exist.

    A damaged or mismatching file raises (QTableError / PolicyStateError): continuing from a
    fresh table would silently throw away what earlier runs learned.
    """
    if path is None or not path.exists():
        return "fresh"
    check_table_archive(path, carried=True)
    state, _meta = qtables.load_state(path)
    try:
        policy.load_state_dict(state)
    except ValueError as exc:  # PolicyStateError: intact file, tables of another policy
        backup = qtables.backup_path(path)
        hint = f" (previous version: {backup})" if backup.exists() else ""
        raise type(exc)(f"{path}: {exc}{hint}") from None
    return "loaded"


def describe_policy(policy: Policy) -> dict[str, Any]:
    """run.json's "policy": what replay needs to rebuild `policy` as it stands now.

    A campaign carries one policy through sets A-E, so neither its core configuration (a
    method's arbiter override) nor its generator (advanced by earlier sets' exploration) can
    be re-derived from config.toml and the seed; both are recorded. Other policies (the
    campaign's baselines) are named only."""
    if isinstance(policy, HuMAQ):
        state = policy.rng.bit_generator.state
        return {"kind": POLICY_KIND_HUMAQ, "humaq": policy.config.to_dict(), "rng_state": state}
    return {"kind": type(policy).__name__}


def save_policy(policy: Policy, path: Path, meta: dict[str, Any]) -> None:
    """Atomic save of the policy's state (tables, visits, exploration)."""
    qtables.save_state(path, policy.state_dict(), meta)


class RunRecord:
    """Writes one run directory; `close` finishes run.json even after an error."""

    def __init__(
        self,
        run_dir: Path,
        config: CompanionConfig,
        *,
        seed: int,
        connect_url: str,
        extra: dict[str, Any] | None = None,
    ) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.config = config
        self.run_json: dict[str, Any] = {
            "version": RUN_RECORD_VERSION,
            "seed": seed,
            "connect_url": connect_url,
            "config_path": config.source,
            "start_wall_time": time.time(),
            "end_wall_time": None,
            "end_reason": None,
            "summary": None,
            **(extra or {}),
        }
        (self.dir / "config.toml").write_text(tomlconf.dumps(to_table(config)))
        self.tlog = TlogWriter(self.dir / "mavlink.tlog")
        self._updates = (self.dir / "updates.jsonl").open("w")
        self._write_run_json()

    @property
    def qtables_initial(self) -> Path:
        return self.dir / "qtables_initial.npz"

    @property
    def qtables_final(self) -> Path:
        return self.dir / "qtables_final.npz"

    def write_update(
        self, record: UpdateRecord, obs: Observation, next_obs: Observation, act: dict[str, Any]
    ) -> None:
        """One line: the sweeps, states, actions, arbitration, rewards and Q changes."""
        line = {
            "index": record.index,
            "sweep": dataclasses.asdict(obs.sweep),
            "battery_v": obs.battery_v,
            "battery_low": obs.battery_low,
            "next_sweep": dataclasses.asdict(next_obs.sweep),
            "decision": dataclasses.asdict(record.decision),
            "act": act,
            "rewards": record.rewards,
            "q_changes": record.q_changes,
            "info": record.info,
        }
        self._updates.write(to_json_line(_finite(line)) + "\n")
        self._updates.flush()
        self.tlog.flush()

    def set_entry(self, key: str, value: Any) -> None:
        """Set a run.json entry during the run, written at once (it survives a crash)."""
        self.run_json[key] = value
        self._write_run_json()

    def close(self, summary: dict[str, Any]) -> None:
        end = {"end_wall_time": time.time(), "end_reason": summary.get("end_reason")}
        self.run_json.update(end, summary=summary)
        self._write_run_json()
        self._updates.close()
        self.tlog.close()

    def _write_run_json(self) -> None:
        tmp = self.dir / "run.json.tmp"
        tmp.write_text(json.dumps(_finite(self.run_json), default=_json_default, indent=2) + "\n")
        tmp.replace(self.dir / "run.json")


def _finite(obj: Any) -> Any:
    """Replace NaN/inf (never valid in JSON) by None, recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj
