"""Examples: standard agents on HumaqRover-v0 beside the campaign's methods.

python -m mission.gym.examples.compare --out out/gym   # tabular Q-learner vs HuMAQ's sets
python -m mission.gym.examples.sb3 --out out/gym-sb3   # Stable-Baselines3 (the [rl] extra)
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import Any

import tomlconf

DEFAULTS = (__name__, "compare.toml")


class ExampleConfigError(tomlconf.ConfigError):
    """The examples' settings file has an unknown key or cannot be read."""


@functools.cache
def _schema() -> Any:
    return tomlconf.schema_of(tomlconf.packaged(*DEFAULTS), ("env",))  # [env]: gymnasium.make's


def load_example_config(path: str | Path | None = None) -> dict[str, Any]:
    """compare.toml's defaults with an optional user file on top (unknown keys are errors)."""
    return tomlconf.to_table(tomlconf.load(_schema(), DEFAULTS, path, error=ExampleConfigError))


def example_parser(doc: str) -> argparse.ArgumentParser:
    """An example's command line: its docstring, --out DIR and --config FILE."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="directory for updates.csv/.png")
    ap.add_argument("--config", type=Path, help="TOML over mission/gym/examples/compare.toml")
    return ap
