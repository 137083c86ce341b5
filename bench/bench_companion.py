"""Companion figures: decision latency, sweep duration, updates per wall hour, overhead.

Two measurements, both printed (nothing asserted: machines are noisy):

1. Over TCP against `python -m sitl` at the demo's speedup, exactly as `humaq demo` runs:
   decision latency (wall, from policy.decide to the first setpoint sent, p50/p99), sweep
   duration (vehicle time, p50/max), updates per wall hour.
2. In process on the virtual clock (how campaigns run): simulated seconds per wall second,
   split into the simulator's share and the companion's (per received message).

    .venv/bin/python bench/bench_companion.py [--updates N] [--speedup X] [--mission NAME]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from companion.config import load_config, with_overrides
from companion.controller import RunSummary, run_mission
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from companion.link import VirtualLink, open_link
from mission.demo import DEFAULT_SPEEDUP, SitlProcess
from sitl.missions import load_mission
from sitl.virtual import VirtualSitl


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def make_config(mission: str, updates: int, *, virtual: bool):
    m = load_mission(mission)
    extra = {"goal": {"light_threshold": m.goal.light_threshold}, "run": {"max_updates": updates}}
    if virtual:
        extra["watchdog"] = {"stall_timeout_s": 0.0}
    return with_overrides(load_config(), extra)


def policy_for(cfg) -> HuMAQ:
    return HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(cfg.run.seed))


def report(title: str, s: RunSummary) -> None:
    if not s.updates:
        raise SystemExit(f"{title}: the run made no update ({s.end_reason}: {s.detail})")
    lat_ms = [x * 1000 for x in s.decision_latency_s]
    sweeps = s.sweep_s[1:] or s.sweep_s  # the first starts from an unknown head position
    print(f"== {title}")
    print(f"   run: {s.updates} updates, end {s.end_reason}, {s.sim_time_s:.1f} s vehicle time, "
          f"{s.wall_time_s:.2f} s wall")  # fmt: skip
    print(f"   decision latency (sense->setpoint, wall): p50 {percentile(lat_ms, 50):.2f} ms, "
          f"p99 {percentile(lat_ms, 99):.2f} ms over {len(lat_ms)} decisions")  # fmt: skip
    print(f"   sweep duration (vehicle time): p50 {statistics.median(sweeps):.3f} s, "
          f"max {max(sweeps):.3f} s (first sweep {s.sweep_s[0]:.3f} s)")  # fmt: skip
    print(f"   updates per wall hour: {s.updates / s.wall_time_s * 3600:.0f}")
    print(f"   setpoint timeouts: {s.setpoint_timeouts}, setpoints sent: {s.setpoints_sent}, "
          f"messages received: {s.link['received']}")  # fmt: skip


def bench_tcp(mission: str, updates: int, speedup: float) -> None:
    cfg = make_config(mission, updates, virtual=False)
    sitl = SitlProcess(mission, speedup, seed=1)
    try:
        link = open_link(sitl.url)
        try:
            summary = run_mission(link, cfg, policy_for(cfg))
        finally:
            link.close()
    finally:
        sitl.stop()
    report(f"TCP against python -m sitl at {speedup:g}x ({mission})", summary)


def bench_virtual(mission: str, updates: int) -> None:
    cfg = make_config(mission, updates, virtual=True)
    sim = VirtualSitl(mission, seed=1)
    sim_wall = [0.0]
    step = sim.step

    def timed_step() -> None:
        t = time.perf_counter()
        step()
        sim_wall[0] += time.perf_counter() - t

    sim.step = timed_step  # type: ignore[method-assign]
    summary = run_mission(VirtualLink(sim.connect()), cfg, policy_for(cfg))
    report(f"in process, virtual clock ({mission})", summary)
    total = summary.wall_time_s
    companion = total - sim_wall[0]
    n = summary.link["received"]
    print(f"   simulated s per wall s: {summary.vehicle_time_end_s / total:.0f} overall; "
          f"companion alone {summary.vehicle_time_end_s / companion:.0f}, simulator alone "
          f"{summary.vehicle_time_end_s / sim_wall[0]:.0f}")  # fmt: skip
    print(f"   companion wall time per received message: {companion / n * 1e6:.1f} us "
          f"({n / summary.vehicle_time_end_s:.0f} messages per simulated s)")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP)
    p.add_argument("--mission", default="indoor")
    args = p.parse_args()
    bench_tcp(args.mission, args.updates, args.speedup)
    bench_virtual(args.mission, args.updates)


if __name__ == "__main__":
    main()
