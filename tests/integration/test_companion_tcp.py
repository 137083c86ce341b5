"""The companion process against `python -m sitl` over real TCP on 127.0.0.1.

Each test starts its own simulator subprocess (the `sitl_server` fixture always stops it) and
runs `python -m companion` as a subprocess, as a user would. Assertions are on outcomes and
on the recorded tlog, never on timing.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from companion.config import load_config
from companion.humaq import qtables

SPEEDUP = "20"  # sim s per wall s
RUN_TIMEOUT_S = 400
SETPOINT_TYPES = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
KEEPALIVE_S = 1.0 / load_config().steering.keepalive_hz
ATTITUDE_PERIOD_S = 0.05  # the 20 Hz stream the vehicle clock advances by
CLOCK_SLACK_S = 0.05  # one more message of the vehicle clock's granularity


def companion_cmd(url: str, tmp: Path, name: str, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "companion", "--connect", url, "--qtables",
        str(tmp / "qtables.npz"), "--run-dir", str(tmp / name), "--goal-threshold", "700",
        "--max-updates", "200", "--json", *extra,
    ]  # fmt: skip


def run_companion(url: str, tmp: Path, name: str, *extra: str) -> tuple[int, dict, str]:
    proc = subprocess.run(
        companion_cmd(url, tmp, name, *extra), capture_output=True, text=True,
        timeout=RUN_TIMEOUT_S,
    )  # fmt: skip
    lines = proc.stdout.strip().splitlines()
    summary = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
    return proc.returncode, summary, proc.stderr


def setpoint_gaps_s(msgs: list) -> list[float]:
    """Vehicle time between consecutive setpoints the companion sent, by the time_boot_ms it
    stamps them with (its vehicle clock when it sent them): independent of how the host
    scheduled either process."""
    stamps = [m.time_boot_ms / 1000.0 for m in msgs if m.get_type() in SETPOINT_TYPES]
    return [b - a for a, b in itertools.pairwise(stamps)]


def tlog_messages(path: Path) -> list:
    log = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := log.recv_match()) is not None:
            out.append(m)
    finally:
        log.close()  # an unclosed log warns later, in whatever test the collector runs
    return out


@pytest.mark.slow
def test_indoor_run_reaches_goal_then_next_run_starts_from_its_tables(sitl_server, tmp_path):
    server = sitl_server(mission="indoor", speedup=float(SPEEDUP), seed=1)
    # A fresh table needs 20-150 updates here, rarely more than the mission's 200: the limit
    # is raised so the test checks reaching the goal, not the luck of one exploration.
    code, summary, err = run_companion(server.url, tmp_path, "run1", "--max-updates", "600")
    assert code == 0, err
    assert summary["reached_goal"] is True and summary["end_reason"] == "goal"
    assert summary["updates"] > 0 and summary["sim_time_s"] > 0
    run1 = Path(summary["run_dir"])
    for name in ("run.json", "config.toml", "qtables_initial.npz", "qtables_final.npz",
                 "mavlink.tlog", "updates.jsonl"):  # fmt: skip
        assert (run1 / name).exists(), name
    updates = [json.loads(line) for line in (run1 / "updates.jsonl").read_text().splitlines()]
    assert len(updates) == summary["updates"]
    assert {"sweep", "decision", "rewards", "q_changes"} <= set(updates[0])
    assert json.loads((run1 / "run.json").read_text())["end_reason"] == "goal"

    # The setpoint was kept alive on the vehicle clock the companion saw, sweeps included: no
    # two setpoints further apart than the keep-alive period and two ATTITUDE periods, far
    # inside GUIDED's 3 s. (Whether the autopilot then timed out is also up to the host: a process
    # frozen 150 ms is 3 s of vehicle time at 20x. The in-process runs, on the virtual clock,
    # assert that no "target not received" ever comes.)
    msgs = tlog_messages(run1 / "mavlink.tlog")
    gaps = setpoint_gaps_s(msgs)
    assert len(gaps) > summary["updates"]
    assert max(gaps) <= KEEPALIVE_S + ATTITUDE_PERIOD_S + CLOCK_SLACK_S, max(gaps)

    # Gradual learning: a second run (fresh world) starts from the first run's final tables.
    server2 = sitl_server(mission="indoor", speedup=float(SPEEDUP), seed=2)
    code2, summary2, err2 = run_companion(server2.url, tmp_path, "run2", "--max-updates", "3")
    assert code2 == 0, err2
    final1, _ = qtables.load_state(run1 / "qtables_final.npz")
    initial2, _ = qtables.load_state(Path(summary2["run_dir"]) / "qtables_initial.npz")
    for agent in ("goal", "obstacle", "hunger"):
        np.testing.assert_array_equal(initial2["agents"][agent]["q"], final1["agents"][agent]["q"])
    assert initial2["runs_completed"] == final1["runs_completed"] == 1
    final2, _ = qtables.load_state(tmp_path / "qtables.npz")
    assert final2["runs_completed"] == 2


def test_mode_change_away_from_guided_stops_commanding(sitl_server, tmp_path):
    server = sitl_server(mission="indoor", speedup=10.0, seed=3)
    proc = subprocess.Popen(
        companion_cmd(server.url, tmp_path, "run"), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    gcs = mavutil.mavlink_connection(server.url, source_system=255, source_component=190)
    try:
        # Wait until the companion has had the rover in GUIDED and armed for a few heartbeats
        # (it is sweeping or driving by then), then take it back like a pilot would.
        deadline = time.monotonic() + 120
        in_control = 0
        while time.monotonic() < deadline and in_control < 5:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS heartbeat so the link talks to us
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1:
                in_control = in_control + 1 if hb.custom_mode == 15 and hb.base_mode & 128 else 0
        if in_control < 5:
            pytest.fail("the companion never took GUIDED control")
        gcs.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)  # DO_SET_MODE HOLD
        out, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        gcs.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["end_reason"] == "loss_of_control"
    assert "HOLD" in summary["detail"]

    # In the tlog: after the first HEARTBEAT showing HOLD, the companion did not fight back.
    # The link records a whole TCP read when it arrives, so the HOLD heartbeat can sit in the
    # tlog before a setpoint (or one head step) the companion sent while still handling an
    # earlier message of that same read. Such a setpoint carries the vehicle time of that
    # earlier message; anything decided after the companion saw HOLD would carry a later one.
    msgs = tlog_messages(Path(summary["run_dir"]) / "mavlink.tlog")
    in_guided = False
    hold_seen = False
    last_vehicle_ms = 0  # vehicle time of the last time-stamped message before HOLD
    late_setpoints: list[int] = []
    commands_after: list[int] = []
    for m in msgs:
        src = (m.get_srcSystem(), m.get_srcComponent())
        if src == (1, 1):
            if m.get_type() == "HEARTBEAT":
                if m.custom_mode == 15:
                    in_guided = True
                elif in_guided:
                    hold_seen = True
            elif not hold_seen and hasattr(m, "time_boot_ms"):
                last_vehicle_ms = max(last_vehicle_ms, m.time_boot_ms)
        elif hold_seen and src == (1, 191):
            if m.get_type() in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
                if m.time_boot_ms > last_vehicle_ms:
                    late_setpoints.append(m.time_boot_ms)
            elif m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                commands_after.append(m.command)
    assert hold_seen
    assert not late_setpoints, (last_vehicle_ms, late_setpoints)
    # no mode change or arming to take the rover back; at most the one head step in flight
    assert not {176, 400} & set(commands_after), commands_after
    assert commands_after.count(183) <= 1, commands_after
    # Tables were saved even though the run was cut short.
    assert (tmp_path / "qtables.npz").exists()


def test_wrong_head_servo_function_is_a_clear_preflight_error(sitl_server, tmp_path):
    server = sitl_server(extra_args=["--param", "SERVO9_FUNCTION=1"], speedup=20.0)
    code, summary, err = run_companion(server.url, tmp_path, "run")
    assert code == 3
    assert summary["end_reason"] == "preflight_failed"
    assert "SERVO9_FUNCTION is 1" in err and "Set SERVO9_FUNCTION=0" in err
    assert "Traceback" not in err
    assert not (tmp_path / "qtables.npz").exists()  # nothing learned, nothing written


def test_unreachable_vehicle_and_bad_config_are_one_line_errors(tmp_path, refused_url):
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "--connect", refused_url,
         "--run-dir", str(tmp_path / "r"), "--qtables", str(tmp_path / "q.npz")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 3
    assert proc.stderr.count("\n") == 1 and "cannot connect" in proc.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[head]\nservo = 'x'\n")
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "--config", str(bad)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"humaq companion: {bad}: head.servo: expected an integer, got 'x'"
    )


def test_signed_link_runs_and_unsigned_companion_is_told_why(sitl_server, tmp_path):
    key = "ab" * 32
    server = sitl_server(speedup=20.0, extra_args=["--signing-key", key])
    cfg = tmp_path / "signed.toml"
    cfg.write_text('[link.signing]\nkey_env = "HUMAQ_TEST_KEY"\nreject_unsigned = true\n')
    env = {**os.environ, "HUMAQ_TEST_KEY": key}
    proc = subprocess.run(
        companion_cmd(server.url, tmp_path, "signed", "--max-updates", "2", "--config", str(cfg)),
        capture_output=True, text=True, timeout=RUN_TIMEOUT_S, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["updates"] == 2
    msgs = tlog_messages(Path(summary["run_dir"]) / "mavlink.tlog")
    ours = [m for m in msgs if m.get_srcComponent() == 191]
    # everything the companion sent carries a signature (MAVLINK_IFLAG_SIGNED in the header)
    assert ours and all(m.get_msgbuf()[2] & 0x01 for m in ours)

    code, summary, err = run_companion(server.url, tmp_path, "unsigned", "--max-updates", "2")
    assert code == 3
    assert "MAVLink2-signed" in err and "[link.signing]" in err


def test_events_are_log_records_and_updates_short_lines(sitl_server, tmp_path):
    """Events go to stderr as log records (a syslog priority prefix when stderr is the
    journal, as systemd says with JOURNAL_STREAM), one short line per update to stdout."""
    server = sitl_server(mission="indoor", speedup=float(SPEEDUP), seed=1)
    err_path = tmp_path / "stderr.txt"
    with err_path.open("w") as err:
        st = os.fstat(err.fileno())
        proc = subprocess.run(
            companion_cmd(server.url, tmp_path, "journal", "--max-updates", "2"),
            stdout=subprocess.PIPE, stderr=err, text=True, timeout=RUN_TIMEOUT_S,
            env={**os.environ, "JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"},
        )  # fmt: skip
    assert proc.returncode == 0, err_path.read_text()
    events = err_path.read_text().splitlines()
    assert "<6>in control: GUIDED, armed" in events, events
    updates = [line for line in proc.stdout.splitlines() if line.startswith("#")]
    assert [line.split()[0] for line in updates] == ["#1", "#2"]
    assert all(" -> " in line and len(line) < 160 for line in updates), updates

    # in a terminal: time and level; --log-level warning hides the info records
    code, summary, err = run_companion(
        server.url, tmp_path, "quiet", "--max-updates", "1", "--log-level", "warning"
    )
    assert code == 0 and summary["updates"] == 1, err
    assert "in control" not in err
