"""Mission log replay: re-run the companion's own controller and HuMAQ core on a recorded log.

Replay feeds the recorded autopilot messages, in the order the companion read them, to
`companion.controller.run_mission` through a `ReplayLink`, with a policy rebuilt from the
recorded configuration, seed and initial tables. Because the controller decides only from
the messages (vehicle time, never wall time), this re-derives every sweep, state,
arbitration, reward and Q-update, and the commands it sends can be checked against the ones
in the log (`--verify`). Nothing is written: the run directory and the user's tables are only
read.

What-if evaluation replays the recorded observations (the sweeps re-derived above) open-loop
through another policy — other tables and/or settings — and lists the updates where it would
have decided differently. It cannot re-drive the rover: the log holds only where the recorded
decisions took it.

A bare tlog (another tool's, or without configuration) still yields its telemetry and the
head sweeps seen in it (`mission.replay.telemetry`).
"""

from __future__ import annotations

import bisect
import itertools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import CompanionConfig, load_config
from companion.controller import RunSummary, run_mission
from companion.link import Identity
from companion.record import POLICY_KIND_HUMAQ
from mission.gc_pause import gc_paused
from mission.replay.inputs import ReplayError, RunInputs, resolve_inputs
from mission.replay.link import ReplayLink
from mission.replay.policy import RecordingPolicy, Step, build_policy
from mission.replay.settings import ReplaySettings, load_settings
from mission.replay.telemetry import HeadSettings, Telemetry, TelemetryBuilder
from mission.replay.tlog import Damage, TlogError, TlogReader
from mission.replay.verify import (
    NOT_COMPARED,
    Mismatch,
    compare_commands,
    compare_tables,
    compare_updates,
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


__all__ = ["ReplayError", "ReplayResult", "replay_path"]


@dataclass
class ReplayResult:
    """Everything a replay found; `to_json` is the CLI's --json line."""

    source: str
    mode: str  # "verify", "replay" or "telemetry"
    messages: int = 0
    incoming: int = 0
    outgoing: int = 0
    skipped_bytes: int = 0
    damage: list[Damage] = field(default_factory=list)
    elapsed_s: float = 0.0  # reading the log and re-running the controller, one pass
    telemetry: Telemetry = field(default_factory=Telemetry)
    steps: list[Step] = field(default_factory=list)
    summary: RunSummary | None = None
    recorded_end_reason: str | None = None
    mismatches: list[Mismatch] = field(default_factory=list)
    commands_compared: int = 0
    tables_identical: bool | None = None
    initial_tables: dict[str, np.ndarray] = field(default_factory=dict)
    final_tables: dict[str, np.ndarray] = field(default_factory=dict)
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
            "damage": [
                {"offset": d.offset, "length": d.length, "reason": d.reason} for d in self.damage
            ],
            "messages_per_s": round(self.messages_per_s, 1),
            "elapsed_s": round(self.elapsed_s, 4),
            "end_reason": self.summary.end_reason if self.summary else None,
            "recorded_end_reason": self.recorded_end_reason,
            "sweeps_seen": len(self.telemetry.sweeps),
            "what_if": None
            if self.what_if is None
            else {
                "updates": self.what_if_updates,
                "differing": len(self.what_if),
                "diffs": [
                    {"update": d.update, "recorded": d.recorded, "alternative": d.alternative}
                    for d in self.what_if
                ],
            },
            "notes": self.notes,
        }


def _identity(config: CompanionConfig | None, settings: ReplaySettings) -> Identity:
    if config is None:
        return Identity(settings.reader.companion_sysid, settings.reader.companion_compid)
    i = config.identity
    return Identity(i.sysid, i.compid, i.autopilot_sysid, i.autopilot_compid)


