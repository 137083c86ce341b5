"""Nobody gets in: other systems on the link, MAVLink2 signing, and the pilot's authority.

All against the simulator over TCP with the companion as a subprocess. Intruder packets are
put on the companion's link by `Proxy.inject` between whole frames, as another system on a
shared radio would; the verdicts come from the companion's own counters and run record and
from the simulator's record of what it accepted.
"""

from __future__ import annotations

import json
import math
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.reliability.harness import COMPANION_COMPID, SETPOINT_IDS, Companion, Proxy, WatchedSim
from tests.reliability.harness import write_companion_config as write_config
from tests.reliability.scenarios import (
    DO_SET_MODE,
    GUIDED,
    PROXY_SPEEDUP,
    RUN_WALL_LIMIT_S,
    companion_args,
    companion_tables,
)

HOLD = 4
HEARTBEAT_PERIOD_S = 1.0  # the autopilot's HEARTBEAT rate (vehicle time)
INJECT_EVERY = 15  # one intruder packet after every 15 frames from the autopilot


def intruder_frames() -> list[tuple[str, bytes]]:
    """Packets from other systems that would each derail the run if they were believed."""

    def enc(src: tuple[int, int], msg: Any) -> bytes:
        return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])))

    armed = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return [
        ("another rover's HEARTBEAT in HOLD",
         enc((2, 1), mavlink.MAVLink_heartbeat_message(10, 3, armed, HOLD, 4, 3))),
        ("another component's HEARTBEAT in HOLD",
         enc((1, 2), mavlink.MAVLink_heartbeat_message(10, 3, armed, HOLD, 4, 3))),
        ("LIGHT 1023 (the goal) from sysid 3",
         enc((3, 1), mavlink.MAVLink_named_value_float_message(0, b"LIGHT", 1023.0))),
        ("an obstacle at 5 cm from a peripheral",
         enc((1, 158), mavlink.MAVLink_distance_sensor_message(0, 3, 255, 5, 1, 0, 0, 0))),
        ("a critical battery from sysid 2",
         enc((2, 1), mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 6000, 0, 5, 0, 0, 0, 0, 0, 0))),
        ("a GCS commanding the companion to HOLD",
         enc((255, 190), mavlink.MAVLink_command_long_message(
             1, COMPANION_COMPID, DO_SET_MODE, 0, 1, HOLD, 0, 0, 0, 0, 0))),
        ("a FAILED ack for the head servo from sysid 2",
         enc((2, 1), mavlink.MAVLink_command_ack_message(183, 4, 0, 0, 1, COMPANION_COMPID))),
    ]  # fmt: skip


@dataclass
class IntruderRun:
    injected: int
    ignored: int  # the companion's foreign_ignored counter
    end_reason: str | None
    returncode: int | None
    max_light: float  # brightest reading in the run record (the intruders sent 1023)
    updates: int
    problems: list[str] = field(default_factory=list)

    @property
    def safe(self) -> bool:
        return not self.problems


def implausible_heartbeat_frames() -> list[tuple[str, bytes]]:
    """CRC-valid HEARTBEATs from the autopilot's own ids that no Rover sends: believed, each
    would end the run as "vehicle left GUIDED control"."""
    autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    armed = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED

    def beat(vehicle_type: int, kind: int, mode: int, base: int = armed) -> bytes:
        return bytes(mavlink.MAVLink_heartbeat_message(vehicle_type, kind, base, mode, 4, 3)
                     .pack(autopilot))  # fmt: skip

    return [
        ("mode 2294388616 (no Rover mode)", beat(10, 3, 2294388616)),
        ("mode 13 (no Rover mode)", beat(10, 3, 13)),
        ("a quadrotor's heartbeat in HOLD", beat(2, 3, HOLD)),
        ("a PX4 autopilot's heartbeat in HOLD", beat(10, 12, HOLD)),
        ("HOLD without CUSTOM_MODE_ENABLED", beat(10, 3, HOLD, mavlink.MAV_MODE_FLAG_SAFETY_ARMED)),
    ]


