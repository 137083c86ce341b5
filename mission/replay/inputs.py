"""What a replay starts from: a run directory's record, or a bare tlog with optional inputs.

The run directory is docs/interfaces.md §5. Everything is only read; a damaged table file or
config is a clear `ReplayError` naming the file, never a silent fresh start.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.config import CompanionConfig, ConfigError, load_config
from companion.humaq import QTableError
from companion.tablefile import load_read_only

TLOG_NAME = "mavlink.tlog"
CONFIG_NAME = "config.toml"
RUN_JSON = "run.json"
INITIAL_TABLES = "qtables_initial.npz"
FINAL_TABLES = "qtables_final.npz"
UPDATES_NAME = "updates.jsonl"


class ReplayError(ValueError):
    """The input cannot be replayed (missing directory, not a tlog, damaged tables)."""


@dataclass
class RunInputs:
    """What a replay starts from; anything unknown is None."""

    tlog: Path
    run_dir: Path | None = None
    config: CompanionConfig | None = None
    initial_state: dict[str, Any] | None = None
    final_state: dict[str, Any] | None = None
    run_json: dict[str, Any] = field(default_factory=dict)
    recorded_updates: list[dict[str, Any]] = field(default_factory=list)

    @property
    def can_rerun(self) -> bool:
        """The controller can be re-run: configuration known (tables may be seeded fresh)."""
        return self.config is not None


def load_tables(path: Path) -> dict[str, Any]:
    """A table replay only reads: a damaged file is an error that never advises deleting it."""
    try:
        return load_read_only(path)
    except QTableError as exc:
        raise ReplayError(str(exc)) from None


def resolve_inputs(
    source: str | Path, *, config_path: Path | None = None, qtables_path: Path | None = None
) -> RunInputs:
    """A run directory's record, or a bare tlog with an optional config and initial tables."""
    src = Path(source)
    if src.is_dir():
        tlog = src / TLOG_NAME
        if not tlog.is_file():
            raise ReplayError(f"{src}: not a run directory (expected {TLOG_NAME} in it)")
        inputs = RunInputs(tlog=tlog, run_dir=src)
        if (src / RUN_JSON).is_file():
            try:
                inputs.run_json = json.loads((src / RUN_JSON).read_text())
            except json.JSONDecodeError as exc:
                raise ReplayError(f"{src / RUN_JSON}: not valid JSON ({exc})") from None
        if (src / CONFIG_NAME).is_file():
            inputs.config = _config(src / CONFIG_NAME)
        if (src / INITIAL_TABLES).is_file():
            inputs.initial_state = load_tables(src / INITIAL_TABLES)
        if (src / FINAL_TABLES).is_file():
            inputs.final_state = load_tables(src / FINAL_TABLES)
        if (src / UPDATES_NAME).is_file():
            inputs.recorded_updates = _read_updates(src / UPDATES_NAME)
        return inputs
    if not src.exists():
        raise ReplayError(f"{src}: no such run directory or tlog")
    # a bare tlog: --config / --qtables describe the recorded run itself
    inputs = RunInputs(tlog=src)
    if config_path is not None:
        inputs.config = _config(config_path)
    if qtables_path is not None:
        inputs.initial_state = load_tables(qtables_path)
    return inputs


def _config(path: Path) -> CompanionConfig:
    try:
        return load_config(path)
    except ConfigError as exc:
        raise ReplayError(str(exc)) from None


def _read_updates(path: Path) -> list[dict[str, Any]]:
    """The per-update log; a cut-off last line (power loss mid-write) is dropped."""
    lines = path.read_text().splitlines()
    out = []
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if n == len(lines):
                break
            raise ReplayError(
                f"{path}:{n}: not valid JSON (expected one object per line)"
            ) from None
    return out
