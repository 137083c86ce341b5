"""setuptools' build backend, plus what the optional compiled build needs.

`HUMAQ_COMPILE=1 pip install .` compiles the campaign's hot path with mypyc (see setup.py).
It needs mypy at build time, so mypy is a build requirement only then: a plain install
(the default) downloads nothing more than setuptools and stays pure Python.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403 (the rest of the backend, unchanged)

ENV = "HUMAQ_COMPILE"
COMPILE_REQUIRES = ["mypy>=2.5,<3"]  # mypyc ships with mypy
# the modules mypyc compiles: the ones every simulated second of a campaign run goes through
# (bench/bench_throughput.py breaks a run down)
COMPILED = [
    "sitl/simulator.py", "sitl/vehicle.py", "sitl/autopilot.py", "sitl/world.py",
    "sitl/sensors.py", "sitl/telemetry.py", "sitl/link.py", "sitl/protocol.py",
    "sitl/virtual.py", "sitl/params.py",
    "companion/link.py", "companion/mavframe.py", "companion/tlog.py",
    "companion/vehicle.py", "companion/sensors.py", "companion/controller.py",
]  # fmt: skip


def compiling() -> bool:
    """Whether HUMAQ_COMPILE asks for the compiled build ('1') or not (unset, '' or '0')."""
    value = os.environ.get(ENV, "")
    if value not in ("", "0", "1"):
        raise ValueError(f"{ENV}: expected 0 or 1, got {value!r}")
    return value == "1"


# True while setuptools runs setup.py to list its build requirements: mypy is not installed
# yet then, so setup.py declares no extensions (see extensions_wanted)
discovering = False


def extensions_wanted() -> bool:
    """Whether setup.py should declare the compiled modules now."""
    return compiling() and not discovering


def _requires(hook: Callable[[dict | None], list[str]], config_settings: dict | None) -> list[str]:
    global discovering
    discovering = True
    try:
        return hook(config_settings)
    finally:
        discovering = False


def get_requires_for_build_wheel(config_settings: dict | None = None) -> list[str]:
    extra = COMPILE_REQUIRES if compiling() else []
    return _requires(_setuptools.get_requires_for_build_wheel, config_settings) + extra


def get_requires_for_build_editable(config_settings: dict | None = None) -> list[str]:
    if compiling():
        # the compiled modules would sit in the source tree beside the .py files and shadow
        # every later edit of them, silently
        raise ValueError(
            f"{ENV}=1 builds a non-editable install: use 'pip install .' (in its own venv); "
            "an editable install would run stale compiled modules after each edit"
        )
    return _requires(_setuptools.get_requires_for_build_editable, config_settings)
