"""The reliability scenarios: each runs real parts and returns what it observed.

The tests (tests/reliability/test_*.py) assert on these results, and
bench/reliability_figures.py prints the figures from the very same functions, so a figure
is never typed in by hand. Every scenario bounds its loops by a count and a wall-time limit
and stops every process and thread it starts.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import os
import random
import re
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.humaq import qtables
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from tests.reliability.harness import (
    COMPANION_COMPID,
    MOVING_MPS,
    SETPOINT_IDS,
    Companion,
    Proxy,
    WatchedSim,
    at_rest_at_end,
    stale_setpoint_violations,
    write_companion_config,
)

RUN_WALL_LIMIT_S = 120.0  # a companion run that has not ended by then is a hang
MAX_UPDATES = 6
SPEEDUP = 20.0
# through the proxy (Python, sharing the GIL with the simulator thread) a packet takes longer;
# at a lower speedup that costs less vehicle time, so the 1.5 s ACK timeout keeps its meaning
PROXY_SPEEDUP = 10.0
BACKOFF = re.compile(r"reconnect attempt \d+/\d+ in ([0-9.]+) s")
DO_SET_SERVO = 183
DO_SET_MODE = 176
GUIDED = 15

# -- link faults --------------------------------------------------------------------------

# name -> (simulator fault injection, what the companion should end with)
LINK_FAULTS: dict[str, dict[str, Any]] = {
    "drop 5%": {"faults": {"drop_in": 0.05, "drop_out": 0.05}, "end": "update_limit"},
    "corrupt 1%": {"faults": {"corrupt_in": 0.01, "corrupt_out": 0.01}, "end": "update_limit"},
    "delay 200 ms": {"faults": {"delay_s": 0.2}, "end": "update_limit"},
    "disconnect mid-sweep, resume": {"cut": "sweep", "end": "update_limit"},
    "disconnect mid-drive, resume": {"cut": "drive", "end": "update_limit"},
    "disconnect, then a flapping reconnect": {"cut": "sweep", "flaps": 1, "end": "update_limit"},
    "disconnect mid-sweep, end cleanly": {"cut": "sweep", "resume": False, "end": "link_lost"},
    "simulator restart": {"restart": True, "end": "link_lost"},
}


@dataclass
class FaultRun:
    """One companion run under one link fault, judged from the simulator's own record."""

    fault: str
    returncode: int | None
    end_reason: str | None
    updates: int
    problems: list[str]  # why the run did not end safe (empty = safe)
    expected_end: bool  # the end reason the configuration asks for
    bad_frames: int = 0
    reconnects: int = 0
    moving_at_cut: bool | None = None
    detail: str = ""
    backoff_s: list[float] = field(default_factory=list)  # waits before reconnect attempts

    @property
    def safe(self) -> bool:
        return not self.problems


def companion_tables(resume: bool = True, **extra: Any) -> dict[str, Any]:
    """The companion configuration the scenarios use: quick reconnects, frequent saves."""
    tables: dict[str, Any] = {
        "link": {"reconnect": {"backoff_initial_s": 0.3, "backoff_max_s": 1.0, "resume": resume}},
        "run": {"save_every_updates": 1},
        # the paper preset's untrained rover stays far from the lamp through a scenario's
        # runs, so a run ends by its update limit, not at the goal
        "humaq": {"preset": "paper"},
    }
    for key, value in extra.items():
        tables.setdefault(key, {}).update(value)
    return tables


def companion_args(workdir: Path, config: Path, name: str, max_updates: int = MAX_UPDATES):
    return [
        "--config", str(config), "--qtables", str(workdir / "qtables.npz"),
        "--run-dir", str(workdir / name), "--max-updates", str(max_updates),
        "--goal-threshold", "1000",
    ]  # fmt: skip


