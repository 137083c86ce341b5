"""What-if: other tables or settings evaluated on the recorded sweeps, open loop.

The recorded observations (re-derived by the replay) go through another policy in order; each
update where it would have decided differently is listed with both decisions. It learns
along the way like the recorded policy did. It cannot re-drive the rover: the log only holds
where the recorded decisions took it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomlconf
from companion.config import CompanionConfig, ConfigError, with_overrides
from companion.humaq.types import Decision, Observation
from mission.replay.inputs import ReplayError, load_tables
from mission.replay.policy import Step, build_policy


@dataclass(frozen=True)
class WhatIfDiff:
    """An update where the alternative policy would have decided differently."""

    update: int
    recorded: dict[str, Any]
    alternative: dict[str, Any]


def _decision_json(d: Decision) -> dict[str, Any]:
    return {"shutdown": d.shutdown, "sector": d.sector, "speed_level": d.speed_level}


def what_if(
    steps: list[Step],
    recorded: CompanionConfig,
    initial_state: dict[str, Any] | None,
    qtables: Path | None,
    config: Path | None,
    looked: Sequence[Observation] = (),
) -> list[WhatIfDiff]:
    """Run the recorded observations through the alternative policy, open loop (after the
    sweeps the run `looked` at before its first decision, as the companion showed them)."""
    alt_cfg = recorded
    if config is not None:
        try:
            alt_cfg = with_overrides(recorded, tomlconf.read(config, ConfigError))
        except ConfigError as exc:
            raise ReplayError(f"{config}: cannot use as alternative settings: {exc}") from None
    alt = build_policy(alt_cfg, load_tables(qtables) if qtables is not None else initial_state)
    alt.begin_run(alt_cfg.run.run_index)
    for obs in looked:
        alt.look(obs)
    diffs: list[WhatIfDiff] = []
    for step in steps:
        decision = alt.decide(step.obs)
        mine, theirs = _decision_json(step.decision), _decision_json(decision)
        if mine != theirs:
            diffs.append(WhatIfDiff(step.record.index, mine, theirs))
        next_obs = step.obs if decision.shutdown else step.next_obs
        alt.learn(next_obs, max(next_obs.sweep.light) >= alt_cfg.goal.light_threshold)
    alt.end_run()
    return diffs
