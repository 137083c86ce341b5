"""The run: connect -> preflight -> GUIDED + arm -> {sweep, decide, act, sweep, learn} -> HOLD.

`run_mission` drives any `Policy` (HuMAQ or a baseline) over any `Link`. Every decision,
wait and send is a function of the received messages, the configuration, the seed and the
initial tables (vehicle time from time_boot_ms, never wall time), so replay that feeds the
recorded messages back reproduces the run. Whatever ends the run, the tables are saved and
the vehicle is left stopped in HOLD if the companion still has it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from companion.config import CompanionConfig
from companion.head import Head, SensorTimeout
from companion.humaq.types import Decision, Observation, Policy, Sweep, UpdateRecord
from companion.link import Link, LinkError, LinkLost
from companion.record import (
    RunRecord,
    check_run_dir,
    check_table_path,
    describe_policy,
    load_policy,
    save_policy,
)
from companion.sensors import Sensors
from companion.vehicle import (
    GUIDED,
    CommandFailed,
    ConnectError,
    ControlLost,
    PreflightError,
    Vehicle,
    VehicleError,
    WatchdogStall,
    heading_error_deg,
    wrap_deg,
)

log = logging.getLogger(__name__)
# the vehicle's STATUSTEXT severity (MAV_SEVERITY: emergency, alert, critical, error, warning,
# notice, info, debug) as a logging level
STATUSTEXT_LEVELS = (
    logging.CRITICAL, logging.CRITICAL, logging.CRITICAL, logging.ERROR,
    logging.WARNING, logging.INFO, logging.INFO, logging.DEBUG,
)  # fmt: skip

# end reasons (run.json, --json, RunSummary.end_reason)
GOAL = "goal"
HUNGER = "hunger_shutdown"
UPDATE_LIMIT = "update_limit"
LOSS_OF_CONTROL = "loss_of_control"
LINK_LOST = "link_lost"
INTERRUPTED = "interrupted"
WATCHDOG = "watchdog"
PREFLIGHT = "preflight_failed"
CONNECT_FAILED = "connect_failed"
ERROR = "error"


@dataclass
class RunSummary:
    """What a run achieved and why it ended (the CLI's --json line and run.json summary)."""

    reached_goal: bool
    updates: int
    sim_time_s: float  # vehicle seconds from taking control to the end (time to goal)
    end_reason: str
    run_dir: str | None
    detail: str = ""
    wall_time_s: float = 0.0
    vehicle_time_end_s: float = 0.0  # the autopilot's clock (time since boot) at the end
    setpoint_timeouts: int = 0
    setpoints_sent: int = 0
    sweep_s: list[float] = field(default_factory=list)
    decision_latency_s: list[float] = field(default_factory=list)  # wall: sense -> setpoint
    link: dict[str, Any] = field(default_factory=dict)
    # values the vehicle and sensor layers refused (implausible, out of range, other names)
    rejected: dict[str, int] = field(default_factory=dict)
    # autopilot messages in the tlog before the stop request was honoured (None: no stop)
    stop_after_messages: int | None = None

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("sweep_s")
        d.pop("decision_latency_s")
        # (sysid, compid) keys are not JSON: a heartbeat from another system on the link
        # made the --json summary line raise TypeError after the run
        beats = d.get("link", {}).get("foreign_heartbeats")
        if beats:
            d["link"]["foreign_heartbeats"] = {f"{s}/{c}": t for (s, c), t in beats.items()}
        return d


class StopRequested(Exception):
    """SIGINT/SIGTERM (or the caller) asked the run to end."""


class _Run:
    def __init__(
        self,
        link: Link,
        config: CompanionConfig,
        policy: Policy,
        record: RunRecord | None,
        *,
        on_update: Callable[[UpdateRecord, Observation], None] | None,
        stop_requested: Callable[[], bool],
        link_factory: Callable[[], Link] | None,
        qtables_path: Path | None,
        wall_clock: Callable[[], float] = time.monotonic,
        wall_sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        self.policy = policy
        self.record = record
        self.on_update = on_update
        self._stop_source = stop_requested
        self.link_factory = link_factory
        self.qtables_path = qtables_path
        self.wall_clock = wall_clock
        self.wall_sleep = wall_sleep
        # the stop point as a position in the log (see stop_requested), and what it counts
        self.stop_after_messages: int | None = None
        self._no_stop_at: int | None = None  # messages consumed at the last "no" answer
        self._earlier_received = 0  # messages of links given up before the current one
        # run.json "link_losses": each link's end and each failed reopen, in order, so that
        # replay can end its link where this one ended and reopen as often (see note_link_end)
        self.link_losses: list[dict[str, Any]] = []
        self._ended_link: Link | None = None
        self.sensors = Sensors(config.sensors)
        self.vehicle = self._make_vehicle(link)
        self.head = Head(self.vehicle, config.head)
        self.updates = 0
        self.sweep_s: list[float] = []
        self.latency_s: list[float] = []
        self.started = False
        self.control_time_s: float | None = None  # vehicle time when control was taken
        # the decided-but-not-learned step (observation, action record), kept across a
        # link loss so a resumed run closes it instead of deciding twice
        self._open: tuple[Observation, dict[str, Any]] | None = None
        self._save_meta = {"seed": config.run.seed}

    def _make_vehicle(self, link: Link) -> Vehicle:
        return Vehicle(
            link,
            self.config,
            self.sensors,
            wall_clock=self.wall_clock,
            on_statustext=lambda sev, text: log.log(
                STATUSTEXT_LEVELS[min(max(sev, 0), 7)], "vehicle: %s", text
            ),
        )

    # -- phases -----------------------------------------------------------------------------

    def start(self) -> None:
        v = self.vehicle
        v.connect()
        log.info("connected: autopilot heartbeat received")
        self._bring_up()

    def _bring_up(self) -> None:
        v = self.vehicle
        for problem in v.request_streams():
            log.warning("%s", problem)
        v.wait_ready()
        found = v.preflight()
        log.info("preflight ok: %s", ", ".join(f"{k}={v:g}" for k, v in found.items()))
        # Park the head where the first sweep starts before taking control: a servo conflict
        # is refused before the rover is ours, and the first sweep needs no worst-case slew
        # from an unknown position.
        settled = self.head.move_to(0)
        v.sleep(max(0.0, settled - (v.time_s or 0.0)))
        v.take_control()
        if self.control_time_s is None:
            self.control_time_s = v.time_s
        log.info("in control: GUIDED, armed")

    def observe(self) -> Observation:
        self._check_stop()
        t0 = self.vehicle.time_s or 0.0
        sweep = self.head.sweep()
        self.sweep_s.append(sweep.time_s - t0)
        b = self.sensors.battery
        return Observation(sweep, b.voltage, b.low, b.critical)

    def loop(self) -> str:
        """Run updates until an end condition; resumable after a link loss (see `_open`)."""
        cfg = self.config
        if not self.started:
            self.policy.begin_run(cfg.run.run_index)
            self.started = True
            for _ in range(cfg.head.start_sweeps - 1):
                self.policy.look(self.observe())
            obs = self.observe()
        else:
            # Resumed after a link loss: a fresh sweep closes the step that was under way
            # (the action was taken; this is what followed it), or starts afresh.
            obs = self.observe()
            if self._open is not None and self._close_step(self._open, obs):
                return GOAL
        while True:
            if self._goal(obs.sweep):
                return GOAL
            if cfg.run.max_updates and self.updates >= cfg.run.max_updates:
                return UPDATE_LIMIT
            self._check_stop()
            wall0 = time.perf_counter()
            decision = self.policy.decide(obs)
            if decision.shutdown:
                self.vehicle.hold_position()
                rec = self.policy.learn(obs, False)
                self._log_update(rec, obs, obs, {"shutdown": True})
                return HUNGER
            # Open before acting: a link loss during the act still leaves a step to close.
            self._open = (obs, {"sector": decision.sector, "interrupted": True})
            self._open = (obs, self.act(decision, obs.sweep, wall0))
            next_obs = self.observe()
            if self._close_step(self._open, next_obs):
                return GOAL
            obs = next_obs

    def _close_step(self, step: tuple[Observation, dict[str, Any]], next_obs: Observation) -> bool:
        """policy.learn + record for the open step; True if `next_obs` is the goal."""
        obs, act = step
        reached = self._goal(next_obs.sweep)
        rec = self.policy.learn(next_obs, reached)
        self._open = None
        self._log_update(rec, obs, next_obs, act)
        return reached

    def _goal(self, sweep: Sweep) -> bool:
        return max(sweep.light) >= self.config.goal.light_threshold

    def _log_update(
        self, rec: UpdateRecord, obs: Observation, next_obs: Observation, act: dict[str, Any]
    ) -> None:
        self.updates += 1
        if self.record is not None:
            self.record.write_update(rec, obs, next_obs, act)
        if self.on_update is not None:
            # the observation the decision was made on: its sweep, heading and the states in
            # `rec` belong together (the rewards in `rec` came from `next_obs`)
            self.on_update(rec, obs)
        every = self.config.run.save_every_updates
        if every > 0 and self.updates % every == 0:
            self.save_tables()

    def act(self, decision: Decision, sweep: Sweep, wall0: float) -> dict[str, Any]:
        """Turn to the chosen sector's absolute heading, drive one step, stop."""
        v = self.vehicle
        m = self.config.motion
        st = self.config.steering
        if decision.sector is None:
            v.hold_position()
            self.latency_s.append(time.perf_counter() - wall0)
            v.sleep(m.stop_s)
            return {"sector": None, "target_heading_deg": None, "speed_m_s": 0.0}
        # Computed once from the heading the sweep was taken at; re-sent as an absolute target.
        target = wrap_deg(sweep.heading_deg + 45.0 * decision.sector)
        speed = m.speed_m_s(decision.speed_level)
        turned = True
        t_start = v.time_s or 0.0
        if st.turn_in_place and decision.sector != 0:
            v.set_target(target, 0.0)
            self.latency_s.append(time.perf_counter() - wall0)
            look_from = self._look_ahead()  # the head move overlaps the turn
            turned = v.wait_until(
                lambda: (
                    abs(heading_error_deg(target, v.heading_deg())) <= st.turn_tolerance_deg
                    or self.stop_requested()
                ),
                st.turn_timeout_s,
            )
            self._check_stop()
        else:
            v.set_target(target, speed)
            self.latency_s.append(time.perf_counter() - wall0)
            look_from = self._look_ahead()
        v.set_target(target, speed)
        t_drive = v.time_s or 0.0
        end = t_drive + m.step_s

        def blocked() -> bool:
            if look_from is None:
                return False  # the head is not looking ahead: no cut-short evidence
            r = self.sensors.range.latest
            return r is not None and r.time_s >= look_from and r.value <= m.zone0_cm

        v.wait_until(lambda: (v.time_s or 0.0) >= end or blocked() or self.stop_requested(),
                     m.step_s + 1.0)  # fmt: skip
        cut = blocked()
        v.set_target(target, 0.0)
        v.sleep(m.stop_s)
        self._check_stop()
        return {
            "sector": decision.sector,
            "target_heading_deg": target,
            "speed_m_s": speed,
            "turned": turned,
            "turn_s": t_drive - t_start,
            "drive_s": (v.time_s or 0.0) - t_drive - m.stop_s,
            "cut_short": cut,
        }

    def _look_ahead(self) -> float | None:
        """Point the head at the bow for the drive (motion.look_ahead); the vehicle time
        from which its range readings are valid, or None when the head stays where it is."""
        return self.head.move_to(0) if self.config.motion.look_ahead else None

    def _check_stop(self) -> None:
        if self.stop_requested():
            raise StopRequested("stop requested (SIGINT/SIGTERM)")

    def messages_consumed(self) -> int:
        """Autopilot messages in the tlog before the controller's current point: those of
        earlier links, and those of this link handed out (not the ones still queued)."""
        link = self.vehicle.link
        return self._earlier_received + link.counters.received - link.queued

    def stop_requested(self) -> bool:
        """The caller's stop request, honoured only where replay can place it again.

        Replay reproduces the stop by answering yes once `stop_after_messages` messages
        have been delivered, so a yes must come at the first poll after a message: a request
        seen while nothing was consumed since the last "no" (the simulator ticked, or SIGINT
        arrived, between two polls) waits for the next message. Once yes, always yes."""
        if self.stop_after_messages is not None:
            return True
        consumed = self.messages_consumed()
        if not self._stop_source() or consumed == self._no_stop_at:
            self._no_stop_at = consumed
            return False
        self.stop_after_messages = consumed
        return True

    def note_link_end(self, exc: BaseException | None = None) -> None:
        """The current link is gone: record where the controller stood in the log
        (`after_messages`), how many of its messages were queued but never handed out
        (`skipped`, in the tlog after that point), and whether a command's send found it
        gone (`on_send`: that send is not in the log, replay must fail it too; a HEARTBEAT's
        does not count, replay sends those on no clock of the run's)."""
        link = self.vehicle.link
        if link is self._ended_link:  # once per link
            return
        self._ended_link = link
        sending = exc.sending if isinstance(exc, LinkLost) else None
        on_send = sending is not None and sending != "HEARTBEAT"
        self._note_loss(
            {"after_messages": self.messages_consumed(), "skipped": link.queued, "on_send": on_send}
        )

    def _note_loss(self, entry: dict[str, Any]) -> None:
        self.link_losses.append(entry)
        if self.record is not None:
            self.record.set_entry("link_losses", self.link_losses)

    def stop_seen(self) -> bool:
        """Whether a stop was asked for, now or already (no waiting for a message: for the
        link-down paths, where replay cannot follow anyway)."""
        if self.stop_after_messages is None and self._stop_source():
            self.stop_after_messages = self.messages_consumed()
        return self.stop_after_messages is not None

    # -- ending -----------------------------------------------------------------------------

    def save_tables(self) -> None:
        meta = {**self._save_meta, "updates": self.updates}
        if self.qtables_path is not None:
            save_policy(self.policy, self.qtables_path, meta)
        if self.record is not None:
            save_policy(self.policy, self.record.qtables_final, meta)

    def reconnect(self) -> bool:
        """After link loss: backoff, reopen, and resume only if the vehicle is still ours."""
        rc = self.config.link.reconnect
        exc: Exception
        if not rc.enabled or self.link_factory is None:
            return False
        delay = rc.backoff_initial_s
        for attempt in range(1, rc.attempts + 1):
            if self.stop_seen():
                return False  # Ctrl-C also stops a local simulator: do not wait for it
            log.warning("link lost: reconnect attempt %d/%d in %g s", attempt, rc.attempts, delay)
            self.wall_sleep(delay)  # wall: the link is down, there is no vehicle time
            try:
                link = self.link_factory()
            except LinkError as exc:
                log.warning("reconnect failed: %s", exc)
                self._note_loss({"open_failed": True})
                delay = min(delay * 2, rc.backoff_max_s)
                continue
            if self.record is not None:
                link.recorder = self.record.tlog
            self._earlier_received += self.vehicle.link.counters.received
            self.vehicle = self._make_vehicle(link)
            self.head = Head(self.vehicle, self.config.head)
            try:
                self.vehicle.connect()
            except (VehicleError, LinkError) as exc:  # LinkLost: the link dropped again
                log.warning("reconnect failed: %s", exc)
                self.note_link_end(exc)
                link.close()
                delay = min(delay * 2, rc.backoff_max_s)
                continue
            if not rc.resume:
                return False
            v = self.vehicle
            v.wait_until(
                lambda: self.vehicle.mode is not None, self.config.command.confirm_timeout_s
            )
            for problem in v.request_streams():
                log.warning("%s", problem)
            v.wait_streams()
            if v.mode == GUIDED and v.armed:
                v.in_control = True  # still GUIDED and armed: the vehicle was never taken
                v.hold_position()
                return True
            if self.config.run.retake_guided:
                self._bring_up()
                return True
            log.warning("reconnected, but the vehicle is in mode %s: not taking it back", v.mode)
            return False
        return False


def run_mission(
    link: Link,
    config: CompanionConfig,
    policy: Policy,
    run_dir: str | Path | None = None,
    *,
    qtables_path: str | Path | None = None,
    on_update: Callable[[UpdateRecord, Observation], None] | None = None,
    stop_requested: Callable[[], bool] | None = None,
    link_factory: Callable[[], Link] | None = None,
    connect_url: str = "",
    record_extra: dict[str, Any] | None = None,
    wall_clock: Callable[[], float] = time.monotonic,
    wall_sleep: Callable[[float], None] = time.sleep,
) -> RunSummary:
    """One run of `policy` on the vehicle behind `link`; never raises for a vehicle problem.

    `qtables_path`: the user's Q-table file, loaded at start (missing -> the policy's fresh
    seeded table; damaged -> QTableError raised before anything is commanded) and saved at
    the end and every `run.save_every_updates`; None leaves every user file untouched
    (replay). `run_dir`: where the run record goes (None: no record). `link_factory` reopens
    the link after a loss (reconnect policy in [link.reconnect]). `record_extra`: more
    run.json entries from the caller (the mission it ran). `wall_clock`: every Vehicle's
    wall clock (heartbeat rate, link-loss timer, stall watchdog); replay passes a still one.
    `wall_sleep`: the reconnect backoff's sleep (replay: none).

    Before anything is sent: the table file must be writable and the run directory makable
    (RunPathError otherwise), and the tables must load (QTableError).
    """
    wall_start = time.perf_counter()
    qpath = Path(qtables_path) if qtables_path is not None else None
    if qpath is not None:
        check_table_path(qpath)
    if run_dir is not None:
        check_run_dir(Path(run_dir))
    loaded = load_policy(policy, qpath)
    record = None
    if run_dir is not None:
        record = RunRecord(
            Path(run_dir),
            config,
            seed=config.run.seed,
            connect_url=connect_url,
            extra={
                "qtables_path": str(qpath) if qpath else None,
                "qtables_start": loaded,
                "policy": describe_policy(policy),  # after loading: the run's starting state
                **(record_extra or {}),
            },
        )
        save_policy(policy, record.qtables_initial, {"seed": config.run.seed})
        if link.recorder is None:
            link.recorder = record.tlog
    run = _Run(
        link,
        config,
        policy,
        record,
        on_update=on_update,
        stop_requested=stop_requested or (lambda: False),
        link_factory=link_factory,
        qtables_path=qpath,
        wall_clock=wall_clock,
        wall_sleep=wall_sleep,
    )
    reason, detail = ERROR, ""
    exc: BaseException
    try:
        try:
            run.start()
        except PreflightError as exc:
            reason, detail = PREFLIGHT, str(exc)
            raise _Done from None
        except (ConnectError, LinkLost) as exc:
            reason, detail = CONNECT_FAILED, str(exc)
            raise _Done from None
        while True:
            try:
                reason = run.loop()
                break
            except LinkLost as exc:
                run.note_link_end(exc)
                run.vehicle.release()
                run.save_tables()
                if run.reconnect():
                    log.info("reconnected: resuming")
                    continue
                reason = INTERRUPTED if run.stop_seen() else LINK_LOST
                detail = str(exc)
                break
    except _Done:
        pass
    except ControlLost as exc:
        reason, detail = LOSS_OF_CONTROL, str(exc)
    except WatchdogStall as exc:
        reason, detail = WATCHDOG, str(exc)
    except StopRequested as exc:
        reason, detail = INTERRUPTED, str(exc)
    except KeyboardInterrupt:
        reason, detail = INTERRUPTED, "KeyboardInterrupt"
    except LinkLost as exc:
        run.note_link_end(exc)
        reason, detail = LINK_LOST, str(exc)
    except (VehicleError, SensorTimeout, CommandFailed, LinkError) as exc:
        reason, detail = ERROR, f"{type(exc).__name__}: {exc}"
    finally:
        v = run.vehicle
        try:
            if v.in_control:
                v.finish(disarm=config.run.disarm_at_end)
        except (VehicleError, LinkError) as exc:
            detail = f"{detail}; leaving control failed: {exc}".lstrip("; ")
        if run.started:
            policy.end_run()
        if run.started:
            run.save_tables()
        summary = RunSummary(
            reached_goal=reason == GOAL,
            updates=run.updates,
            sim_time_s=(v.time_s or 0.0) - (run.control_time_s or v.time_s or 0.0),
            vehicle_time_end_s=v.time_s or 0.0,
            end_reason=reason,
            run_dir=str(record.dir) if record else None,
            detail=detail,
            wall_time_s=time.perf_counter() - wall_start,
            setpoint_timeouts=v.setpoint_timeouts,
            setpoints_sent=v.setpoints_sent,
            sweep_s=run.sweep_s,
            decision_latency_s=run.latency_s,
            link=asdict(v.link.counters),
            stop_after_messages=run.stop_after_messages,
            rejected={
                "telemetry": v.telemetry_rejected,
                "heartbeat": v.heartbeats_refused,
                "battery": run.sensors.battery.rejected,
                "light": getattr(run.sensors.light, "rejected", 0),
                "light_other_names": getattr(run.sensors.light, "other_names", 0),
            },
        )
        if record is not None:
            record.close(summary.to_json())
    return summary


class _Done(Exception):
    """Internal: a phase ended the run with its reason already set."""
