"""`humaq check`: every item at once, exit 0 only when a run would start, and nothing changed
on the vehicle but the link's stream rates and the head servo. Real TCP and subprocesses."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.reliability.harness import Proxy, WatchedSim

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_S = 180
ITEMS = ["link", "autopilot", "position", "parameters", "light", "rangefinder", "battery",
         "guided"]  # fmt: skip
ALLOWED_COMMANDS = {  # what the check may ask of the vehicle
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_DO_SET_SERVO,
}
HEAD_OUTPUT = 9
SECTOR0_PWM = 1000


def check(url: str, *extra: str) -> tuple[int, dict[str, Any], str, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "mission", "check", "--connect", url, "--json", *extra],
        cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S,
    )  # fmt: skip
    lines = proc.stdout.strip().splitlines()
    report = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
    return proc.returncode, report, proc.stdout, proc.stderr


def statuses(report: dict[str, Any]) -> dict[str, str]:
    return {i["name"]: i["status"] for i in report["items"]}


def test_check_passes_on_the_simulator_and_changes_nothing_else():
    sim = WatchedSim("indoor", speedup=20.0, seed=3)
    proxy = Proxy(sim.port)
    sent: list[Any] = []
    proxy.on_client_msg = lambda _p, m: sent.append(m)
    assert sim.sim is not None
    params_before = {n: sim.sim.params.get(n) for n in sim.sim.params.names()}
    try:
        code, report, out, err = check(proxy.url)
    finally:
        proxy.close()
        sim.close()
    assert code == 0, out + err
    assert report["ready"] is True and list(statuses(report)) == ITEMS
    assert set(statuses(report).values()) <= {"ok", "warn"}
    assert "verdict: a run would start" in out and "changed on the vehicle" in out
    commands = {m.command for m in sent if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")}
    assert commands and commands <= ALLOWED_COMMANDS
    kinds = {m.get_type() for m in sent}
    assert not kinds & {"PARAM_SET", "SET_MODE", "SET_ATTITUDE_TARGET",
                        "SET_POSITION_TARGET_LOCAL_NED"}  # fmt: skip
    core = sim.sim
    assert core.autopilot.mode == 0 and not core.autopilot.armed  # still MANUAL, disarmed
    assert {n: core.params.get(n) for n in core.params.names()} == params_before
    assert core.autopilot.servo_pwm[HEAD_OUTPUT - 1] == SECTOR0_PWM  # parked at sector 0
    servo_moves = [m.param2 for m in sent if getattr(m, "command", None) == 183]
    assert len(set(servo_moves)) == 8  # the whole sweep
    assert any("stream rates" in c for c in report["changed"])
    assert any("head servo" in c for c in report["changed"])


def test_check_reports_every_problem_at_once(sitl_server):
    server = sitl_server(
        speedup=20.0,
        extra_args=["--param", "SERVO9_FUNCTION=1", "--param", "RNGFND1_TYPE=0",
                    "--param", "SCR_ENABLE=0", "--ekf-warmup", "1000",
                    "--prearm-fail", "Hardware safety switch"],
    )  # fmt: skip
    code, report, out, err = check(server.url)
    assert code == 3, out + err
    assert report["ready"] is False
    got = statuses(report)
    assert got == {
        "link": "ok", "autopilot": "ok", "position": "fail", "parameters": "fail",
        "light": "fail", "rangefinder": "fail", "battery": "ok", "guided": "fail",
    }  # fmt: skip
    details = {i["name"]: i["detail"] for i in report["items"]}
    assert "SERVO9_FUNCTION is 1 (RC pass-through)" in details["parameters"]
    assert "RNGFND1_TYPE is 0" in details["parameters"]
    assert "NAMED_VALUE_FLOAT 'LIGHT'" in details["light"]
    assert "position estimate not ready" in details["position"]
    assert "pre-arm checks fail" in details["guided"]
    assert "a run would NOT start" in out


def test_light_that_does_not_follow_the_head_fails(sitl_server, tmp_path):
    server = sitl_server(speedup=20.0)
    config = tmp_path / "companion.toml"
    config.write_text("[check]\nlight_change_min = 5000.0\n")  # no sweep can spread that far
    code, report, out, err = check(server.url, "--config", str(config))
    assert code == 3, out + err
    light = next(i for i in report["items"] if i["name"] == "light")
    assert light["status"] == "fail" and "does not change as the head moves" in light["detail"]
    assert statuses(report)["parameters"] in ("ok", "warn")


def test_check_without_a_vehicle_fails_the_link_and_skips_the_rest(refused_url):
    code, report, out, _ = check(refused_url)
    assert code == 3
    got = statuses(report)
    assert got["link"] == "fail" and set(list(got.values())[1:]) == {"skipped"}
    assert list(got) == ITEMS and "cannot connect" in out


def test_check_bad_url_is_bad_input():
    proc = subprocess.run(
        [sys.executable, "-m", "mission", "check", "--connect", "bogus:xyz"],
        cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S,
    )  # fmt: skip
    assert proc.returncode == 2 and "expected tcp:HOST:PORT" in proc.stderr