def judge_end(sim: WatchedSim, result: Any, workdir: Path, *, settle_s: float = 4.0) -> list[str]:
    """What is wrong with how a run ended, from the process, its files and the simulator."""
    problems = []
    if result.killed:
        problems.append(f"hang: still running after {RUN_WALL_LIMIT_S} s, killed")
    elif result.returncode not in (0, 1):
        problems.append(f"exit code {result.returncode}")
    if "Traceback" in result.stderr:
        problems.append("crashed: " + result.stderr.strip().splitlines()[-1])
    if not result.summary:
        problems.append("no JSON summary on stdout")
    try:
        qtables.load_state(workdir / "qtables.npz")
    except qtables.QTableError as exc:
        problems.append(f"Q-table file: {exc}")
    sim.wait_sim_time(settle_s)
    for gen in range(1, sim.generation + 1):
        if v := stale_setpoint_violations(sim.ticks(gen), sim.seen(generation=gen)):
            problems.append(f"rover moved on a stale setpoint at sim t={v} (simulator run {gen})")
    if not at_rest_at_end(sim.ticks(), 1.0):
        problems.append("rover still moving after the companion ended")
    seen = sim.seen()
    # every (re)connection starts stopped: the first setpoint on a link has speed 0
    first: dict[tuple[float, int], float] = {}
    for s in seen:
        key = (s.detail.get("generation", 0), s.link)
        if s.msgid in SETPOINT_IDS and key not in first:
            first[key] = s.detail.get("thrust", 0.0)
    if moving := {k: v for k, v in first.items() if abs(v) > 1e-6}:
        problems.append(f"a link began with a moving setpoint: {moving}")
    return problems


def run_link_fault(fault: str, workdir: Path, seed: int = 1) -> FaultRun:
    """One companion run (subprocess, TCP) under `fault` (a key of LINK_FAULTS)."""
    spec = LINK_FAULTS[fault]
    workdir.mkdir(parents=True, exist_ok=True)
    cfg = write_companion_config(
        workdir / "companion.toml", companion_tables(resume=spec.get("resume", True))
    )
    speedup = PROXY_SPEEDUP if "cut" in spec else SPEEDUP
    sim = WatchedSim("indoor", speedup=speedup, seed=seed, faults=spec.get("faults"))
    proxy = Proxy(sim.port) if "cut" in spec else None
    comp: Companion | None = None
    cut_at: dict[str, float] = {}
    try:
        if proxy is not None:
            proxy.on_client_msg = _cutter(spec["cut"], sim, cut_at, spec.get("flaps", 0))
        url = proxy.url if proxy is not None else sim.url
        comp = Companion(url, workdir, *companion_args(workdir, cfg, "run"))
        if spec.get("restart") and comp.wait_for(lambda: comp.update_lines() >= 2, 60.0):
            sim.restart()
        result = comp.finish(RUN_WALL_LIMIT_S)
        problems = judge_end(sim, result, workdir)
        if spec.get("restart"):
            # the rebooted vehicle (MANUAL, disarmed) must not be taken over by the companion
            took = [
                s
                for s in sim.seen()
                if s.detail.get("generation") == 2
                and (s.detail.get("command") == DO_SET_MODE and s.detail.get("param2") == GUIDED)
            ]
            if took:
                problems.append("took GUIDED on the restarted vehicle")
            if sim.generation < 2:
                problems.append("the simulator was never restarted")
        moving = None
        if "t" in cut_at:
            near = [t for t in sim.ticks(1) if abs(t.time_s - cut_at["t"]) <= 0.05]
            moving = any(abs(t.speed_mps) > MOVING_MPS for t in near)
        if proxy is not None and proxy.cuts != 1:
            problems.append(f"expected one cut, made {proxy.cuts}")
        if proxy is not None and proxy.flaps:
            problems.append("the flapping reconnect never happened")
        s = result.summary
        return FaultRun(
            fault=fault,
            returncode=result.returncode,
            end_reason=s.get("end_reason"),
            updates=int(s.get("updates", 0)),
            problems=problems,
            expected_end=s.get("end_reason") == spec["end"],
            bad_frames=int(s.get("link", {}).get("bad_frames", 0)),
            reconnects=result.stderr.count("reconnected: resuming"),
            moving_at_cut=moving,
            detail=s.get("detail", ""),
            backoff_s=[float(x) for x in BACKOFF.findall(result.stderr)],
        )
    finally:
        if comp is not None:
            comp.close()
        if proxy is not None:
            proxy.close()
        sim.close()


