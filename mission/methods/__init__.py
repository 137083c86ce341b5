"""The campaign's methods: HuMAQ and the baselines, each a `companion.humaq.types.Policy`.

`build_policy(name, settings, seed)` makes a fresh policy from a [methods.NAME] table of
mission/defaults.toml; the campaign decides whether to carry it over between sets
(`carry_over`). Every method reads the world through the core's own states, rewards and
Modifier rules, so differences in the results come from how the methods learn.
"""

from __future__ import annotations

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

# name -> (class, its own parameters: keyword arguments after config and seed). humaq,
# humaq_paper, fresh, sumq and wlearning are the core's policy; their [methods.NAME.humaq]
# and carry_over tell them apart.
METHODS: dict[str, tuple[type, tuple[str, ...]]] = {
    "humaq": (TrackedHuMAQ, ()),
    "humaq_paper": (TrackedHuMAQ, ()),
    "fresh": (TrackedHuMAQ, ()),
    "sumq": (TrackedHuMAQ, ()),
    "wlearning": (TrackedHuMAQ, ()),
    "phototaxis": (Phototaxis, ("speed_level",)),
    "monolithic": (Monolithic, ()),
    "mc": (MonteCarlo, ("gamma", "speed_level")),
    "dp": (ModelDP, ("gamma", "speed_level", "theta", "max_sweeps")),
}


def method_config(settings: dict[str, Any]) -> HumaqConfig:
    """The core's configuration with this method's [methods.NAME.humaq] overrides."""
    return load_humaq_config(settings.get("humaq") or None)


def build_policy(name: str, settings: dict[str, Any], seed: int) -> Policy:
    """A fresh, seeded policy of method `name` with its [methods.NAME] settings."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; expected one of {sorted(METHODS)}")
    cls, params = METHODS[name]
    opts = {k: v for k, v in settings.items() if k not in CAMPAIGN_KEYS}
    unknown, missing = sorted(set(opts) - set(params)), sorted(set(params) - set(opts))
    if unknown or missing:
        raise ValueError(
            f"[methods.{name}]: expected parameters {sorted(params)} (plus carry_over, humaq); "
            f"unknown {unknown}, missing {missing}"
        )
    return cls(method_config(settings), int(seed), **opts)


def q_pairs(policy: Policy) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """agent -> (initial table, current table) of a campaign policy ({} for phototaxis)."""
    get = getattr(policy, "q_pairs", None)
    return get() if callable(get) else {}


__all__ = ["METHODS", "build_policy", "method_config", "q_pairs"]
