"""Figure: tlog reading / replay throughput against a plain pymavlink loop, same file, one run.

Writes a large tlog (default 250 000 messages) of realistic companion-run traffic encoded with
pymavlink — vehicle telemetry at the stream rates the companion requests, the Lua LIGHT value,
and the companion's own setpoints, servo commands and heartbeat — then reads it

  1. with `mavutil.mavlink_connection(tlog)` / `recv_msg()` (the baseline),
  2. with `mission.replay.tlog.TlogReader` decoding every message,
  3. with `TlogReader` decoding only the position messages (the others CRC-checked, not
     decoded: what a trajectory plot needs).

Then it records a real companion run against the in-process simulator (default 650 updates,
over 200 000 messages) and times, on that run's tlog, the same baseline against a full
`humaq replay --verify` (reader + the companion's controller + HuMAQ + verification).
Contenders alternate `--repeat` times; best and median rates are printed with their ratio to
the baseline (the machine is shared, so single timings are noisy).

    .venv/bin/python bench/bench_replay.py [--messages N] [--updates N] [--run RUN_DIR]
"""

from __future__ import annotations

import argparse
import os
import statistics
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

# the companion's stream requests, the Lua script's 20 Hz LIGHT, the companion's 4 Hz setpoint
# keep-alive, servo commands and 1 Hz heartbeat: name -> (Hz, sent by the companion, the
# message at vehicle time t ms for the k-th record, head sector s)
TRAFFIC = {
    "HEARTBEAT": (1, False, lambda t, k, s: mav.MAVLink_heartbeat_message(10, 3, 129, 15, 4, 3)),
    "SYS_STATUS": (1, False, lambda t, k, s: mav.MAVLink_sys_status_message(
        0, 0, 0, 500, 8100 - k % 300, 120, 80, 0, 0, 0, 0, 0, 0)),
    "BATTERY_STATUS": (1, False, lambda t, k, s: mav.MAVLink_battery_status_message(
        0, 0, 3, 32767, [8100 - k % 300] + [65535] * 9, 120, -1, -1, 80)),
    "SYSTEM_TIME": (1, False, lambda t, k, s: mav.MAVLink_system_time_message(
        1_765_000_000_000_000 + t * 1000, t)),
    "ATTITUDE": (10, False, lambda t, k, s: mav.MAVLink_attitude_message(
        t, 0.01, -0.02, 0.5 + s * 0.78, 0.0, 0.0, 0.1)),
    "VFR_HUD": (4, False, lambda t, k, s: mav.MAVLink_vfr_hud_message(0.4, 0.4, 45 * s, 20, 0, 0)),
    "GLOBAL_POSITION_INT": (10, False, lambda t, k, s: mav.MAVLink_global_position_int_message(
        t, -353632610 + k, 1491652300 + k, 584000, 0, 30, 20, 0, 4500 * s)),
    "LOCAL_POSITION_NED": (10, False, lambda t, k, s: mav.MAVLink_local_position_ned_message(
        t, k * 0.01, k * 0.005, 0.0, 0.3, 0.1, 0.0)),
    "DISTANCE_SENSOR": (20, False, lambda t, k, s: mav.MAVLink_distance_sensor_message(
        t, 3, 255, 40 + k % 215, 1, 0, 0, 0)),
    "SERVO_OUTPUT_RAW": (10, False, lambda t, k, s: mav.MAVLink_servo_output_raw_message(
        t * 1000, 0, 1500, 1500, 1500, 1500, 0, 0, 0, 0, 1000 + 125 * s)),
    "NAMED_VALUE_FLOAT": (20, False, lambda t, k, s: mav.MAVLink_named_value_float_message(
        t, b"LIGHT", 200.0 + (k * 37) % 800)),
    "SET_ATTITUDE_TARGET": (4, True, lambda t, k, s: mav.MAVLink_set_attitude_target_message(
        t, 1, 1, 7, [0.92, 0, 0, 0.38], 0, 0, 0, 0.25)),
    "COMMAND_LONG": (2, True, lambda t, k, s: mav.MAVLink_command_long_message(
        1, 1, 183, 0, 9, 1000 + 125 * s, 0, 0, 0, 0, 0)),
    "COMPANION_HEARTBEAT": (1, True, lambda t, k, s: mav.MAVLink_heartbeat_message(
        18, 8, 0, 0, 4, 3)),
}  # fmt: skip
TICK_S = 0.05  # generation step: the fastest rate above
RUN_MISSION = "grassland"
RUN_SEED = 1
POSITION_IDS = frozenset(
    {mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT}
)
UNREACHABLE_LIGHT = 5000.0  # above the 10-bit sensor's range: the run never ends at the goal


def write_traffic(path: Path, n_messages: int) -> int:
    """Write a tlog of `n_messages` records of realistic traffic; returns its size in bytes."""
    vehicle = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    companion = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    every = {name: max(1, round(1 / (hz * TICK_S))) for name, (hz, _, _) in TRAFFIC.items()}
    chunks: list[bytes] = []
    wall_us = 1_765_000_000_000_000
    tick = 0
    while len(chunks) < n_messages:
        t_ms = int(tick * TICK_S * 1000)
        for name, (_, outgoing, make) in TRAFFIC.items():
            if tick % every[name] or len(chunks) >= n_messages:
                continue
            k = len(chunks)
            wall_us += 997
            frame = make(t_ms, k, k % 8).pack(companion if outgoing else vehicle)
            chunks.append(struct.pack(">Q", wall_us) + frame)
        tick += 1
    path.write_bytes(b"".join(chunks))
    return path.stat().st_size