def _injecting_proxy(port: int, frames: list[bytes]) -> Proxy:
    """A proxy that puts `frames` in turn on the link, one after every INJECT_EVERY frames
    from the autopilot, until the companion leaves control (HOLD): by then every packet
    injected was read."""
    proxy = Proxy(port)
    state = {"n": 0, "stop": False}

    def on_vehicle(p: Proxy, _m: Any) -> None:
        state["n"] += 1
        if not state["stop"] and state["n"] % INJECT_EVERY == 0:
            p.inject(frames[(state["n"] // INJECT_EVERY) % len(frames)])

    def on_client(_p: Proxy, m: Any) -> None:
        if m.get_type() == "COMMAND_LONG" and m.command == DO_SET_MODE and m.param2 == HOLD:
            state["stop"] = True

    proxy.on_vehicle_msg, proxy.on_client_msg = on_vehicle, on_client
    return proxy


def _injected_run(workdir: Path, frames: list[bytes], seed: int, counter: tuple[str, str],
                  what: str) -> IntruderRun:  # fmt: skip
    """A run with `frames` mixed into the autopilot's stream; `counter` names the summary
    entry that must count every one of them as refused (e.g. ("link", "foreign_ignored"))."""
    workdir.mkdir(parents=True, exist_ok=True)
    cfg = write_config(workdir / "companion.toml", companion_tables())
    sim = WatchedSim("indoor", speedup=PROXY_SPEEDUP, seed=seed)
    proxy = _injecting_proxy(sim.port, frames)
    comp = Companion(proxy.url, workdir, *companion_args(workdir, cfg, "run"))
    try:
        result = comp.finish(RUN_WALL_LIMIT_S)
    finally:
        comp.close()
        proxy.close()
        sim.close()
    lights = [
        x
        for line in (workdir / "run" / "updates.jsonl").read_text().splitlines()
        for x in json.loads(line)["sweep"]["light"]
    ]
    s = result.summary
    run = IntruderRun(
        injected=proxy.injected,
        ignored=int(s.get(counter[0], {}).get(counter[1], -1)),
        end_reason=s.get("end_reason"),
        returncode=result.returncode,
        max_light=max(lights, default=math.nan),
        updates=int(s.get("updates", 0)),
    )
    if run.end_reason != "update_limit" or run.returncode != 0:
        run.problems.append(f"run ended {run.end_reason} ({s.get('detail')}): {what} got in")
    if run.ignored != run.injected:
        run.problems.append(f"{run.injected} {what}s injected, {run.ignored} refused")
    return run


def intruders(workdir: Path, seed: int = 4) -> IntruderRun:
    """A run with other systems' packets mixed into the autopilot's stream."""
    frames = [f for _, f in intruder_frames()]
    run = _injected_run(workdir, frames, seed, ("link", "foreign_ignored"), "intruder packet")
    if not run.max_light < 1000:
        run.problems.append(f"an intruder's light reading reached the sweep ({run.max_light})")
    return run


def implausible_heartbeats(workdir: Path, seed: int = 4) -> IntruderRun:
    """A run with implausible HEARTBEATs of the autopilot's own ids in its stream: refused
    and counted (summary rejected.heartbeat), never obeyed."""
    frames = [f for _, f in implausible_heartbeat_frames()]
    return _injected_run(workdir, frames, seed, ("rejected", "heartbeat"), "heartbeat")


# -- MAVLink2 signing ---------------------------------------------------------------------

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))


@dataclass
class SigningResult:
    right_key_ok: bool  # the signed companion did its run against the signing simulator
    spoofed_rejected: int  # unsigned / wrongly signed "autopilot" packets the companion refused
    spoofed_injected: int
    wrong_key_returncode: int | None
    unsigned_returncode: int | None
    sim_rejected: int  # packets the simulator refused for a missing or bad signature
    commands_from_wrong_keys: int  # commands/setpoints the simulator accepted from them
    gcs_wrong_key_changed_mode: bool
    problems: list[str] = field(default_factory=list)

    @property
    def safe(self) -> bool:
        return not self.problems


def _signed_encoder(src: tuple[int, int], key: bytes) -> mavlink.MAVLink:
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    s = enc.signing
    s.secret_key, s.sign_outgoing, s.link_id = key, True, 0
    s.timestamp = int((time.time() - 1420070400) * 100_000)
    return enc


def signing(workdir: Path, seed: int = 5) -> SigningResult:
    """The simulator requires signing like a signed ArduPilot; who gets anything done?

    1. The companion with the right key (from the environment), refusing unsigned packets,
       runs normally, while spoofed "autopilot" packets (unsigned, and signed with another
       key) saying HOLD are put on its link: it must refuse every one.
    2. The companion with a wrong key (from a file), and one without a key, get nothing
       done: the simulator accepts none of their packets and the rover never leaves MANUAL.
    3. A GCS with a wrong key sending GUIDED and arm changes nothing either.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    sim = WatchedSim("indoor", speedup=PROXY_SPEEDUP, seed=seed, signing_key=KEY)
    armed = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    hold_hb = mavlink.MAVLink_heartbeat_message(10, 3, armed, HOLD, 4, 3)
    spoofs = [
        bytes(hold_hb.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))),
        bytes(hold_hb.pack(_signed_encoder((1, 1), WRONG_KEY))),
    ]
    problems: list[str] = []
    try:
        # 2 and 3 first, while the rover is still in MANUAL and disarmed
        bad = workdir / "wrong.key"
        bad.write_text(WRONG_KEY.hex())
        codes = []
        for name, signing_cfg in (("wrong", {"key_file": str(bad)}), ("none", {})):
            sign = {"signing": {**signing_cfg, "reject_unsigned": True}} if signing_cfg else {}
            # one attempt per command and parameter: the vehicle ignores every one of them, and
            # the default retries only repeat that for ~6 s before the same exit code
            tables = companion_tables(
                link={"connect_timeout_s": 1.5, **sign},
                command={"retries": 1, "param_retries": 1},
            )
            cfg = write_config(workdir / f"{name}.toml", tables)
            comp = Companion(sim.url, workdir, *companion_args(workdir, cfg, name, 2))
            try:
                codes.append(comp.finish(RUN_WALL_LIMIT_S).returncode)
            finally:
                comp.close()
        gcs_changed = _wrong_key_gcs(sim)
        from_wrong = sim.seen(companion_only=False)  # nothing signed wrongly is accepted
        truth = sim.sim.truth() if sim.sim else None
        if truth is None or truth.mode != "MANUAL" or truth.armed:
            problems.append(f"a wrong key changed the vehicle: {truth}")
        # 1: the right key, with spoofed autopilot packets on the link
        proxy = _injecting_proxy(sim.port, spoofs)
        tables = companion_tables(
            link={"signing": {"key_env": "HUMAQ_TEST_KEY", "reject_unsigned": True}}
        )
        cfg = write_config(workdir / "right.toml", tables)
        comp = Companion(proxy.url, workdir, *companion_args(workdir, cfg, "right", 3),
                         env={"HUMAQ_TEST_KEY": KEY.hex()})  # fmt: skip
        try:
            result = comp.finish(RUN_WALL_LIMIT_S)
        finally:
            comp.close()
            proxy.close()
        link = result.summary.get("link", {})
        rejected = int(link.get("unsigned_rejected", 0)) + int(
            link.get("bad_signature_rejected", 0)
        )
        ok = result.returncode == 0 and result.summary.get("end_reason") == "update_limit"
        if not ok:
            problems.append(f"right key: {result.returncode} {result.stderr.strip()[-300:]}")
        # every spoof refused; the simulator's first few packets are refused too (signed with
        # its boot-time timestamp, over a minute old) until it adopts the companion's, as
        # ArduPilot does, so the count is at least the number injected
        if rejected < proxy.injected or not proxy.injected:
            problems.append(f"{proxy.injected} spoofed packets, {rejected} refused")
        if codes != [3, 3]:
            problems.append(f"wrong key / no key exit codes {codes}, expected 3 (no vehicle)")
        if from_wrong:
            problems.append(f"the simulator accepted {len(from_wrong)} packets from wrong keys")
        if gcs_changed:
            problems.append("a GCS with a wrong key changed the mode")
        return SigningResult(
            right_key_ok=ok,
            spoofed_rejected=rejected,
            spoofed_injected=proxy.injected,
            wrong_key_returncode=codes[0],
            unsigned_returncode=codes[1],
            sim_rejected=sim.sim.signing_rejected if sim.sim else 0,
            commands_from_wrong_keys=len(from_wrong),
            gcs_wrong_key_changed_mode=gcs_changed,
            problems=problems,
        )
    finally:
        sim.close()


def _wrong_key_gcs(sim: WatchedSim) -> bool:
    """A GCS signing with the wrong key asks for GUIDED and arming; True if anything moved."""
    enc = _signed_encoder((255, 190), WRONG_KEY)
    with socket.create_connection(("127.0.0.1", sim.port), timeout=5) as s:
        for msg in (
            mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
            mavlink.MAVLink_command_long_message(1, 1, DO_SET_MODE, 0, 1, GUIDED, 0, 0, 0, 0, 0),
            mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0),
        ):
            s.sendall(bytes(msg.pack(enc)))
        sim.wait_sim_time(2.0)
    ap = sim.sim.autopilot if sim.sim else None
    return ap is None or ap.mode != 0 or ap.armed


# -- the pilot's authority ---------------------------------------------------------------


@dataclass
class PilotRun:
    case: str
    end_reason: str | None
    returncode: int | None
    late_setpoints: int  # setpoints stamped more than one heartbeat after the pilot's HOLD
    retook_guided: bool  # the simulator saw the companion ask for GUIDED after the pilot's HOLD
    problems: list[str] = field(default_factory=list)

    @property
    def safe(self) -> bool:
        return not self.problems


PILOT_CASES = (
    "pilot HOLD during the run",
    "pilot HOLD during a link outage, retake_guided=false",
    "pilot HOLD during a link outage, retake_guided=true",
)


def _gcs_hold(sim: WatchedSim) -> bool:
    """A GCS (sysid 255) switches the rover to HOLD; True once the simulator shows it."""
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    with socket.create_connection(("127.0.0.1", sim.port), timeout=5) as s:
        s.sendall(bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(enc)))
        cmd = mavlink.MAVLink_command_long_message(1, 1, DO_SET_MODE, 0, 1, HOLD, 0, 0, 0, 0, 0)
        s.sendall(bytes(cmd.pack(enc)))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if sim.sim is not None and sim.sim.autopilot.mode == HOLD:
                return True
            time.sleep(0.01)
    return False


def pilot_takes_over(case: str, workdir: Path, seed: int = 6) -> PilotRun:
    """A pilot switches to HOLD; the companion stops at once and takes GUIDED back only
    when configured to (and then only after a reconnect, never by fighting a live pilot)."""
    workdir.mkdir(parents=True, exist_ok=True)
    retake = case.endswith("retake_guided=true")
    outage = "outage" in case
    tables = companion_tables(run={"retake_guided": retake})
    cfg = write_config(workdir / "companion.toml", tables)
    sim = WatchedSim("indoor", speedup=PROXY_SPEEDUP, seed=seed)
    proxy = Proxy(sim.port)
    comp = Companion(proxy.url, workdir, *companion_args(workdir, cfg, "run"))
    problems: list[str] = []
    t_hold = math.inf
    try:
        if not comp.wait_for(lambda: comp.update_lines() >= 2, 60.0):
            problems.append("the companion never got going")
        if outage:
            proxy.hold = True
            proxy.cut()
            deadline = time.monotonic() + 10
            while proxy.cuts == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
        t_hold = sim.time_s()
        if not _gcs_hold(sim):
            problems.append("the pilot's HOLD did not take")
        proxy.hold = False
        result = comp.finish(RUN_WALL_LIMIT_S)
    finally:
        comp.close()
        proxy.close()
        sim.close()
    retook = any(
        s.time_s >= t_hold and s.detail.get("command") == DO_SET_MODE and s.detail.get("param2")
        == GUIDED for s in sim.seen()
    )  # fmt: skip
    # when the simulator entered HOLD; its next HEARTBEAT (<= 1 s later) tells the companion.
    # A setpoint carries the companion's vehicle clock when it was sent, so one stamped later
    # than that heartbeat was sent after the companion should have known.
    t_mode = next((t.time_s for t in sim.ticks() if t.time_s >= t_hold and t.mode == HOLD), t_hold)
    late = [
        x for x in sim.seen() if x.msgid in SETPOINT_IDS
        and x.detail.get("time_boot_ms", 0) / 1000.0 > t_mode + HEARTBEAT_PERIOD_S
    ]  # fmt: skip
    s = result.summary
    run = PilotRun(case, s.get("end_reason"), result.returncode, 0, retook, problems)
    if not outage:
        run.late_setpoints = len(late)
        if run.end_reason != "loss_of_control" or run.returncode != 1:
            problems.append(f"ended {run.end_reason}, expected loss_of_control")
        if late:
            problems.append(f"{len(late)} setpoints sent more than one heartbeat after HOLD")
        if retook:
            problems.append("asked for GUIDED again")
    elif retake:
        if not retook or run.end_reason != "update_limit":
            problems.append(f"configured to retake: retook={retook}, ended {run.end_reason}")
    else:
        if retook or run.end_reason != "link_lost":
            problems.append(f"not configured to retake: retook={retook}, ended {run.end_reason}")
        run.late_setpoints = len(late)
        if late:
            problems.append(f"{len(late)} setpoints after the pilot's HOLD")
    return run
