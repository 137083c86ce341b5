"""Settings of `humaq replay`, loaded from `defaults.toml` (documented there).

Kept apart from the reader and the replay engine so both take plain typed values and a user
can override any of them with a TOML file of the same shape.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

DEFAULTS_FILE = "defaults.toml"


class ReplaySettingsError(ValueError):
    """A replay settings file is unreadable or holds a field of the wrong shape."""


@dataclass(frozen=True)
class ReaderSettings:
    """How the tlog reader resynchronises and tells directions apart."""

    resync_window_s: float
    companion_sysid: int
    companion_compid: int


@dataclass(frozen=True)
class VerifySettings:
    """Tolerances of `--verify`."""

    float_tolerance: float
    table_tolerance: float
    report_max_mismatches: int


@dataclass(frozen=True)
class PlotSettings:
    """Figure geometry of `--plot`."""

    dpi: int
    figsize: tuple[float, float]


@dataclass(frozen=True)
class ReplaySettings:
    reader: ReaderSettings
    verify: VerifySettings
    plots: PlotSettings


def _section(cls: type, table: dict[str, Any], name: str, source: str) -> Any:
    """Build one dataclass from one TOML table, naming the file and field on a bad value."""
    values: dict[str, Any] = {}
    for f in fields(cls):
        if f.name not in table:
            raise ReplaySettingsError(f"{source}: [{name}] is missing {f.name!r}")
        value = table[f.name]
        expected = f.type if isinstance(f.type, str) else f.type.__name__
        if expected == "float" and isinstance(value, int | float) and not isinstance(value, bool):
            value = float(value)
        elif expected == "int" and isinstance(value, int) and not isinstance(value, bool):
            pass
        elif expected.startswith("tuple") and isinstance(value, list) and len(value) == 2:
            value = (float(value[0]), float(value[1]))
        else:
            raise ReplaySettingsError(
                f"{source}: [{name}] {f.name} expected {expected}, got {value!r}"
            )
        values[f.name] = value
    return cls(**values)


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    merged = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key].update(value)
        else:
            merged[key] = value
    return merged


def load_settings(path: Path | None = None) -> ReplaySettings:
    """The packaged defaults, with the tables of `path` (if given) laid over them."""
    text = resources.files("mission.replay").joinpath(DEFAULTS_FILE).read_text(encoding="utf-8")
    data = tomllib.loads(text)
    source = DEFAULTS_FILE
    if path is not None:
        try:
            data = _merge(data, tomllib.loads(Path(path).read_text(encoding="utf-8")))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ReplaySettingsError(f"{path}: cannot read replay settings: {exc}") from exc
        source = str(path)
    return ReplaySettings(
        reader=_section(ReaderSettings, data.get("reader", {}), "reader", source),
        verify=_section(VerifySettings, data.get("verify", {}), "verify", source),
        plots=_section(PlotSettings, data.get("plots", {}), "plots", source),
    )
