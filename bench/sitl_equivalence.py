"""Bit-for-bit equivalence of the simulator across a code change (a tool, not a timed test).

Runs fixed scenarios on the virtual clock and prints one SHA-256 per scenario over every byte
the simulator sent on every link (tagged with the tick it was read at) plus the final ground
truth and counters; then (with --runs) whole in-process companion runs (`run_once`), hashing
the tlog's frames, updates.jsonl, the final Q-tables and run.json without wall-clock fields.
Run it on the old tree and on the new one and diff the output: every line must match.

Only the simulator may differ between the two runs, so the new one takes the companion and
mission packages from the old tree too (a directory of symlinks first on PYTHONPATH):

    mkdir -p /tmp/mix && ln -sfn /tmp/base/companion /tmp/base/mission /tmp/mix/ \
        && ln -sfn /work/main/sitl /tmp/mix/
    cd /tmp && PYTHONPATH=/tmp/base /work/main/.venv/bin/python \
        /work/main/bench/sitl_equivalence.py --runs > old.txt
    PYTHONPATH=/tmp/mix /work/main/.venv/bin/python \
        /work/main/bench/sitl_equivalence.py --runs > new.txt && diff old.txt new.txt
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import struct
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from bench_sitl import ScriptedClient, pack_next
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.virtual import VirtualEndpoint, VirtualSitl

KEY = bytes(range(32))
SIGNING_START = (1767225600 + 60 - 1420070400) * 100_000  # a minute after the sim's epoch
SCENARIO_SIM_S = 300.0
GCS_SYSID, GCS_COMPID = 255, 190
POSITION_PERIOD_S = 0.25
POSITION_VEL_YAW_MASK = 0b1001_1100_0111  # velocity + yaw; position, accel, yaw rate ignored
# JSON keys (run.json, the Q-table header) holding wall-clock times or the temporary directory
# and "sent", the companion's packet count, which includes its wall-clock-paced heartbeats
VOLATILE_KEY_WORDS = ("wall", "run_dir", "saved_at", "sent")
SIM_IDENTITY = (1, 1)
QTABLE_HEADER = "__header__"


class GcsClient:
    """A ground station: heartbeats, stream-group requests, the parameter list, parameter
    changes, one-shot requests and timesync at fixed sim times (what ScriptedClient lacks)."""

    def __init__(self, events: dict[float, list[mav.MAVLink_message]]) -> None:
        self.mav = mav.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._events = sorted(events.items())
        self._next_hb = 0.0

    def _pack(self, msg: mav.MAVLink_message) -> bytes:
        return pack_next(self.mav, msg)

    def setup(self) -> list[bytes]:
        return []

    def due(self, now: float) -> list[bytes]:
        out = []
        if now >= self._next_hb:
            self._next_hb += 1.0
            out.append(self._pack(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        while self._events and now >= self._events[0][0]:
            out += [self._pack(m) for m in self._events.pop(0)[1]]
        return out


def _cmd(cmd: int, *p: float) -> mav.MAVLink_message:
    p = tuple(p) + (0.0,) * (7 - len(p))
    return mav.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def gcs_events() -> dict[float, list[mav.MAVLink_message]]:
    """Parameters, stream groups, one-shot requests, a denied interval, a mode change."""
    return {
        1.0: [mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 4, 1)],
        3.0: [mav.MAVLink_param_request_list_message(1, 1)],
        5.0: [
            mav.MAVLink_param_set_message(1, 1, b"WP_SPEED", 1.5, mav.MAV_PARAM_TYPE_REAL32),
            mav.MAVLink_param_request_read_message(1, 1, b"RNGFND1_MAX", -1),
            _cmd(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            _cmd(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION),
            mav.MAVLink_timesync_message(0, 12345),
        ],
        8.0: [
            _cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1e5),
            mav.MAVLink_param_set_message(1, 1, b"SERVO1_TRIM", 1450, mav.MAV_PARAM_TYPE_INT32),
            mav.MAVLink_param_set_message(1, 1, b"RNGFND1_MAX", 2.0, mav.MAV_PARAM_TYPE_REAL32),
        ],
        20.0: [mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 0, 0)],
        120.0: [_cmd(mav.MAV_CMD_DO_SET_MODE, 1, 4)],  # HOLD: the rover stops
        150.0: [_cmd(mav.MAV_CMD_DO_SET_MODE, 1, 15)],  # GUIDED again
        200.0: [_cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)],  # disarmed: at rest to the end
    }


class QuietScripted(ScriptedClient):
    """ScriptedClient that stops all traffic after `quiet_after_s` (setpoint timeout, rest)."""

    def __init__(self, quiet_after_s: float) -> None:
        super().__init__(decode=False)
        self._quiet_after = quiet_after_s

    def due(self, now: float) -> list[bytes]:
        return super().due(now) if now < self._quiet_after else []


class PositionScripted(ScriptedClient):
    """ScriptedClient steering with SET_POSITION_TARGET_LOCAL_NED velocity + yaw instead."""

    def __init__(self) -> None:
        super().__init__(decode=False)
        self._next_sp = math.inf  # the parent's SET_ATTITUDE_TARGET never comes due
        self._next_pos = 0.0

    def due(self, now: float) -> list[bytes]:
        out = super().due(now)
        if now >= self._next_pos:
            self._next_pos += POSITION_PERIOD_S
            yaw = math.radians((now * 7.0) % 360.0)
            vx = -0.2 if int(now // 20) % 4 == 0 else 0.3  # reverses every fourth 20 s
            m = mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, POSITION_VEL_YAW_MASK, 0, 0, 0,
                vx, 0.0, 0, 0, 0, 0, yaw, 0,
            )  # fmt: skip
            out.append(self._pack(m))
        return out


@dataclass
class Scenario:
    """One virtual-clock run: mission, seed, simulator options and the clients on its links."""

    name: str
    mission: str = "indoor"
    seed: int = 1
    config: dict[str, Any] = field(default_factory=dict)
    params: dict[str, float] | None = None
    faults: dict[str, float] | None = None
    clients: Callable[[], list[Any]] = lambda: [ScriptedClient(decode=False)]
    signed: bool = False
    sim_s: float = SCENARIO_SIM_S
    # sim time -> fault changes applied with VirtualSitl.set_faults
    fault_changes: dict[float, dict[str, float]] = field(default_factory=dict)


NO_WARMUP = {"sim": {"ekf_warmup_s": 0.0}}
FAULTS = {"drop_out": 0.1, "drop_in": 0.05, "corrupt_out": 0.05, "corrupt_in": 0.05, "delay_s": 0.1}

SCENARIOS = [
    Scenario("indoor_s1", seed=1, config=NO_WARMUP),
    Scenario("indoor_s2", seed=2),
    Scenario("indoor_s3_quiet", seed=3, clients=lambda: [QuietScripted(40.0)]),
    Scenario("trap_slit_s1", mission="trap_slit", seed=1, config=NO_WARMUP),
    Scenario("trap_slit_s2", mission="trap_slit", seed=2),
    Scenario("cul_de_sac_s1", mission="cul_de_sac", seed=1),
    Scenario("grassland_s4", mission="grassland", seed=4),
    Scenario("concrete_night_s5", mission="concrete_night", seed=5),
    Scenario("sandy_ackermann", "sandy_river_bank", 6, {"rover": {"frame": "ackermann"}}),
    Scenario(
        "laterite_position",
        "laterite_tableland",
        7,
        NO_WARMUP,
        clients=lambda: [PositionScripted()],
    ),
    Scenario(
        "faults_drop_corrupt_delay",
        seed=2,
        faults=FAULTS,
        clients=lambda: [ScriptedClient(decode=False), GcsClient(gcs_events())],
    ),
    Scenario(
        "faults_outage_disconnect",
        seed=3,
        fault_changes={
            30.0: {"outage_start_s": 40.0, "outage_s": 5.0},
            100.0: {"disconnect_after_s": 150.0},
        },
    ),
    Scenario(
        "signed",
        seed=1,
        config={"signing": {"require": True, "key_hex": KEY.hex()}},
        signed=True,
    ),
    Scenario(
        "two_links_params",
        seed=2,
        clients=lambda: [ScriptedClient(decode=False), GcsClient(gcs_events())],
    ),
    Scenario(
        "battery_failsafe",
        seed=8,
        params={"BATT_LOW_VOLT": 8.35, "BATT_FS_LOW_ACT": 2, "BATT_LOW_TIMER": 5},
        config={"battery": {"initial_charge": 0.72}},
    ),
    Scenario(
        "tiny_tx_buffer",
        seed=9,
        config={"sim": {"tx_buffer_bytes": 600}},
        clients=lambda: [ScriptedClient(decode=False), GcsClient(gcs_events())],
    ),
]


def _sign(client: Any) -> None:
    s = client.mav.signing
    s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = KEY, True, 1, SIGNING_START


def run_scenario(sc: Scenario, verbose: bool = False) -> str:
    """SHA-256 over every byte sent on every link (tick-tagged), the final truth and counters."""
    sitl = VirtualSitl(sc.mission, seed=sc.seed, config=sc.config or None, params=sc.params,
                       faults=sc.faults)  # fmt: skip
    clients = sc.clients()
    eps: list[VirtualEndpoint] = [sitl.connect() for _ in clients]
    h = hashlib.sha256()
    for client, ep in zip(clients, eps, strict=True):
        if sc.signed:
            _sign(client)
        for pkt in client.setup():
            ep.write(pkt)
    changes = sorted(sc.fault_changes.items())
    sim = sitl.sim
    while sitl.time_s < sc.sim_s:
        while changes and sitl.time_s >= changes[0][0]:
            sitl.set_faults(**changes.pop(0)[1])
        for client, ep in zip(clients, eps, strict=True):
            if not ep.link.closed:
                for pkt in client.due(sitl.time_s):
                    ep.write(pkt)
        sitl.step()
        for i, ep in enumerate(eps):
            data = ep.link.take()
            if data:
                h.update(struct.pack("<IB", sim.ticks, i) + data)
    h.update(repr(sitl.truth()).encode())
    for ep in eps:
        link = ep.link
        c = link.faults.counters
        h.update(repr((link.closed, link.tx_overflow, link.bad_packets, link.received,
                       link.active, link.signing_rejected, c)).encode())  # fmt: skip
    b, ap = sim.battery, sim.autopilot
    state = (sim.ticks, b.consumed_mah, b.current_a, b.voltage, ap.speed_demand)
    h.update(repr((*state, sim.body.turn_rate, sim.head.angle_deg, sim.signing_rejected)).encode())
    if verbose:  # what the scenario exercised, to check it does what its name says
        t = sitl.truth()
        where = f"x={t.x:.2f} y={t.y:.2f} contacts={t.contacts} odo={t.odometer_m:.1f}"
        print(f"  {t.mode} armed={t.armed} {where} V={t.battery_v:.2f} fs={ap.failsafe_battery}")
        for ep in eps:
            lk = ep.link
            print(f"  link {lk.index}: closed={lk.closed} overflow={lk.tx_overflow} "
                  f"bad={lk.bad_packets} rx={lk.received} signing_rejected={lk.signing_rejected} "
                  f"signed={lk.mav.signing.sign_outgoing} {lk.faults.counters}")  # fmt: skip
    return h.hexdigest()


def _without_volatile(data: Any) -> Any:
    """A JSON value with every wall-clock or temporary-path field removed, at any depth."""
    if isinstance(data, dict):
        return {
            k: _without_volatile(v)
            for k, v in data.items()
            if not any(word in k for word in VOLATILE_KEY_WORDS)
        }
    if isinstance(data, list):
        return [_without_volatile(v) for v in data]
    return data


def _json_digest(path: Path) -> str:
    data = _without_volatile(json.loads(path.read_text()))
    return _sha(json.dumps(data, sort_keys=True).encode())


def _tlog_digest(path: Path) -> dict[str, str]:
    """The tlog's frames in order without the per-packet wall-clock stamps: the simulator's
    byte for byte; the companion's without its HEARTBEATs (paced by the wall clock, see
    companion/controller.py) and so without sequence numbers (type and payload only)."""
    sim, comp = hashlib.sha256(), hashlib.sha256()
    log = mavutil.mavlink_connection(str(path), robust_parsing=True)
    try:
        while (msg := log.recv_msg()) is not None:
            if (msg.get_srcSystem(), msg.get_srcComponent()) == SIM_IDENTITY:
                sim.update(bytes(msg.get_msgbuf()))
            elif msg.get_type() != "HEARTBEAT":
                comp.update(msg.get_type().encode() + bytes(msg.get_payload()))
    finally:
        log.close()
    return {"tlog sim frames": sim.hexdigest(), "tlog companion": comp.hexdigest()}


def _tables_digest(path: Path) -> str:
    """The Q-table arrays and the header without its save time and the digest over it."""
    h = hashlib.sha256()
    with np.load(path) as tables:
        for name in sorted(tables.files):
            a = tables[name]
            if name == QTABLE_HEADER:
                a = _without_volatile(json.loads(str(a)))
                a.pop("sha256", None)
                h.update(json.dumps(a, sort_keys=True).encode())
            else:
                h.update(f"{name}:{a.dtype}:{a.shape}".encode() + a.tobytes())
    return h.hexdigest()


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def run_companion(mission: str, seed: int) -> dict[str, str]:
    """Hashes of one in-process HuMAQ run's record (as bench_throughput.one_run runs it)."""
    from mission.campaign import load_settings
    from mission.methods import build_policy
    from mission.runner import run_once

    settings = load_settings()
    policy = build_policy("humaq", settings["methods"]["humaq"], seed)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "r"
        r = run_once(
            mission=mission, method="humaq", policy=policy, run_index=0, sim_seed=seed,
            policy_seed=seed, run_dir=run_dir, settings=settings.get("runner"),
        )  # fmt: skip
        return _tlog_digest(run_dir / "mavlink.tlog") | {
            "updates": _sha((run_dir / "updates.jsonl").read_bytes()),
            "qtables_final": _tables_digest(run_dir / "qtables_final.npz"),
            "run_json": _json_digest(run_dir / "run.json"),
            "result": _sha(repr(_result_fields(r)).encode()),
        }


def _result_fields(r: Any) -> tuple:
    return r.updates, r.sim_time_s, r.reached_goal, r.contacts, r.end_reason, r.final_distance_m


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", action="store_true", help="also whole companion runs (slower)")
    ap.add_argument("--verbose", action="store_true", help="what each scenario exercised")
    ap.add_argument("--only", default="", help="comma-separated scenario names")
    args = ap.parse_args()
    only = set(filter(None, args.only.split(",")))
    for sc in SCENARIOS:
        if not only or sc.name in only:
            print(f"scenario {sc.name:28s} {run_scenario(sc, args.verbose)}", flush=True)
    if args.runs:
        for seed in (1, 2):
            for what, digest in run_companion("indoor", seed).items():
                print(f"run indoor seed {seed} {what:14s} {digest}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
