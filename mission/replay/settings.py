"""Settings of `humaq replay`, loaded from `defaults.toml` (documented there).

Kept apart from the reader and the replay engine so both take plain typed values and a user
can override any of them with a TOML file of the same shape.
"""

from __future__ import annotations

from pathlib import Path

import tomlconf
from tomlconf import Section

DEFAULTS = ("mission.replay", "defaults.toml")


class ReplaySettingsError(tomlconf.ConfigError):
    """A replay settings file is unreadable or holds a field of the wrong shape."""


class ReaderSettings(Section):
    """How the tlog reader resynchronises and tells directions apart."""

    resync_window_s: float
    companion_sysid: int
    companion_compid: int


class VerifySettings(Section):
    """Tolerances of `--verify`."""

    float_tolerance: float
    table_tolerance: float
    report_max_mismatches: int


class PlotSettings(Section):
    """Figure geometry of `--plot`."""

    dpi: int
    figsize: tuple[float, float]


class ReplaySettings(Section):
    reader: ReaderSettings
    verify: VerifySettings
    plots: PlotSettings


def load_settings(path: Path | None = None) -> ReplaySettings:
    """The packaged defaults, with the tables of `path` (if given) laid over them."""
    return tomlconf.load(ReplaySettings, DEFAULTS, path, error=ReplaySettingsError)