def _state_tables(state: dict[str, Any]) -> dict[str, np.ndarray]:
    """Flat name -> array view of a policy state (Q values and visit counts per agent)."""
    out: dict[str, np.ndarray] = {}
    for agent, entry in state.get("agents", {}).items():
        out[f"{agent} Q"] = np.asarray(entry["q"])
        out[f"{agent} visits"] = np.asarray(entry["visits"])
    for key in ("runs_completed", "updates_total"):
        if key in state:
            out[key] = np.asarray(state[key])
    return out


# -- the replay ---------------------------------------------------------------------------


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

    `rng_state`: the policy generator's state when this run began, for a run that followed
    another with the same policy object (campaign sets B-E): `rng_state_end` of the replay of
    the run before it. Without it (and without one in run.json) the generator starts from
    run.seed, as `humaq companion` starts it."""
    settings = settings or load_settings()
    inputs = resolve_inputs(source, config_path=config, qtables_path=qtables)
    if verify and not inputs.can_rerun:
        raise ReplayError(
            f"{source}: --verify needs the run's configuration to re-run the controller "
            "and compare its commands with the log: give the run directory the companion "
            "wrote (with config.toml, qtables_initial.npz and qtables_final.npz), or --config "
            "FILE [--qtables FILE] with this tlog"
        )
    alternative = inputs.run_dir is not None and (qtables is not None or config is not None)
    ident = _identity(inputs.config, settings)
    companion = (ident.sysid, ident.compid)
    autopilot = (ident.target_sysid, ident.target_compid)

    # a campaign baseline's run names its policy (run.json "policy.kind"): not HuMAQ, which
    # is the only policy replay can rebuild
    kind = (inputs.run_json.get("policy") or {}).get("kind", POLICY_KIND_HUMAQ)
    rerun = inputs.can_rerun and kind == POLICY_KIND_HUMAQ
    t0 = time.perf_counter()
    reader = TlogReader(
        inputs.tlog,
        msg_ids=None if rerun else TELEMETRY_MSG_IDS,
        settings=settings.reader,
    )
    tap = _LogTap(reader, TelemetryBuilder(_head(inputs.config), companion, autopilot))
    result = ReplayResult(source=str(source), mode="telemetry")
    result.recorded_end_reason = inputs.run_json.get("end_reason")
    with gc_paused():
        if rerun and tap.has_messages():
            assert inputs.config is not None
            losses = inputs.run_json.get("link_losses") or []
            link = ReplayLink(tap.incoming, ident, losses)
            recorded_policy = dict(inputs.run_json.get("policy") or {})
            if rng_state is not None:
                recorded_policy["rng_state"] = rng_state
            inner = build_policy(inputs.config, inputs.initial_state, recorded_policy)
            policy = RecordingPolicy(inner, link)
            result.initial_tables = policy.inner.tables()
            result.summary = run_mission(
                link,
                inputs.config,
                policy,
                stop_requested=_recorded_stop(inputs, link, result),
                link_factory=link.reopen if losses else None,
                wall_clock=_still_clock,
                wall_sleep=_no_sleep,
            )
            result.steps = policy.steps
            result.final_tables = policy.inner.tables()
            result.rng_state_end = inner.rng.bit_generator.state
            result.mode = "replay"
        tap.drain()  # the rest of the log: telemetry and commands after the controller stopped
        # still paused: the raw telemetry events are freed here, not scanned by the collector
        result.telemetry = tap.builder.finish()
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
    if result.mode == "telemetry" and inputs.can_rerun and not rerun:
        result.notes.append(
            f"the run's policy is {kind}, not HuMAQ: telemetry and head sweeps only (replay "
            "rebuilds only the HuMAQ policy)"
        )
        return result
    if result.mode == "telemetry":
        result.notes.append(
            "no configuration: telemetry and head sweeps only (give --config [--qtables] to "
            "re-run the controller on this log)"
        )
        return result
    if inputs.initial_state is None:
        result.notes.append("no initial tables: replayed from the seeded fresh table")
    if verify:
        result.mode = "verify"
        _verify(result, inputs, tap.outgoing, link, policy, settings)
    if alternative:
        result.what_if = what_if(result.steps, inputs, qtables, config)
        result.what_if_updates = len(result.steps)
    return result


def _still_clock() -> float:
    """The replayed Vehicle's wall clock, which never moves. Wall time only drives the
    heartbeat rate, the link-loss timer and the stall watchdog, none of which the recorded
    decisions depend on; a replay paused on a loaded machine must not trip the watchdog."""
    return 0.0


def _never() -> bool:
    """No stop request."""
    return False


def _no_sleep(_seconds: float) -> None:
    """The reconnect backoff in replay: the recorded link comes back at once."""


def _recorded_stop(inputs: RunInputs, link: ReplayLink, result: ReplayResult) -> Callable[[], bool]:
    """The recorded run's stop request (SIGINT, a campaign's time limit), at the same point.

    The controller polls `stop_requested` at fixed places, so a stop first seen after N
    incoming messages is reproduced by answering True once N have been delivered; the
    record has to say N (run.json summary "stop_after_messages")."""
    summary = inputs.run_json.get("summary") or {}
    after = summary.get("stop_after_messages")
    if isinstance(after, int):
        return lambda: link.delivered >= after
    if inputs.run_json.get("end_reason") == "interrupted":
        result.notes.append(
            "the recorded run was stopped, but its record does not say when "
            "(summary.stop_after_messages): the replay runs on to the end of the log"
        )
    return _never


class _LogTap:
    """One pass over the log: every record feeds the telemetry, the companion's commands are
    kept for --verify, and the autopilot's messages go to the replayed controller on demand
    (so a long log is never held in memory as message objects)."""

    def __init__(self, reader: TlogReader, builder: TelemetryBuilder) -> None:
        self.builder = builder
        self.outgoing: list[Any] = []
        self._first: Any = None
        self._gen = builder.feed(reader, self.outgoing.append)

    def has_messages(self) -> bool:
        """Whether the log holds any autopilot message (peeks at the first one)."""
        self._first = next(self._gen, None)
        return self._first is not None

    @property
    def incoming(self) -> Iterator[Any]:
        """The autopilot's messages, from the one peeked at on."""
        first, self._first = self._first, None
        return itertools.chain([first] if first is not None else [], self._gen)

    def drain(self) -> None:
        for _ in self._gen:
            pass


