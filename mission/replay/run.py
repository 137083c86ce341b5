"""Mission log replay: re-run the companion's own controller and HuMAQ core on a recorded log.

Replay feeds the recorded autopilot messages, in the order the companion read them, to
`companion.controller.run_mission` through a `ReplayLink`, with a policy rebuilt from the
recorded configuration, seed and initial tables. Because the controller decides only from
the messages (vehicle time, never wall time), this re-derives every sweep, state,
arbitration, reward and Q-update, and the commands it sends can be checked against the ones
in the log (`--verify`). Nothing is written: the run directory and the user's tables are only
read. A bare tlog (another tool's, or without configuration) still yields its telemetry and
the head sweeps seen in it (`mission.replay.telemetry`).
"""

from __future__ import annotations

import bisect
import collections
import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.cli.run import identity_of
from companion.config import load_config
from companion.controller import RunSummary, run_mission
from companion.humaq.types import Observation
from companion.link import Identity
from companion.record import POLICY_KIND_HUMAQ
from mission.gc_pause import gc_paused
from mission.replay.inputs import ReplayError, RunInputs, resolve_inputs
from mission.replay.link import ReplayLink
from mission.replay.policy import RecordingPolicy, Step, build_policy
from mission.replay.settings import ReplaySettings, load_settings
from mission.replay.telemetry import Telemetry, TelemetryBuilder
from mission.replay.tlog import Damage, TlogError, TlogReader
from mission.replay.verify import (
    NOT_COMPARED,
    Mismatch,
    compare_commands,
    compare_tables,
    compare_updates,
    state_tables,
)
from mission.replay.whatif import WhatIfDiff, what_if

# What the telemetry-only report reads; everything else is validated but not decoded.
TELEMETRY_MSG_IDS = frozenset(
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    for name in (
        "HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE",
        "NAMED_VALUE_FLOAT", "DISTANCE_SENSOR", "COMMAND_LONG", "COMMAND_ACK", "STATUSTEXT",
        "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
    )
)  # fmt: skip
VERIFY_NEEDS = (
    "--verify needs the run's configuration to re-run the controller and compare its "
    "commands with the log: give the run directory the companion wrote (with config.toml, "
    "qtables_initial.npz and qtables_final.npz), or --config FILE [--qtables FILE] with this tlog"
)


@dataclass
class ReplayResult:
    """Everything a replay found; `to_json` is the CLI's --json line."""

    source: str
    mode: str = "telemetry"  # "verify", "replay" or "telemetry"
    messages: int = 0
    incoming: int = 0
    outgoing: int = 0
    skipped_bytes: int = 0
    damage: list[Damage] = field(default_factory=list)
    elapsed_s: float = 0.0  # reading the log and re-running the controller, one pass
    telemetry: Telemetry = field(default_factory=Telemetry)
    steps: list[Step] = field(default_factory=list)
    looked: list[Observation] = field(default_factory=list)  # sweeps before the first decision
    summary: RunSummary | None = None
    recorded_end_reason: str | None = None
    mismatches: list[Mismatch] = field(default_factory=list)
    commands_compared: int = 0
    tables_identical: bool | None = None
    what_if: list[WhatIfDiff] | None = None
    what_if_updates: int = 0
    rng_state_end: dict[str, Any] | None = None  # the policy generator after the run
    notes: list[str] = field(default_factory=list)

    @property
    def updates(self) -> int:
        return len(self.steps)

    @property
    def messages_per_s(self) -> float:
        return self.messages / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        what_if = None
        if self.what_if is not None:
            diffs = [asdict(d) for d in self.what_if]
            what_if = {"updates": self.what_if_updates, "differing": len(diffs), "diffs": diffs}
        return {
            "source": self.source,
            "mode": self.mode,
            "messages": self.messages,
            "incoming": self.incoming,
            "outgoing": self.outgoing,
            "updates": self.updates,
            "mismatches": len(self.mismatches),
            "mismatch_list": [m.to_json() for m in self.mismatches],
            "commands_compared": self.commands_compared,
            "tables_identical": self.tables_identical,
            "skipped_bytes": self.skipped_bytes,
            "damage": [asdict(d) for d in self.damage],
            "messages_per_s": round(self.messages_per_s, 1),
            "elapsed_s": round(self.elapsed_s, 4),
            "end_reason": self.summary.end_reason if self.summary else None,
            "recorded_end_reason": self.recorded_end_reason,
            "sweeps_seen": len(self.telemetry.sweeps),
            "what_if": what_if,
            "notes": self.notes,
        }


