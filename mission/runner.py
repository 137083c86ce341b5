"""One run, simulator and companion in one process on the virtual clock.

The companion talks to `sitl.virtual.VirtualSitl` through its own `VirtualLink` over the
in-memory byte transport, so every MAVLink frame is encoded and decoded as over a socket, but
time advances only when the companion waits: nothing sleeps and the same seeds give the same
run bit for bit. Success is judged by ground truth (distance from the rover to the lamp), not
by what the companion believes.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import tomlconf
from companion.config import CompanionConfig, load_config, with_overrides
from companion.controller import INTERRUPTED, run_mission
from companion.humaq.types import Observation, Policy, UpdateRecord
from companion.link import VirtualLink
from mission.gc_pause import gc_paused
from sitl.missions import Mission, load_mission
from sitl.virtual import VirtualSitl

# The simulator's settings under every in-process run, beneath the campaign's [runner.sim]:
# only the streams the companion reads (sitl.streams "companion"): nobody else is on this link,
# and runs recorded before the simulator streamed ArduPilot's whole default set rebuild exactly.
RUNNER_SIM_CONFIG: dict[str, Any] = {"streams": {"default_set": "companion"}}
TIME_LIMIT = "time_limit"  # end reason: the simulated clock passed the run's time limit
EMBEDDED_SUFFIX = "(embedded)"  # how sitl.missions marks an embedded mission's source


@dataclass(frozen=True)
class RunResult:
    """What a campaign keeps of one run (the full record lies in `run_dir`)."""

    mission: str
    method: str
    trial: int
    set_index: int  # 0 = set A
    sim_seed: int
    policy_seed: int
    reached_goal: bool  # ground truth: distance to the lamp <= the mission's goal radius
    updates: int
    sim_time_s: float
    contacts: int
    end_reason: str
    final_distance_m: float
    wall_s: float
    run_dir: str
    # agent -> (entries increased, entries decreased) vs the trial's initial (set A) table
    q_changes: dict[str, tuple[int, int]] = field(default_factory=dict)
    # the run's own update limit (the mission's, or a campaign's [runner.companion] override):
    # the report counts a run that did not reach the goal at this many updates (censored);
    # 0 = not known (a record written before runs kept their limit)
    update_limit: int = 0
    # Hunger: the updates decided on a low battery (Case I), and the Hunger agent's values of
    # (battery low, continue) and (battery low, shut down) when the run ended ([] for a
    # method without that table)
    low_battery_updates: int = 0
    hunger_low_q: list[float] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly dict (results.jsonl line)."""
        data = asdict(self)
        data["q_changes"] = {k: list(v) for k, v in self.q_changes.items()}
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunResult:
        """Inverse of `to_json`; a missing field is a clear error."""
        try:
            q = {k: (int(v[0]), int(v[1])) for k, v in data.get("q_changes", {}).items()}
            return cls(**{**data, "q_changes": q})
        except TypeError as exc:
            raise ValueError(f"run result: {exc} (got keys {sorted(data)})") from exc


def write_results(path: Path, results: list[RunResult]) -> None:
    """One JSON object per line, in (trial, set) order."""
    ordered = sorted(results, key=lambda r: (r.trial, r.set_index))
    path.write_text("".join(json.dumps(r.to_json(), sort_keys=True) + "\n" for r in ordered))


def read_results(path: Path) -> list[RunResult]:
    """Read a results.jsonl, naming the file and line of a damaged record."""
    results = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            results.append(RunResult.from_json(json.loads(line)))
        except ValueError as exc:
            raise ValueError(f"{path}:{n}: {exc}") from exc
    return results


def mission_ref(mission: Mission) -> str:
    """How run.json names the mission for `load_mission` (replay's plots): the embedded
    name, or the file's absolute path (a run directory is read from anywhere)."""
    if mission.source.endswith(EMBEDDED_SUFFIX):
        return mission.source.removesuffix(EMBEDDED_SUFFIX).strip().removesuffix(".toml")
    path = Path(mission.source)
    return str(path.resolve()) if path.is_file() else mission.name