def _head(config: CompanionConfig | None) -> HeadSettings:
    cfg = config or load_config()
    return HeadSettings(
        servo=cfg.head.servo,
        pwm_us=tuple(cfg.head.pwm_us),
        light_name=cfg.sensors.light.name,
        rangefinder=cfg.sensors.range,
    )


def _verify(
    result: ReplayResult,
    inputs: RunInputs,
    outgoing: list[Any],
    link: ReplayLink,
    policy: RecordingPolicy,
    settings: ReplaySettings,
) -> None:
    vs = settings.verify
    recorded = [m for m in outgoing if m.get_type() not in NOT_COMPARED]
    replayed = [m for m in link.sent if m.get_type() not in NOT_COMPARED]
    bounds = [s.sends_before for s in result.steps]
    update_of = [bisect.bisect_right(bounds, i) for i in range(len(replayed))]
    result.commands_compared = min(len(recorded), len(replayed))
    result.mismatches.extend(compare_commands(recorded, replayed, update_of, vs.float_tolerance))
    result.mismatches.extend(
        compare_updates(inputs.recorded_updates, result.steps, vs.float_tolerance)
    )
    if inputs.final_state is None:
        result.notes.append("no qtables_final.npz: final tables not checked")
    else:
        table_diff = compare_tables(
            _state_tables(inputs.final_state),
            _state_tables(policy.state_dict()),
            result.updates,
            vs.table_tolerance,
            vs.report_max_mismatches,
        )
        result.tables_identical = not table_diff
        result.mismatches.extend(table_diff)