def replay_path(
    source: str | Path,
    *,
    verify: bool = False,
    qtables: Path | None = None,
    config: Path | None = None,
    settings: ReplaySettings | None = None,
    rng_state: dict[str, Any] | None = None,
) -> ReplayResult:
    """Replay a run directory or a tlog; see the module docstring. Raises ReplayError.

    On a run directory, `qtables` / `config` are what-if tables and settings; on a bare tlog,
    the recorded run's own. `rng_state`: the policy generator's state when this run began, for
    a run that followed another with the same policy object (campaign sets B-E):
    `rng_state_end` of the replay of the run before it. Without it (and without one in
    run.json) the generator starts from run.seed, as `humaq companion` starts it."""
    settings = settings or load_settings()
    inputs = resolve_inputs(source, config_path=config, qtables_path=qtables)
    if verify and inputs.config is None:
        raise ReplayError(f"{source}: {VERIFY_NEEDS}")
    cfg, r = inputs.config, settings.reader
    ident = Identity(r.companion_sysid, r.companion_compid) if cfg is None else identity_of(cfg)
    # a campaign baseline's run names its policy (run.json "policy.kind"): not HuMAQ, which
    # is the only policy replay can rebuild
    recorded_policy = dict(inputs.run_json.get("policy") or {})
    kind = recorded_policy.get("kind", POLICY_KIND_HUMAQ)
    rerun = cfg is not None and kind == POLICY_KIND_HUMAQ
    t0 = time.perf_counter()
    reader = TlogReader(inputs.tlog, msg_ids=None if rerun else TELEMETRY_MSG_IDS,
                        settings=settings.reader)  # fmt: skip
    builder = TelemetryBuilder(cfg or load_config(), (ident.sysid, ident.compid),
                               (ident.target_sysid, ident.target_compid))  # fmt: skip
    # one pass over the log: every record feeds the telemetry, the companion's commands are
    # kept for --verify, the autopilot's messages go to the replayed controller on demand
    outgoing: list[Any] = []
    messages = builder.feed(reader, outgoing.append)
    result = ReplayResult(source=str(source), recorded_end_reason=inputs.run_json.get("end_reason"))
    with gc_paused():
        first = next(messages, None) if rerun else None
        if first is not None:
            assert cfg is not None
            losses = inputs.run_json.get("link_losses") or []
            link = ReplayLink(itertools.chain([first], messages), ident, losses)
            if rng_state is not None:
                recorded_policy["rng_state"] = rng_state
            inner = build_policy(cfg, inputs.initial_state, recorded_policy)
            policy = RecordingPolicy(inner, link)
            result.summary = run_mission(
                link, cfg, policy, stop_requested=_recorded_stop(inputs, link, result),
                link_factory=link.reopen if losses else None,
                # the wall clock never moves and the reconnect backoff takes no time: wall
                # time drives only the heartbeat rate, the link-loss timer and the stall
                # watchdog, none of which the recorded decisions depend on
                wall_clock=lambda: 0.0, wall_sleep=lambda _s: None,
            )  # fmt: skip
            result.steps = policy.steps
            result.looked = policy.looked
            result.rng_state_end = inner.rng.bit_generator.state
            result.mode = "replay"
        collections.deque(messages, maxlen=0)  # the rest: telemetry after the controller stopped
        # still paused: the raw telemetry events are freed here, not scanned by the collector
        result.telemetry = builder.finish()
    try:
        reader.check_found_frames()
    except TlogError as exc:
        raise ReplayError(str(exc)) from None
    result.elapsed_s = time.perf_counter() - t0
    stats = reader.stats
    result.messages = stats.messages + stats.filtered
    result.incoming, result.outgoing = result.telemetry.incoming, result.telemetry.outgoing
    result.skipped_bytes = stats.skipped_bytes
    result.damage = list(stats.damage)
    if stats.damage:
        result.notes.append(
            f"log damaged: {stats.skipped_bytes} bytes skipped in {len(stats.damage)} region(s)"
        )
    if result.mode == "telemetry":
        result.notes.append(
            "no configuration: telemetry and head sweeps only (give --config [--qtables] to "
            "re-run the controller on this log)"
            if cfg is None or rerun
            else f"the run's policy is {kind}, not HuMAQ: telemetry and head sweeps only "
            "(replay rebuilds only the HuMAQ policy)"
        )
        return result
    if inputs.initial_state is None:
        result.notes.append("no initial tables: replayed from the seeded fresh table")
    if verify:
        result.mode = "verify"
        _verify(result, inputs, outgoing, link, inner.state_dict(), settings)
    if inputs.run_dir is not None and (qtables is not None or config is not None):
        result.what_if = what_if(
            result.steps, cfg, inputs.initial_state, qtables, config, result.looked
        )
        result.what_if_updates = len(result.steps)
    return result


def _recorded_stop(inputs: RunInputs, link: ReplayLink, result: ReplayResult) -> Callable[[], bool]:
    """The recorded run's stop request (SIGINT, a campaign's time limit), at the same point.

    The controller polls `stop_requested` at fixed places, so a stop first seen after N
    incoming messages is reproduced by answering True once N have been delivered; the
    record has to say N (run.json summary "stop_after_messages")."""
    after = (inputs.run_json.get("summary") or {}).get("stop_after_messages")
    if isinstance(after, int):
        return lambda: link.delivered >= after
    if inputs.run_json.get("end_reason") == "interrupted":
        result.notes.append(
            "the recorded run was stopped, but its record does not say when "
            "(summary.stop_after_messages): the replay runs on to the end of the log"
        )
    return lambda: False


def _verify(
    result: ReplayResult,
    inputs: RunInputs,
    outgoing: list[Any],
    link: ReplayLink,
    final_state: dict[str, Any],
    settings: ReplaySettings,
) -> None:
    vs = settings.verify
    recorded = [m for m in outgoing if m.get_type() not in NOT_COMPARED]
    replayed = [m for m in link.sent if m.get_type() not in NOT_COMPARED]
    bounds = [s.sends_before for s in result.steps]
    update_of = [bisect.bisect_right(bounds, i) for i in range(len(replayed))]
    result.commands_compared = min(len(recorded), len(replayed))
    result.mismatches += compare_commands(recorded, replayed, update_of, vs.float_tolerance)
    result.mismatches += compare_updates(inputs.recorded_updates, result.steps, vs.float_tolerance)
    if inputs.final_state is None:
        result.notes.append("no qtables_final.npz: final tables not checked")
        return
    recorded_tables, replayed_tables = state_tables(inputs.final_state), state_tables(final_state)
    table_diff = compare_tables(recorded_tables, replayed_tables, result.updates,
                                vs.table_tolerance, vs.report_max_mismatches)  # fmt: skip
    result.tables_identical = not table_diff
    result.mismatches += table_diff