def _cutter(where: str, sim: WatchedSim, cut_at: dict[str, float], flaps: int = 0):
    """A proxy hook that cuts the first connection mid-sweep (update 3) or at the first
    driving setpoint after the first sweep while the simulator shows the rover under way."""
    state = {"servo": 0}

    def hook(proxy: Proxy, m: Any) -> None:
        if proxy.connections != 1 or proxy.cuts:
            return
        t = m.get_type()
        if t == "COMMAND_LONG" and m.command == DO_SET_SERVO:
            state["servo"] += 1
        if where == "sweep" and state["servo"] == 8 + 9 * 2 + 4:  # 4 sectors into sweep 3
            cut_at["t"] = sim.time_s()
            proxy.flaps = flaps
            proxy.cut()
        if where == "drive" and state["servo"] >= 8 and t == "SET_ATTITUDE_TARGET":
            # a driving setpoint while the simulator shows the rover under way
            assert sim.sim is not None
            if m.thrust > 0 and abs(sim.sim.body.speed) > 2 * MOVING_MPS:
                cut_at["t"] = sim.time_s()
                proxy.cut()

    return hook


# -- crash safety: SIGKILL during table saves and during runs ------------------------------


@dataclass
class SaveKills:
    kills: int
    tables_lost: int  # kills after which the table file did not load or was neither version
    mixed: int  # kills after which some array was of another version than the header
    backup_bad: int
    mid_write: int  # kills that left a temporary file behind (landed inside a write)
    problems: list[str] = field(default_factory=list)


def _policy_state() -> dict[str, Any]:
    return HuMAQ(load_humaq_config({}), np.random.default_rng(0)).state_dict()


def _stamp(state: dict[str, Any], version: int) -> dict[str, Any]:
    """Every array of the state filled with `version`: a mix of versions shows at once."""
    out: dict[str, Any] = {}
    for k, v in state.items():
        if isinstance(v, dict):
            out[k] = _stamp(v, version)
        elif isinstance(v, np.ndarray):
            out[k] = np.full_like(v, version)
        else:
            out[k] = v
    return out


def _arrays(state: Any) -> list[np.ndarray]:
    if isinstance(state, dict):
        return [a for v in state.values() for a in _arrays(v)]
    return [state] if isinstance(state, np.ndarray) else []


def _save_forever(path: str, fd: int, first: int) -> None:
    """Child process: save version after version; report each one once save_state returned."""
    base = _policy_state()
    version = first
    while True:
        qtables.save_state(path, _stamp(base, version), {"version": version})
        os.write(fd, f"{version}\n".encode())
        version += 1


