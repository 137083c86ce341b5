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
head sweeps seen in it (`mission.replay_telemetry`).
"""

from __future__ import annotations

import bisect
import json
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import CompanionConfig, ConfigError, load_config, with_overrides
from companion.controller import RunSummary, run_mission
from companion.humaq import (
    HuMAQ,
    HumaqConfigError,
    PolicyStateError,
    QTableError,
    load_humaq_config,
    load_state,
)
from companion.humaq.types import Decision, Observation, UpdateRecord
from companion.link import Identity
from mission import replay_telemetry
from mission.replay_link import ReplayLink
from mission.replay_settings import ReplaySettings, load_settings
from mission.replay_telemetry import Telemetry, TelemetryBuilder
from mission.replay_verify import NOT_COMPARED, Mismatch, compare_commands, compare_tables
from mission.tlog_reader import Damage, TlogError, TlogReader

TLOG_NAME = "mavlink.tlog"
CONFIG_NAME = "config.toml"
RUN_JSON = "run.json"
INITIAL_TABLES = "qtables_initial.npz"
FINAL_TABLES = "qtables_final.npz"
UPDATES_NAME = "updates.jsonl"

# What the telemetry-only report reads; everything else is validated but not decoded.
TELEMETRY_MSG_IDS = frozenset(
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    for name in (
        "HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE",
        "NAMED_VALUE_FLOAT", "DISTANCE_SENSOR", "COMMAND_LONG", "COMMAND_ACK", "STATUSTEXT",
        "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
    )
)  # fmt: skip
REPLAY_MSG_IDS = TELEMETRY_MSG_IDS  # the ids the bench times a filtered read with


class ReplayError(ValueError):
    """The input cannot be replayed (missing directory, not a tlog, damaged tables)."""


@dataclass
class RunInputs:
    """What a replay starts from; anything unknown is None."""

    tlog: Path
    run_dir: Path | None = None
    config: CompanionConfig | None = None
    initial_state: dict[str, Any] | None = None
    final_state: dict[str, Any] | None = None
    run_json: dict[str, Any] = field(default_factory=dict)
    recorded_updates: list[dict[str, Any]] = field(default_factory=list)

    @property
    def can_rerun(self) -> bool:
        """The controller can be re-run: configuration known (tables may be seeded fresh)."""
        return self.config is not None


@dataclass(frozen=True)
class Step:
    """One replayed update: what the policy saw, decided and learned."""

    obs: Observation
    decision: Decision
    next_obs: Observation
    reached_goal: bool
    record: UpdateRecord
    sends_before: int  # replayed commands (without heartbeats) sent before this decision


@dataclass(frozen=True)
class WhatIfDiff:
    """An update where the alternative policy would have decided differently."""

    update: int
    recorded: dict[str, Any]
    alternative: dict[str, Any]


@dataclass
class ReplayResult:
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


# -- inputs -------------------------------------------------------------------------------


def _load_tables(path: Path) -> dict[str, Any]:
    try:
        state, _meta = load_state(path)
    except QTableError as exc:
        raise ReplayError(str(exc)) from None
    return state


def resolve_inputs(
    source: str | Path, *, config_path: Path | None = None, qtables_path: Path | None = None
) -> RunInputs:
    """A run directory's record, or a bare tlog with an optional config and initial tables."""
    src = Path(source)
    if src.is_dir():
        tlog = src / TLOG_NAME
        if not tlog.is_file():
            raise ReplayError(f"{src}: not a run directory (expected {TLOG_NAME} in it)")
        inputs = RunInputs(tlog=tlog, run_dir=src)
        if (src / RUN_JSON).is_file():
            try:
                inputs.run_json = json.loads((src / RUN_JSON).read_text())
            except json.JSONDecodeError as exc:
                raise ReplayError(f"{src / RUN_JSON}: not valid JSON ({exc})") from None
        if (src / CONFIG_NAME).is_file():
            inputs.config = _config(src / CONFIG_NAME)
        if (src / INITIAL_TABLES).is_file():
            inputs.initial_state = _load_tables(src / INITIAL_TABLES)
        if (src / FINAL_TABLES).is_file():
            inputs.final_state = _load_tables(src / FINAL_TABLES)
        if (src / UPDATES_NAME).is_file():
            inputs.recorded_updates = _read_updates(src / UPDATES_NAME)
        return inputs
    if not src.exists():
        raise ReplayError(f"{src}: no such run directory or tlog")
    # a bare tlog: --config / --qtables describe the recorded run itself
    inputs = RunInputs(tlog=src)
    if config_path is not None:
        inputs.config = _config(config_path)
    if qtables_path is not None:
        inputs.initial_state = _load_tables(qtables_path)
    return inputs