def time_pymavlink(path: Path) -> tuple[int, float]:
    """The baseline: pymavlink's own tlog connection, one recv_msg() per message."""
    from pymavlink import mavutil

    t0 = time.perf_counter()
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    n = 0
    while conn.recv_msg() is not None:
        n += 1
    conn.close()
    return n, time.perf_counter() - t0


def time_reader(path: Path, msg_ids: frozenset[int] | None) -> tuple[int, float]:
    from mission.replay.tlog import TlogReader

    t0 = time.perf_counter()
    reader = TlogReader(path, msg_ids=msg_ids)
    for _ in reader:
        pass
    elapsed = time.perf_counter() - t0
    return reader.stats.messages + reader.stats.filtered, elapsed


def time_replay(run_dir: Path) -> tuple[int, float]:
    """`humaq replay --verify --json`: read + the companion's controller + HuMAQ +
    verification + telemetry and head sweeps, and the --json summary made from them."""
    from mission.replay import replay_path

    t0 = time.perf_counter()
    result = replay_path(run_dir, verify=True)
    result.to_json()
    elapsed = time.perf_counter() - t0
    if result.mismatches:
        raise SystemExit(f"replay of {run_dir} found {len(result.mismatches)} mismatches")
    return result.messages, elapsed


def record_run(run_dir: Path, updates: int) -> str:
    """A real companion run against the in-process simulator, recorded like `humaq companion`
    (goal threshold out of reach so it runs the full number of updates)."""
    import numpy as np

    from companion.config import load_config, with_overrides
    from companion.controller import run_mission
    from companion.humaq import HuMAQ, load_humaq_config
    from companion.link import VirtualLink
    from sitl.virtual import VirtualSitl

    cfg = with_overrides(
        load_config(),
        {"run": {"seed": RUN_SEED, "max_updates": updates},
         "goal": {"light_threshold": UNREACHABLE_LIGHT}},
    )  # fmt: skip
    policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(RUN_SEED))
    link = VirtualLink(VirtualSitl(RUN_MISSION, seed=RUN_SEED).connect())
    try:
        summary = run_mission(link, cfg, policy, run_dir)
    finally:
        link.close()
    return f"{summary.updates} updates, ended {summary.end_reason}, {summary.sim_time_s:.0f} s"


def side_by_side(label: str, runs: dict[str, Callable[[], tuple[int, float]]], repeat: int) -> None:
    """Alternate the contenders `repeat` times (a shared, noisy machine) and print each one's
    best and median rate, and its ratio to the first (the baseline)."""
    rates: dict[str, list[float]] = {name: [] for name in runs}
    counts: dict[str, int] = {}
    for _ in range(repeat):
        for name, fn in runs.items():
            n, t = fn()
            counts[name] = n
            rates[name].append(n / t)
    print(label)
    base_best = max(rates[next(iter(runs))])
    base_median = statistics.median(rates[next(iter(runs))])
    for name, r in rates.items():
        print(
            f"  {name:<40} {counts[name]:8d} msgs  best {max(r):9.0f} msg/s "
            f"(x{max(r) / base_best:.2f})  median {statistics.median(r):9.0f} msg/s "
            f"(x{statistics.median(r) / base_median:.2f})"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=250_000, help="synthetic tlog size")
    parser.add_argument("--updates", type=int, default=650, help="updates of the recorded run")
    parser.add_argument("--run", type=Path, help="replay this run directory instead")
    parser.add_argument("--repeat", type=int, default=3, help="alternating repetitions")
    args = parser.parse_args()
    os.environ.setdefault("MAVLINK20", "1")  # pymavlink's loop then parses MAVLink2 from the start

    print(f"cpus: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tlog"
        size = write_traffic(path, args.messages)
        print(f"synthetic tlog: {args.messages} messages, {size / 1e6:.1f} MB (pymavlink-encoded)")
        side_by_side(
            "tlog reading, same file:",
            {
                "pymavlink mavlink_connection/recv_msg": lambda: time_pymavlink(path),
                "TlogReader, decode all": lambda: time_reader(path, None),
                "TlogReader, positions only (lazy)": lambda: time_reader(path, POSITION_IDS),
            },
            args.repeat,
        )
        run_dir = args.run
        if run_dir is None:
            run_dir = Path(tmp) / "run"
            t0 = time.perf_counter()
            what = record_run(run_dir, args.updates)
            print(
                f"recorded run on {RUN_MISSION!r}: {what} vehicle time, recorded in "
                f"{time.perf_counter() - t0:.1f} s (in-process simulator)"
            )
        tlog = run_dir / "mavlink.tlog"
        print(f"run tlog: {tlog.stat().st_size / 1e6:.1f} MB")
        side_by_side(
            "replay of a recorded companion run, same file:",
            {
                "pymavlink mavlink_connection/recv_msg": lambda: time_pymavlink(tlog),
                "TlogReader, decode all": lambda: time_reader(tlog, None),
                "humaq replay --verify (0 mismatches)": lambda: time_replay(run_dir),
            },
            args.repeat,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
