"""What-if: other tables or settings evaluated on the recorded sweeps, open loop.

The recorded observations (re-derived by the replay) go through another policy in order; each
update where it would have decided differently is listed with both decisions. It learns
along the way like the recorded policy did. It cannot re-drive the rover: the log only holds
where the recorded decisions took it.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config import ConfigError, with_overrides
from companion.humaq.types import Decision
from mission.replay.inputs import ReplayError, RunInputs, load_tables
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
    steps: list[Step], inputs: RunInputs, qtables: Path | None, config: Path | None
) -> list[WhatIfDiff]:
    """Run the recorded observations through the alternative policy, open loop."""
    assert inputs.config is not None
    alt_cfg = inputs.config
    if config is not None:
        try:
            overrides = tomllib.loads(Path(config).read_text())
            alt_cfg = with_overrides(inputs.config, overrides)
        except (OSError, tomllib.TOMLDecodeError, ConfigError) as exc:
            raise ReplayError(f"{config}: cannot use as alternative settings: {exc}") from None
    state = load_tables(qtables) if qtables is not None else inputs.initial_state
    alt = build_policy(alt_cfg, state)
    alt.begin_run(alt_cfg.run.run_index)
    diffs: list[WhatIfDiff] = []
    threshold = alt_cfg.goal.light_threshold
    for step in steps:
        decision = alt.decide(step.obs)
        if _decision_json(decision) != _decision_json(step.decision):
            diffs.append(
                WhatIfDiff(
                    step.record.index, _decision_json(step.decision), _decision_json(decision)
                )
            )
        next_obs = step.obs if decision.shutdown else step.next_obs
        alt.learn(next_obs, max(next_obs.sweep.light) >= threshold)
    alt.end_run()
    return diffs