def _config(path: Path) -> CompanionConfig:
    try:
        return load_config(path)
    except ConfigError as exc:
        raise ReplayError(str(exc)) from None


def _read_updates(path: Path) -> list[dict[str, Any]]:
    out = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            # the companion stopped mid-line (power loss): keep what came before
            if n == len(path.read_text().splitlines()):
                break
            raise ReplayError(f"{path}:{n}: not valid JSON") from None
    return out


# -- policy -------------------------------------------------------------------------------


class RecordingPolicy:
    """Wraps the replayed policy and keeps every (observation, decision, learning) step."""

    def __init__(self, inner: HuMAQ, link: ReplayLink) -> None:
        self.inner = inner
        self.link = link
        self.steps: list[Step] = []
        self._open: tuple[Observation, Decision, int] | None = None

    def begin_run(self, run_index: int) -> None:
        self.inner.begin_run(run_index)

    def decide(self, obs: Observation) -> Decision:
        decision = self.inner.decide(obs)
        self._open = (obs, decision, self.link.commands_sent)
        return decision

    def learn(self, next_obs: Observation, reached_goal: bool) -> UpdateRecord:
        record = self.inner.learn(next_obs, reached_goal)
        assert self._open is not None, "learn() without decide(): the controller broke protocol"
        obs, decision, before = self._open
        self.steps.append(Step(obs, decision, next_obs, reached_goal, record, before))
        self._open = None
        return record

    def end_run(self) -> None:
        self.inner.end_run()

    def state_dict(self) -> dict[str, Any]:
        return self.inner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.inner.load_state_dict(state)


def build_policy(
    config: CompanionConfig, state: dict[str, Any] | None, recorded: dict[str, Any] | None = None
) -> HuMAQ:
    """The policy as the companion builds it for a run (`humaq companion`): HuMAQ with the
    config's [humaq] table and a generator seeded with run.seed, then the initial tables.

    `recorded` is run.json's optional "policy" entry, for runs whose policy was made
    elsewhere (a campaign carries one policy through sets A-E): "humaq" is the effective core
    configuration, "rng_state" the generator's `bit_generator.state` when the run began."""
    recorded = recorded or {}
    try:
        hcfg = load_humaq_config(recorded.get("humaq", config.humaq))
        arbiter = state.get("arbiter") if state else None
        rng = np.random.default_rng(config.run.seed)
        policy = HuMAQ(hcfg, rng, arbiter=arbiter)
        if state is not None:
            policy.load_state_dict(state)
        if "rng_state" in recorded:
            rng.bit_generator.state = recorded["rng_state"]
    except (HumaqConfigError, PolicyStateError, KeyError, TypeError, ValueError) as exc:
        raise ReplayError(f"cannot rebuild the run's policy: {exc}") from None
    return policy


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
) -> ReplayResult:
    """Replay a run directory or a tlog; see the module docstring. Raises ReplayError."""
    settings = settings or load_settings()
    inputs = resolve_inputs(source, config_path=config, qtables_path=qtables)
    what_if = inputs.run_dir is not None and (qtables is not None or config is not None)
    ident = _identity(inputs.config, settings)
    companion = (ident.sysid, ident.compid)
    autopilot = (ident.target_sysid, ident.target_compid)

    t0 = time.perf_counter()
    reader = TlogReader(
        inputs.tlog,
        msg_ids=None if inputs.can_rerun else TELEMETRY_MSG_IDS,
        settings=settings.reader,
    )
    tap = _LogTap(reader, TelemetryBuilder(_head(inputs.config), companion, autopilot), ident)
    result = ReplayResult(source=str(source), mode="telemetry")
    result.recorded_end_reason = inputs.run_json.get("end_reason")
    if inputs.can_rerun and tap.has_messages():
        assert inputs.config is not None
        link = ReplayLink(tap.incoming, ident)
        inner = build_policy(inputs.config, inputs.initial_state, inputs.run_json.get("policy"))
        policy = RecordingPolicy(inner, link)
        result.initial_tables = policy.inner.tables()
        result.summary = run_mission(
            link, inputs.config, policy, stop_requested=_recorded_stop(inputs, link, result)
        )
        result.steps = policy.steps
        result.final_tables = policy.inner.tables()
        result.mode = "replay"
    tap.drain()  # the rest of the log: telemetry and commands after the controller stopped
    try:
        reader.check_found_frames()
    except TlogError as exc:
        raise ReplayError(str(exc)) from None
    result.elapsed_s = time.perf_counter() - t0
    stats = reader.stats
    result.telemetry = tap.builder.finish()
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
        )
        return result
    if inputs.initial_state is None:
        result.notes.append("no initial tables: replayed from the seeded fresh table")
    if verify:
        result.mode = "verify"
        _verify(result, inputs, tap.outgoing, link, policy, settings)
    if what_if:
        _what_if(result, inputs, qtables, config)
    return result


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
    return lambda: False


