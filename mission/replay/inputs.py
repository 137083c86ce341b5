"""What a replay starts from: a run directory's record, or a bare tlog with optional inputs.

The run directory is docs/interfaces.md §5. Everything is only read; a damaged table file or
config is a clear `ReplayError` naming the file, never a silent fresh start.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from companion.config import CompanionConfig, CompanionTables, ConfigError, load_config
from companion.humaq import QTableError
from companion.tablefile import load_read_only

TLOG_NAME = "mavlink.tlog"


class ReplayError(ValueError):
    """The input cannot be replayed (missing directory, not a tlog, damaged tables)."""


@dataclass
class RunInputs:
    """What a replay starts from; anything unknown is None (the controller can be re-run
    once the configuration is known: the tables may be seeded fresh)."""

    tlog: Path
    run_dir: Path | None = None
    config: CompanionConfig | None = None
    initial_state: dict[str, Any] | None = None
    final_state: dict[str, Any] | None = None
    run_json: dict[str, Any] = field(default_factory=dict)
    recorded_updates: list[dict[str, Any]] = field(default_factory=list)


def load_tables(path: Path) -> dict[str, Any]:
    """A table replay only reads: a damaged file is an error that never advises deleting it."""
    try:
        return load_read_only(path)
    except QTableError as exc:
        raise ReplayError(str(exc)) from None


# Companion keys added since runs were first recorded, with the value a record that lacks
# them ran with (the behaviour before the key existed).
KEYS_BEFORE_THEY_EXISTED = {("head", "start_sweeps"): 1}


def _config(path: Path, overrides: dict[str, Any] | None = None) -> CompanionConfig:
    try:
        return load_config(path, overrides)
    except ConfigError as exc:
        raise ReplayError(str(exc)) from None


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError) as exc:
        raise ReplayError(f"{path}: not a readable TOML file: {exc}") from None


def _tlog_config(path: Path) -> CompanionConfig:
    """A bare tlog's --config: the run's own config.toml (every table the companion writes)
    is read as a record, keys it predates as its run had them; a partial file is laid over
    today's defaults."""
    recorded = _read_toml(path)
    if {f.name for f in msgspec.structs.fields(CompanionTables)} <= set(recorded):
        return _recorded_config(path, recorded)
    return _config(path)


def _recorded_config(path: Path, recorded: dict[str, Any] | None = None) -> CompanionConfig:
    """A run directory's config.toml (every key the companion had; `recorded`, if already
    read), keys it predates set as its run had them."""
    if recorded is None:
        recorded = _read_toml(path)
    missing: dict[str, Any] = {}
    for (table, key), value in KEYS_BEFORE_THEY_EXISTED.items():
        section = recorded.get(table)
        if isinstance(section, dict) and key not in section:  # else the loader says what's wrong
            missing.setdefault(table, {})[key] = value
    return _config(path, missing)


def resolve_inputs(
    source: str | Path, *, config_path: Path | None = None, qtables_path: Path | None = None
) -> RunInputs:
    """A run directory's record, or a bare tlog with an optional config and initial tables."""
    src = Path(source)
    if not src.is_dir():
        if not src.exists():
            raise ReplayError(f"{src}: no such run directory or tlog")
        # a bare tlog: --config / --qtables describe the recorded run itself
        return RunInputs(
            tlog=src,
            config=None if config_path is None else _tlog_config(config_path),
            initial_state=None if qtables_path is None else load_tables(qtables_path),
        )
    if not (src / TLOG_NAME).is_file():
        raise ReplayError(f"{src}: not a run directory (expected {TLOG_NAME} in it)")

    def read(name: str, how: Any, default: Any = None) -> Any:
        return how(src / name) if (src / name).is_file() else default

    return RunInputs(
        tlog=src / TLOG_NAME,
        run_dir=src,
        run_json=read("run.json", _read_json, {}),
        config=read("config.toml", _recorded_config),
        initial_state=read("qtables_initial.npz", load_tables),
        final_state=read("qtables_final.npz", load_tables),
        recorded_updates=read("updates.jsonl", _read_updates, []),
    )


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ReplayError(f"{path}: not valid JSON ({exc})") from None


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
