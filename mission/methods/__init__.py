"""The campaign's methods: HuMAQ and the baselines, each a `companion.humaq.types.Policy`.

`build_policy(name, settings, seed)` makes a fresh policy from a [methods.NAME] table of
mission/defaults.toml; the campaign decides whether to carry it over between sets
(`carry_over`). Every method reads the world through the core's own states, rewards and
Modifier rules, so differences in the results come from how the methods learn.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from companion.humaq.config import HumaqConfig, load_humaq_config
from companion.humaq.types import Policy
from mission.methods.humaq import TrackedHuMAQ
from mission.methods.monolithic import Monolithic
from mission.methods.phototaxis import Phototaxis
from mission.methods.tabular import ModelDP, MonteCarlo

# keys of a [methods.NAME] table that are the campaign's, not the method's own parameters
CAMPAIGN_KEYS = frozenset({"carry_over", "humaq"})


def _core(config: HumaqConfig, seed: int, opts: dict[str, Any]) -> Policy:
    return TrackedHuMAQ(config, seed)


def _phototaxis(config: HumaqConfig, seed: int, opts: dict[str, Any]) -> Policy:
    return Phototaxis(config, seed, speed_level=int(opts["speed_level"]))


def _monolithic(config: HumaqConfig, seed: int, opts: dict[str, Any]) -> Policy:
    return Monolithic(config, seed)


def _mc(config: HumaqConfig, seed: int, opts: dict[str, Any]) -> Policy:
    return MonteCarlo(config, seed, float(opts["gamma"]), int(opts["speed_level"]))


def _dp(config: HumaqConfig, seed: int, opts: dict[str, Any]) -> Policy:
    gamma, level = float(opts["gamma"]), int(opts["speed_level"])
    return ModelDP(config, seed, gamma, level, float(opts["theta"]), int(opts["max_sweeps"]))


# name -> (factory, the method's own parameter names)
METHODS: dict[str, tuple[Callable[[HumaqConfig, int, dict[str, Any]], Policy], frozenset[str]]] = {
    "humaq": (_core, frozenset()),
    "humaq_paper": (_core, frozenset()),
    "fresh": (_core, frozenset()),
    "sumq": (_core, frozenset()),
    "wlearning": (_core, frozenset()),
    "phototaxis": (_phototaxis, frozenset({"speed_level"})),
    "monolithic": (_monolithic, frozenset()),
    "mc": (_mc, frozenset({"gamma", "speed_level"})),
    "dp": (_dp, frozenset({"gamma", "speed_level", "theta", "max_sweeps"})),
}


def method_config(settings: dict[str, Any]) -> HumaqConfig:
    """The core's configuration with this method's [methods.NAME.humaq] overrides."""
    return load_humaq_config(settings.get("humaq") or None)


def build_policy(name: str, settings: dict[str, Any], seed: int) -> Policy:
    """A fresh, seeded policy of method `name` with its [methods.NAME] settings."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; expected one of {sorted(METHODS)}")
    factory, params = METHODS[name]
    opts = {k: v for k, v in settings.items() if k not in CAMPAIGN_KEYS}
    unknown, missing = sorted(set(opts) - params), sorted(params - set(opts))
    if unknown or missing:
        raise ValueError(
            f"[methods.{name}]: expected parameters {sorted(params)} (plus carry_over, humaq); "
            f"unknown {unknown}, missing {missing}"
        )
    return factory(method_config(settings), int(seed), opts)


def q_pairs(policy: Policy) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """agent -> (initial table, current table) of a campaign policy ({} for phototaxis)."""
    get = getattr(policy, "q_pairs", None)
    return get() if callable(get) else {}


__all__ = ["METHODS", "build_policy", "method_config", "q_pairs"]
