"""Companion figures: decision latency, sweep duration, updates per wall hour, overhead.

Three measurements, all printed (nothing asserted: machines are noisy):

1. Over TCP against `python -m sitl` at the demo's speedup, exactly as `humaq demo` runs:
   decision latency (wall, from policy.decide to the first setpoint sent, p50/p99), sweep
   duration (vehicle time, p50/max), updates per wall hour.
2. In process on the virtual clock (how campaigns run): the same figures.
3. The companion alone: one in-process run records the simulator's bytes (and sim time at
   every tick), then the companion runs again and again on those bytes with no simulator
   behind its VirtualLink (the same run, as long as the companion behaves the same). Its
   wall clock follows the simulated one so heartbeats, and so the bytes sent, do not depend
   on speed. Milliseconds of companion per simulated second, best and median of --repeat.
   With PYTHONPATH set to another tree this measures that tree's companion on the same
   bytes: run it for both trees, alternately, to compare them side by side.

    .venv/bin/python bench/bench_companion.py [--updates N] [--speedup X] [--mission NAME]
        [--only tcp|virtual|alone] [--repeat K]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import companion
from companion.config import load_config, with_overrides
from companion.controller import RunSummary, run_mission
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from companion.link import VirtualLink, open_link
from mission.cli.demo import DEFAULT_SPEEDUP, SitlProcess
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
    summary = run_mission(VirtualLink(VirtualSitl(mission, seed=1).connect()), cfg, policy_for(cfg))
    report(f"in process, virtual clock ({mission})", summary)


class _Recording:
    """A ByteTransport in front of the simulator that keeps what it delivered, and when:
    each read's bytes with the (ticks, writes) seen so far, and the sim time per tick."""

    def __init__(self, sim: VirtualSitl) -> None:
        self.sim, self.endpoint = sim, sim.connect()
        self.ticks = self.writes = 0
        self.chunks: list[tuple[int, int, bytes]] = []
        self.times = [sim.time_s]
        self.sent: list[bytes] = []

    @property
    def time_s(self) -> float:
        return self.sim.time_s

    def write(self, data: bytes) -> None:
        self.sent.append(bytes(data))
        self.writes += 1
        self.endpoint.write(data)

    def read(self) -> bytes:
        data = self.endpoint.read()
        if data:
            self.chunks.append((self.ticks, self.writes, data))
        return data

    def wait(self, timeout_s: float) -> None:
        before = self.sim.time_s
        self.endpoint.wait(timeout_s)
        if self.sim.time_s != before:
            self.ticks += 1
            self.times.append(self.sim.time_s)

    def close(self) -> None:
        self.endpoint.close()


class _Playback:
    """A ByteTransport that hands the recorded bytes out once the companion has made the
    same number of waits (ticks) and writes as when they were read; checks every write."""

    def __init__(self, rec: _Recording) -> None:
        self.rec = rec
        self.ticks = self.writes = self.next = 0
        self.time_s = rec.times[0]

    def _ready(self) -> bool:
        chunks = self.rec.chunks
        if self.next >= len(chunks):
            return False
        ticks, writes, _ = chunks[self.next]
        return ticks <= self.ticks and writes <= self.writes

    def write(self, data: bytes) -> None:
        if bytes(data) != self.rec.sent[self.writes]:
            raise RuntimeError(f"write {self.writes} differs from the recorded run")
        self.writes += 1

    def read(self) -> bytes:
        out = []
        while self._ready():
            out.append(self.rec.chunks[self.next][2])
            self.next += 1
        return b"".join(out)

    def wait(self, timeout_s: float) -> None:
        if timeout_s > 0 and not self._ready():
            self.ticks += 1
            self.time_s = self.rec.times[self.ticks]

    def close(self) -> None:
        pass


def _alone_run(cfg: Any, transport: Any, run_dir: Path) -> tuple[RunSummary, float]:
    t = time.perf_counter()
    summary = run_mission(
        VirtualLink(transport), cfg, policy_for(cfg), run_dir, wall_clock=lambda: transport.time_s
    )
    return summary, time.perf_counter() - t


def bench_alone(mission: str, updates: int, repeat: int) -> None:
    cfg = make_config(mission, updates, virtual=True)
    rec = _Recording(VirtualSitl(mission, seed=1))
    with tempfile.TemporaryDirectory() as tmp:
        first, _ = _alone_run(cfg, rec, Path(tmp) / "record")
        per_sim_s = []
        for k in range(repeat):
            play = _Playback(rec)
            summary, wall = _alone_run(cfg, play, Path(tmp) / f"r{k}")
            if play.next != len(rec.chunks) or play.writes != len(rec.sent):
                raise SystemExit("the companion did not repeat the recorded run")
            per_sim_s.append(wall / summary.vehicle_time_end_s * 1e3)
    print(
        f"== the companion alone on recorded simulator bytes ({mission}, {first.updates} "
        f"updates, {first.vehicle_time_end_s:.0f} sim s, {first.link['received']} messages)"
    )
    print(f"   {min(per_sim_s):.3f} ms per sim s best, {statistics.median(per_sim_s):.3f} median "
          f"of {repeat} (companion from {Path(companion.__file__).parent})")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP)
    p.add_argument("--mission", default="indoor")
    p.add_argument("--only", choices=("tcp", "virtual", "alone"))
    p.add_argument("--repeat", type=int, default=5, help="runs of the companion alone")
    args = p.parse_args()
    if args.only in (None, "tcp"):
        bench_tcp(args.mission, args.updates, args.speedup)
    if args.only in (None, "virtual"):
        bench_virtual(args.mission, args.updates)
    if args.only in (None, "alone"):
        bench_alone(args.mission, args.updates, args.repeat)


if __name__ == "__main__":
    main()