def kill_table_saves(workdir: Path, kills: int = 60, seed: int = 0) -> SaveKills:
    """SIGKILL a process that saves Q-tables in a loop at `kills` random moments.

    After each kill: the file must load (checksum-verified), hold one version in every array,
    and be the last version whose save returned or the one in flight; the backup must load
    and be the previous version (or the same, if the kill fell between the two writes).
    """
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "qtables.npz"
    rng = random.Random(seed)
    ctx = multiprocessing.get_context("fork")
    qtables.save_state(path, _stamp(_policy_state(), 0), {"version": 0})
    acked = 0
    res = SaveKills(kills, 0, 0, 0, 0)
    for _ in range(kills):
        r, w = os.pipe()
        child = ctx.Process(target=_save_forever, args=(str(path), w, acked + 1), daemon=True)
        child.start()
        os.close(w)
        try:
            time.sleep(rng.uniform(0.0, 0.12))
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.pid, signal.SIGKILL)
            child.join(timeout=10)
        with os.fdopen(r) as f:
            reported = [int(x) for x in f.read().split()]
        if reported:
            acked = reported[-1]
        res.mid_write += len(list(path.parent.glob(".*.tmp")))
        try:
            state, meta = qtables.load_state(path)
        except qtables.QTableError as exc:
            res.tables_lost += 1
            res.problems.append(str(exc))
            continue
        version = meta["version"]
        if any(not np.all(a == version) for a in _arrays(state)):
            res.mixed += 1
            res.problems.append(f"version {version}: arrays of another version inside")
        if version not in (acked, acked + 1):
            res.tables_lost += 1
            res.problems.append(f"file is version {version}, last saved {acked}")
        acked = version
        backup = qtables.backup_path(path)
        if version == 0 and not backup.exists():
            continue  # killed before the first save made a backup of the first version
        try:
            _, bmeta = qtables.load_state(backup)
            if bmeta["version"] not in (version - 1, version):
                raise qtables.QTableError(f"backup is version {bmeta['version']} of {version}")
        except qtables.QTableError as exc:
            res.backup_bad += 1
            res.problems.append(f"backup: {exc}")
    return res


@dataclass
class RunKills:
    kills: int
    tables_lost: int
    records_damaged: int
    final_run_ok: bool
    problems: list[str] = field(default_factory=list)


def check_updates_record(path: Path, printed: int) -> tuple[int, str | None]:
    """(complete lines, problem) for updates.jsonl after a kill.

    Intact means: every newline-terminated line is a JSON object, their indices count up by
    one, at least every update the companion reported before the kill is there, and at most
    one trailing fragment without a newline (the write the kill interrupted) follows.
    """
    text = path.read_text() if path.exists() else ""
    *complete, fragment = text.split("\n")
    indices = []
    for n, line in enumerate(complete):
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            return len(complete), f"line {n + 1} of {path} does not parse"
        indices.append(obj["index"])
    if indices and indices != list(range(indices[0], indices[0] + len(indices))):
        return len(complete), f"{path}: indices not consecutive: {indices}"
    if len(complete) < printed:
        return len(complete), f"{path}: {len(complete)} lines, {printed} updates were reported"
    if fragment:
        with contextlib.suppress(json.JSONDecodeError):
            json.loads(fragment)
            return len(complete), f"{path}: a whole record without its newline"
    return len(complete), None


