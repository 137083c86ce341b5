"""The companion above the link alone: pump, waits, sensors, controller, on decoded messages.

One in-process run (`mission.runner.run_once`'s setup) records every message the companion's
link handed out (and None for an empty poll) with the simulated time after each receive.
Then the companion runs again and again on those message objects through a stand-in link
that neither decodes nor encodes: what is timed is only Vehicle.pump, the waits, the sensor
handlers, the head, the controller and the policy. The wall clock and the stop source follow
the recorded simulated time, so the replayed run takes the same path as long as the
companion behaves the same (checked: the same sends, updates and end reason as the record).

    .venv/bin/python bench/bench_pump.py [--mission indoor] [--seed 1] [--repeat 5]
    .venv/bin/python bench/bench_pump.py --save rec.pkl --repeat 0   # record only
    .venv/bin/python bench/bench_pump.py --load rec.pkl --repeat 1   # e.g. under callgrind

A saved record (pickled messages) lets two trees be measured on the same input, and keeps
the simulator out of a callgrind count.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import time
from collections import deque
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.controller import RunSummary, run_mission
from companion.link import LinkCounters, VirtualLink
from mission.campaign import load_settings
from mission.methods import build_policy
from mission.runner import companion_config_for
from sitl.missions import load_mission
from sitl.virtual import VirtualSitl

Record = list[tuple[Any, float]]  # (message or None, simulated time after the receive)


class _Clock:
    """The simulated time of the last receive: the run's wall clock and stop source."""

    def __init__(self) -> None:
        self.time_s = 0.0


class _RecordingLink(VirtualLink):
    """A VirtualLink that notes what each receive handed out and when."""

    def __init__(self, sim: VirtualSitl) -> None:
        super().__init__(sim.connect())
        self._sim = sim
        self.record: Record = []

    def recv(self, timeout_s: float) -> Any:
        msg = super().recv(timeout_s)
        self.record.append((msg, self._sim.sim.time_s))
        return msg


class _PlaybackLink:
    """Hands out the recorded messages in order; sends are counted, not encoded."""

    def __init__(self, record: Record, clock: _Clock) -> None:
        self._items = deque(record)
        self._clock = clock
        self.counters = LinkCounters()
        self.recorder = None
        self.queued = 0
        self.closed = False
        self.mav = mavlink.MAVLink(None)
        self.sent_types: list[str] = []

    def recv(self, timeout_s: float) -> Any:
        msg, self._clock.time_s = self._items.popleft()
        if msg is not None:
            self.counters.received += 1
        return msg

    def send(self, msg: Any) -> None:
        self.counters.sent += 1
        self.sent_types.append(msg.get_type())

    def close(self) -> None:
        self.closed = True


def _setup(mission: str, seed: int) -> tuple[Any, Any, float, dict[str, Any]]:
    settings = load_settings()
    m = load_mission(mission)
    runner = settings.get("runner") or {}
    config = companion_config_for(m, 0, seed, runner)
    limit = min(m.limits.max_time_s, float(runner.get("max_sim_time_s", m.limits.max_time_s)))
    return m, config, limit, settings


def record_run(mission: str, seed: int) -> tuple[Record, RunSummary]:
    """One real in-process run; what its link handed out."""
    m, config, limit, settings = _setup(mission, seed)
    sim = VirtualSitl(m, seed=seed, config=(settings.get("runner") or {}).get("sim") or None)
    link = _RecordingLink(sim)
    policy = build_policy("humaq", settings["methods"]["humaq"], seed)
    summary = run_mission(
        link,
        config,
        policy,
        stop_requested=lambda: sim.time_s >= limit,
        wall_clock=lambda: sim.sim.time_s,
    )
    link.close()
    return link.record, summary


def replay_run(mission: str, seed: int, record: Record) -> tuple[RunSummary, _PlaybackLink]:
    """The companion once more on the recorded messages."""
    _m, config, limit, settings = _setup(mission, seed)
    clock = _Clock()
    link = _PlaybackLink(record, clock)
    policy = build_policy("humaq", settings["methods"]["humaq"], seed)
    summary = run_mission(
        link,  # type: ignore[arg-type]
        config,
        policy,
        stop_requested=lambda: clock.time_s >= limit,
        wall_clock=lambda: clock.time_s,
    )
    return summary, link


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default="indoor")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--save", help="write the record (pickle) here")
    p.add_argument("--load", help="replay this record instead of recording one")
    args = p.parse_args()
    if args.load:
        with open(args.load, "rb") as f:
            record, first = pickle.load(f)  # a file this script wrote
    else:
        record, first = record_run(args.mission, args.seed)
    if args.save:
        with open(args.save, "wb") as f:
            pickle.dump((record, first), f)
    walls = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        summary, link = replay_run(args.mission, args.seed, record)
        walls.append(time.perf_counter() - t0)
        same = (summary.updates, summary.end_reason, summary.setpoints_sent) == (
            first.updates,
            first.end_reason,
            first.setpoints_sent,
        )
        if not same or link.counters.sent != first.link["sent"]:
            raise SystemExit(f"replay diverged: {summary} vs {first}")
    pumps = len(record)
    if not walls:
        return
    print(
        f"{args.mission} seed {args.seed}: {pumps} pumps, {first.updates} updates, "
        f"{first.vehicle_time_end_s:.0f} sim s; companion above the link "
        f"best {min(walls) * 1e3:.1f} ms, median {statistics.median(walls) * 1e3:.1f} ms "
        f"({min(walls) / pumps * 1e6:.2f} us per pump)"
    )


if __name__ == "__main__":
    main()