class _LogTap:
    """One pass over the log: every record feeds the telemetry, the companion's commands are
    kept for --verify, and the autopilot's messages go to the replayed controller on demand
    (so a long log is never held in memory as message objects)."""

    def __init__(self, reader: TlogReader, builder: TelemetryBuilder, ident: Identity) -> None:
        self.builder = builder
        self.outgoing: list[Any] = []
        self._reader = reader
        self._companion = (ident.sysid, ident.compid)
        self._autopilot = (ident.target_sysid, ident.target_compid)
        self._first: Any = None
        self._gen = self._incoming()

    def _incoming(self) -> Iterator[Any]:
        add, keep = self.builder.add, self.outgoing.append
        companion, autopilot = self._companion, self._autopilot
        for rec in self._reader:
            add(rec)
            if rec.source == autopilot:
                yield rec.message
            elif rec.source == companion:
                keep(rec.message)

    def has_messages(self) -> bool:
        """Whether the log holds any autopilot message (peeks at the first one)."""
        self._first = next(self._gen, None)
        return self._first is not None

    @property
    def incoming(self) -> Iterator[Any]:
        if self._first is not None:
            yield self._first
            self._first = None
        yield from self._gen

    def drain(self) -> None:
        for _ in self._gen:
            pass


def _head(config: CompanionConfig | None) -> replay_telemetry.HeadSettings:
    cfg = config or load_config()
    return replay_telemetry.HeadSettings(
        servo=cfg.head.servo,
        pwm_us=tuple(cfg.head.pwm_us),
        light_name=cfg.sensors.light.name,
        range_sensor_id=cfg.sensors.range.sensor_id,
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
    replayed = [s.msg for s in link.sent if s.msg.get_type() not in NOT_COMPARED]
    bounds = [s.sends_before for s in result.steps]
    update_of = [bisect.bisect_right(bounds, i) for i in range(len(replayed))]
    result.commands_compared = min(len(recorded), len(replayed))
    result.mismatches.extend(compare_commands(recorded, replayed, update_of, vs.float_tolerance))
    result.mismatches.extend(_compare_updates(inputs.recorded_updates, result.steps, vs))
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


def _compare_updates(recorded: list[dict[str, Any]], steps: list[Step], vs: Any) -> list[Mismatch]:
    """The per-update log against the replayed updates: sweeps, decision, rewards."""
    out: list[Mismatch] = []
    if not recorded:
        return out
    for rec, step in zip(recorded, steps, strict=False):
        n = step.record.index
        pairs = {
            "sweep.light": (rec["sweep"]["light"], list(step.obs.sweep.light)),
            "sweep.range_cm": (rec["sweep"]["range_cm"], list(step.obs.sweep.range_cm)),
            "decision.sector": (rec["decision"]["sector"], step.decision.sector),
            "decision.speed_level": (rec["decision"]["speed_level"], step.decision.speed_level),
            "decision.shutdown": (rec["decision"]["shutdown"], step.decision.shutdown),
            "rewards": (rec["rewards"], step.record.rewards),
        }
        for what, (a, b) in pairs.items():
            if not _close(a, b, vs.float_tolerance):
                out.append(Mismatch("update", n, what, a, b))
    if len(recorded) != len(steps):
        out.append(
            Mismatch("update", min(len(recorded), len(steps)), "number of updates",
                     len(recorded), len(steps))
        )  # fmt: skip
    return out


def _close(a: Any, b: Any, tol: float) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return set(a) == set(b) and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return abs(float(a) - float(b)) <= tol
    return a == b


# -- what-if ------------------------------------------------------------------------------


def _decision_json(d: Decision) -> dict[str, Any]:
    return {"shutdown": d.shutdown, "sector": d.sector, "speed_level": d.speed_level}


def _what_if(
    result: ReplayResult, inputs: RunInputs, qtables: Path | None, config: Path | None
) -> None:
    """Run the recorded observations through the alternative policy, open loop."""
    assert inputs.config is not None
    alt_cfg = inputs.config
    if config is not None:
        try:
            overrides = tomllib.loads(Path(config).read_text())
            alt_cfg = with_overrides(inputs.config, overrides)
        except (OSError, tomllib.TOMLDecodeError, ConfigError) as exc:
            raise ReplayError(f"{config}: cannot use as alternative settings: {exc}") from None
    state = _load_tables(qtables) if qtables is not None else inputs.initial_state
    alt = build_policy(alt_cfg, state)
    alt.begin_run(alt_cfg.run.run_index)
    diffs: list[WhatIfDiff] = []
    threshold = alt_cfg.goal.light_threshold
    for step in result.steps:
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
    result.what_if = diffs
    result.what_if_updates = len(result.steps)
