"""`python -m sitl` as a real subprocess: the listening line, clean stops, CLI overrides."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.conftest import REPO
from tests.sitl.helpers import command, hello, recv, statustext


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_listening_line_and_clean_stop(sitl_server, sig):
    server = sitl_server(mission="grassland", speedup=4.0, seed=5)
    assert server.mission == "grassland"
    conn = mavutil.mavlink_connection(server.url, source_system=1, source_component=191)
    try:
        assert recv(conn, "HEARTBEAT").type == mav.MAV_TYPE_GROUND_ROVER
    finally:
        conn.close()
    server.proc.send_signal(sig)
    assert server.proc.wait(timeout=20) == 0
    assert "stopped at sim t=" in server.proc.stderr.read()


def test_listening_line_is_exact():
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--listen", "tcp:127.0.0.1:0", "--mission", "indoor",
         "--speedup", "2.5", "--seed", "9"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = proc.stdout.readline().rstrip("\n")
        port = int(line.split()[2].rsplit(":", 1)[1])
        assert port > 0
        assert (
            line == f"humaq-sitl listening tcp:127.0.0.1:{port} mission=indoor speedup=2.5 seed=9"
        )
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        proc.stdout.close()
        proc.stderr.close()


def test_param_override_misconfigures_the_head(sitl_server):
    server = sitl_server(extra_args=["--param", "SERVO9_FUNCTION=33"])
    conn = mavutil.mavlink_connection(server.url, source_system=1, source_component=191)
    try:
        hello(conn)
        ack = command(conn, mav.MAV_CMD_DO_SET_SERVO, 9, 1250)
        assert ack.result == mav.MAV_RESULT_FAILED
        assert statustext(conn, "ServoRelayEvent").text.endswith("Channel 9 is already in use")
    finally:
        conn.close()


def test_fault_and_prearm_options(sitl_server):
    server = sitl_server(
        speedup=5.0, extra_args=["--prearm-fail", "Check fence", "--fault-drop-out", "0.0"]
    )
    conn = mavutil.mavlink_connection(server.url, source_system=1, source_component=191)
    try:
        hello(conn)
        assert command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_FAILED
        assert statustext(conn, "PreArm").text == "PreArm: Check fence"
    finally:
        conn.close()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--mission", "atlantis"], "not an embedded mission"),
        (["--param", "SERVO9_FUNCTION"], "expected NAME=VALUE"),
        (["--param", "NO_SUCH=1"], "not a parameter"),
        (["--listen", "udp:127.0.0.1:5760"], "expected tcp:HOST:PORT"),
        (["--fault-drop", "2"], "faults.drop_out: expected a number <= 1.0, got 2.0"),
        (["--set", "rover.frame=tank"], "rover.frame"),
        (["--fault-outage", "5"], "START:DURATION"),
    ],
)
def test_bad_options_exit_2_with_a_clear_error(args, message):
    proc = subprocess.run(
        [sys.executable, "-m", "sitl", "--listen", "tcp:127.0.0.1:0", *args],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert message in proc.stderr and proc.stdout == ""


def test_list_missions_via_humaq_dispatch():
    proc = subprocess.run(
        [sys.executable, "-m", "mission", "sitl", "--list-missions"],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0
    assert {"indoor", "trap_slit", "concrete_night"} <= set(proc.stdout.split())


def test_signing_key_file_rejects_unsigned_and_accepts_signed(sitl_server, tmp_path):
    key = bytes(range(100, 132))
    key_file = tmp_path / "signing.key"
    key_file.write_text(key.hex() + "\n")
    server = sitl_server(speedup=5.0, extra_args=["--signing-key-file", str(key_file)])
    plain = mavutil.mavlink_connection(server.url, source_system=1, source_component=191)
    signed = mavutil.mavlink_connection(server.url, source_system=1, source_component=192)
    try:
        recv(plain, "HEARTBEAT")  # the vehicle talks (signed) to everyone ...
        recv(signed, "HEARTBEAT")  # (pymavlink switches to MAVLink2 on the first packet)
        signed.setup_signing(key, sign_outgoing=True)
        plain.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        ack = command(signed, mav.MAV_CMD_DO_SET_MODE, 1, 15)  # ... but obeys only signed
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert recv(signed, "HEARTBEAT", lambda m: m.custom_mode == 15)
        assert signed.mav.signing.goodsig_count > 0
    finally:
        plain.close()
        signed.close()
    server.proc.send_signal(signal.SIGTERM)
    assert server.proc.wait(timeout=20) == 0
    assert "signing rejects 1" in server.proc.stderr.read()