def companion_config_for(
    mission: Mission, run_index: int, policy_seed: int, settings: dict[str, Any]
) -> CompanionConfig:
    """The companion's defaults, told what the mission says (goal threshold, update limit),
    the run's index and seed, and the campaign's companion overrides ([runner.companion])."""
    overrides = {
        "goal": {"light_threshold": mission.goal.light_threshold},
        "run": {
            "seed": int(policy_seed),
            "max_updates": int(mission.limits.max_updates),
            "run_index": int(run_index),
            "save_every_updates": 0,  # the campaign keeps the tables in memory between sets
        },
    }
    config = load_config(overrides=overrides)
    extra = settings.get("companion") or {}
    return with_overrides(config, extra) if extra else config


@dataclass(frozen=True)
class VirtualVehicle:
    """A fresh simulator on the virtual clock, the companion's link to it, and the
    `run_mission` keyword arguments that run the companion on it as campaigns do."""

    sim: VirtualSitl
    link: VirtualLink
    run_kwargs: dict[str, Any]  # stop_requested, wall_clock, connect_url


def virtual_vehicle(
    mission: Mission, sim_seed: int, sim_overrides: dict[str, Any] | None, time_limit_s: float
) -> VirtualVehicle:
    """The in-process world of a run (campaigns' and the gym env's alike, so that the same
    seed and decisions give the same run in both): the simulator with RUNNER_SIM_CONFIG under
    `sim_overrides`, a stop once its clock reaches `time_limit_s`, and its clock as the
    companion's wall clock, so the heartbeat, link-loss and watchdog timers tick with the run
    and a loaded machine cannot change what is sent (the same seed gives the same tlog)."""
    sim = VirtualSitl(
        mission, seed=int(sim_seed), config=tomlconf.merge(RUNNER_SIM_CONFIG, sim_overrides or {})
    )
    core = sim.sim  # read directly by the callbacks below, polled after every message
    return VirtualVehicle(
        sim,
        VirtualLink(sim.connect()),
        {
            "stop_requested": lambda: core.time_s >= time_limit_s,
            "wall_clock": lambda: core.time_s,
            "connect_url": f"virtual:{mission.name}?seed={sim_seed}",
        },
    )


def run_once(
    *,
    mission: str | Mission,
    method: str,
    policy: Policy,
    run_index: int,
    sim_seed: int,
    policy_seed: int,
    run_dir: Path,
    trial: int = 0,
    settings: dict[str, Any] | None = None,
) -> RunResult:
    """One run of `policy` on a fresh simulator; the record goes to `run_dir`.

    `settings` is the campaign's [runner] table (`max_sim_time_s`, optional `sim` / `companion`
    overrides). The run ends as the companion decides (goal by its light threshold, update
    limit, hunger) or at the time limit; whether the goal was reached is ground truth.
    """
    settings = settings or {}
    m = mission if isinstance(mission, Mission) else load_mission(mission)
    config = companion_config_for(m, run_index, policy_seed, settings)
    time_limit = min(
        m.limits.max_time_s, float(settings.get("max_sim_time_s", m.limits.max_time_s))
    )
    world = virtual_vehicle(m, sim_seed, settings.get("sim"), time_limit)
    sim, link = world.sim, world.link
    low_battery = 0

    def count_low_battery(rec: UpdateRecord, obs: Observation) -> None:
        nonlocal low_battery
        if obs.battery_low:  # decided on a low battery: Case I
            low_battery += 1

    wall0 = time.perf_counter()
    try:
        with gc_paused():
            summary = run_mission(
                link,
                config,
                policy,
                run_dir,
                on_update=count_low_battery,
                record_extra={"mission": mission_ref(m)},
                **world.run_kwargs,
            )
    finally:
        link.close()
    wall = time.perf_counter() - wall0
    truth = sim.truth()
    reason = summary.end_reason
    if reason == INTERRUPTED and sim.time_s >= time_limit:
        reason = TIME_LIMIT
    return RunResult(
        mission=m.name,
        method=method,
        trial=trial,
        set_index=run_index,
        sim_seed=int(sim_seed),
        policy_seed=int(policy_seed),
        reached_goal=bool(truth.lamp_distance_m <= m.goal.radius_m),
        updates=summary.updates,
        sim_time_s=float(summary.sim_time_s),
        contacts=int(truth.contacts),
        end_reason=reason,
        final_distance_m=float(truth.lamp_distance_m),
        wall_s=wall,
        run_dir=str(run_dir),
        update_limit=int(config.run.max_updates),
        low_battery_updates=low_battery,
    )