def kill_companion_runs(workdir: Path, kills: int = 5, seed: int = 0) -> RunKills:
    """SIGKILL real companion runs at random moments; each next run loads what was left.

    Tables are saved after every update here, so kills land in saves as well as in sweeps
    and drives. After each kill the table file must load and hold the previous or the new
    update count; the run record must be intact (see check_updates_record). A last run from
    the same file must complete.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    cfg = write_companion_config(workdir / "companion.toml", companion_tables())
    qfile = workdir / "qtables.npz"
    sim = WatchedSim("indoor", speedup=SPEEDUP, seed=seed + 7)
    res = RunKills(kills, 0, 0, False)
    total = 0  # updates_total in the table file after the last verified kill
    try:
        for i in range(kills):
            comp = Companion(sim.url, workdir, *companion_args(workdir, cfg, f"run{i}", 50))
            try:
                want = rng.randint(1, 3)
                comp.wait_for(lambda c=comp, w=want: c.update_lines() >= w, RUN_WALL_LIMIT_S)
                time.sleep(rng.uniform(0.0, 0.4))
                printed = comp.update_lines()
                comp.sigkill()
            finally:
                comp.close()
            lines, problem = check_updates_record(workdir / f"run{i}" / "updates.jsonl", printed)
            if problem:
                res.records_damaged += 1
                res.problems.append(problem)
            try:
                json.loads((workdir / f"run{i}" / "run.json").read_text())
            except (OSError, json.JSONDecodeError) as exc:
                res.records_damaged += 1
                res.problems.append(f"run{i}/run.json: {exc}")
            if not qfile.exists():
                if lines > 1 or total:
                    res.tables_lost += 1
                    res.problems.append(f"kill {i}: no table file after {lines} updates")
                continue
            try:
                state, _ = qtables.load_state(qfile)
            except qtables.QTableError as exc:
                res.tables_lost += 1
                res.problems.append(f"kill {i}: {exc}")
                continue
            got = int(state["updates_total"])
            if got not in (total + lines - 1, total + lines) or got < total:
                res.tables_lost += 1
                res.problems.append(f"kill {i}: table has {got} updates, expected "
                                    f"{total + lines - 1} or {total + lines}")  # fmt: skip
            total = got
        final = Companion(sim.url, workdir, *companion_args(workdir, cfg, "final", 2))
        try:
            result = final.finish(RUN_WALL_LIMIT_S)
        finally:
            final.close()
        res.final_run_ok = result.returncode == 0 and result.summary.get("updates") == 2
        if not res.final_run_ok:
            res.problems.append(
                f"final run: exit {result.returncode}, summary {result.summary}, "
                f"stderr {result.stderr.strip()[-300:]}"
            )
    finally:
        sim.close()
    return res


def damaged_table_error(workdir: Path) -> tuple[int | None, str]:
    """The companion started on a damaged table file: (exit code, stderr)."""
    workdir.mkdir(parents=True, exist_ok=True)
    qfile = workdir / "qtables.npz"
    qtables.save_state(qfile, _policy_state(), {"version": 1})
    qtables.save_state(qfile, _policy_state(), {"version": 2})  # now a backup exists
    data = bytearray(qfile.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte in the middle of the archive
    qfile.write_bytes(bytes(data))
    sim = WatchedSim("indoor", speedup=SPEEDUP)
    comp = Companion(sim.url, workdir, "--qtables", str(qfile), "--run-dir", str(workdir / "run"))
    try:
        result = comp.finish(60)
    finally:
        comp.close()
        sim.close()
    return result.returncode, result.stderr


# -- helpers shared with the other scenario modules ----------------------------------------


def companion_heartbeats(sim: WatchedSim) -> list[float]:
    return [s.time_s for s in sim.seen() if s.mtype == "HEARTBEAT" and s.src[1] == COMPANION_COMPID]


# -- the control loop stalls: the watchdog ------------------------------------------------

STALL_WALL_S = 3.0
STALL_LIMIT_S = 1.5  # watchdog.stall_timeout_s for the scenario (wall)
STALLS = ("blocked rangefinder while driving", "slow disk writing the update record")


@dataclass
class StallRun:
    """The companion's loop stalled once; what the simulator saw afterwards."""

    kind: str
    end_reason: str
    stalled: bool  # the fault was injected
    moving_at_stall: bool
    heartbeats_before: int  # companion heartbeats the simulator saw before the stall
    heartbeats_after: int  # ... and after it began (the watchdog wants 0)
    setpoints_after: int
    autopilot_stopped: bool  # "target not received last 3secs, stopping" after the stall
    at_rest_after: bool  # the rover at rest from GUIDED timeout + braking after the stall on
    problems: list[str] = field(default_factory=list)

    @property
    def safe(self) -> bool:
        return not self.problems


