"""Examples: standard agents on HumaqRover-v0 beside the campaign's methods.

python -m mission.gym.examples.compare --out out/gym   # tabular Q-learner vs HuMAQ's sets
python -m mission.gym.examples.sb3 --out out/gym-sb3   # Stable-Baselines3 (the [rl] extra)
"""

from __future__ import annotations

import copy
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any


class ExampleConfigError(ValueError):
    """The examples' settings file has an unknown key or cannot be read."""


def load_example_config(path: str | Path | None = None) -> dict[str, Any]:
    """compare.toml's defaults with an optional user file on top (unknown keys are errors)."""
    text = resources.files(__name__).joinpath("compare.toml").read_text(encoding="utf-8")
    settings = tomllib.loads(text)
    if path is None:
        return settings
    try:
        user = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ExampleConfigError(f"{path}: cannot read the example's settings: {exc}") from exc
    for table, values in user.items():
        if table not in settings or not isinstance(values, dict):
            raise ExampleConfigError(f"{path}: unknown table [{table}] (known: {sorted(settings)})")
        unknown = sorted(set(values) - set(settings[table])) if table != "env" else []
        if unknown:
            raise ExampleConfigError(
                f"{path}: [{table}] unknown key(s) {unknown} (known: {sorted(settings[table])})"
            )
        settings[table].update(copy.deepcopy(values))
    return settings