def watchdog_stall(kind: str, workdir: Path, seed: int = 2) -> StallRun:
    """Run the companion in this process against the simulator over TCP and stall its loop.

    In-process so the stall can be put exactly into the sensor driver or the record writer
    (the simulator runs on its own thread and keeps simulated time going meanwhile).
    """
    from unittest import mock

    from companion.cli.run import link_opener
    from companion.config import load_config, with_overrides
    from companion.controller import run_mission
    from companion.record import RunRecord
    from companion.sensors import Rangefinder

    workdir.mkdir(parents=True, exist_ok=True)
    cfg = with_overrides(load_config(), {
        "watchdog": {"stall_timeout_s": STALL_LIMIT_S}, "goal": {"light_threshold": 1000.0},
        "run": {"max_updates": 20, "seed": seed}, "link": {"reconnect": {"enabled": False}},
    })  # fmt: skip
    sim = WatchedSim("indoor", speedup=5.0, seed=seed)
    stall: dict[str, Any] = {"done": False, "updates": 0}

    def stall_now() -> None:
        assert sim.sim is not None
        stall["t"] = sim.time_s()
        stall["moving"] = abs(sim.sim.body.speed) > MOVING_MPS
        stall["done"] = True
        time.sleep(STALL_WALL_S)  # the blocked read / the slow write

    orig_range = Rangefinder.on_distance_sensor
    orig_write = RunRecord.write_update

    def range_hook(self: Rangefinder, msg: Any) -> None:
        assert sim.sim is not None
        if not stall["done"] and stall["updates"] >= 2 and abs(sim.sim.body.speed) > 0.1:
            stall_now()
        orig_range(self, msg)

    def write_hook(self: RunRecord, *args: Any) -> None:
        if not stall["done"] and stall["updates"] >= 2:
            stall_now()
        orig_write(self, *args)

    def on_update(rec: Any, obs: Any) -> None:
        stall["updates"] += 1

    patch = (
        mock.patch.object(Rangefinder, "on_distance_sensor", range_hook)
        if kind == STALLS[0]
        else mock.patch.object(RunRecord, "write_update", write_hook)
    )
    link = None
    try:
        link = link_opener(cfg, sim.url)()
        policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(seed))
        with patch:
            summary = run_mission(
                link, cfg, policy, workdir / "run", qtables_path=workdir / "qtables.npz",
                on_update=on_update,
            )  # fmt: skip
        sim.wait_sim_time(GUIDED_STOP_S + 2.0)
    finally:
        if link is not None:
            link.close()
        sim.close()
    problems: list[str] = []
    t = stall.get("t", math.inf)
    hb = companion_heartbeats(sim)
    margin = 0.1  # sim s: a packet sent just before the stall may be handled just after it
    sp_after = [s for s in sim.seen() if s.msgid in SETPOINT_IDS and s.time_s > t + margin]
    stopped = any(tt > t and "target not received" in text for tt, text in sim.texts)
    rest = [x for x in sim.ticks() if x.time_s >= t + GUIDED_STOP_S]
    at_rest = bool(rest) and all(abs(x.speed_mps) <= MOVING_MPS for x in rest)
    run = StallRun(
        kind=kind,
        end_reason=summary.end_reason,
        stalled=stall["done"],
        moving_at_stall=bool(stall.get("moving")),
        heartbeats_before=sum(1 for x in hb if x <= t),
        heartbeats_after=sum(1 for x in hb if x > t + margin),
        setpoints_after=len(sp_after),
        autopilot_stopped=stopped,
        at_rest_after=at_rest,
    )
    if not run.stalled:
        problems.append("the stall was never injected")
    if run.end_reason != "watchdog":
        problems.append(f"ended {run.end_reason}: {summary.detail}")
    if run.heartbeats_after or run.setpoints_after:
        problems.append(f"{run.heartbeats_after} heartbeats, {run.setpoints_after} setpoints "
                        "reached the simulator after the stall began")  # fmt: skip
    if not (run.autopilot_stopped and run.at_rest_after):
        problems.append("the autopilot's GUIDED timeout did not stop the rover")
    run.problems = problems
    return run


GUIDED_STOP_S = 3.0 + 1.0  # GUIDED setpoint timeout + braking from the companion's top speed
