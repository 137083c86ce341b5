"""HumaqRover-v0 over real TCP on 127.0.0.1 to a `humaq sitl` subprocess (the fixture stops it).

The connection string is the only change from the in-process env: the companion connects,
brings the vehicle up and carries out every action over the socket, as `humaq companion`
does against a flight controller.
"""

from __future__ import annotations

import time

import gymnasium
import pytest
from pymavlink import mavutil

import mission.gym
from companion.vehicle import GUIDED, HOLD, heading_error_deg
from sitl.missions import load_mission

SPEEDUP = 20.0  # sim s per wall s
TURN_TOLERANCE_DEG = 15.0  # the companion's turn tolerance (10) plus drift while driving
HEARTBEAT_WAIT_S = 10.0  # wall


def _mode_of(url: str) -> int:
    """The autopilot's mode, read by a second MAVLink client of the simulator."""
    conn = mavutil.mavlink_connection(url, source_system=1, source_component=190)
    try:
        deadline = time.monotonic() + HEARTBEAT_WAIT_S
        while time.monotonic() < deadline:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if msg is not None and msg.get_srcComponent() == 1:
                return int(msg.custom_mode)
        pytest.fail("no autopilot HEARTBEAT on a second link")
    finally:
        conn.close()


def test_env_over_tcp_to_humaq_sitl_steps_the_real_link(sitl_server):
    server = sitl_server(mission="indoor", speedup=SPEEDUP, seed=3)
    env = gymnasium.make(mission.gym.MAKE_ID, link=server.url, mission="indoor")
    try:
        obs, info = env.reset(seed=1)
        assert obs in env.observation_space
        assert info["lamp_distance_m"] is None and info["x_m"] is None  # no truth over a link
        start = info["observation"].sweep
        assert (
            abs(heading_error_deg(load_mission("indoor").start.heading_deg, start.heading_deg)) < 5
        )
        assert _mode_of(server.url) == GUIDED  # the companion took control over the socket
        turn_right = 2 * env.unwrapped.actions.n_levels + 1  # sector 2 (90 deg), level 1
        obs, reward, terminated, truncated, info = env.step(turn_right)
        after = info["observation"].sweep
        assert not terminated and not truncated and info["update_closed"]
        assert obs in env.observation_space
        assert abs(heading_error_deg(start.heading_deg + 90.0, after.heading_deg)) < (
            TURN_TOLERANCE_DEG
        )
        assert after.time_s > start.time_s  # vehicle time from the simulator's time_boot_ms
        assert reward == info["rewards"]["goal"]
    finally:
        env.close()
    assert env.unwrapped.last_summary.end_reason == "interrupted"
    assert _mode_of(server.url) == HOLD  # close() left the vehicle stopped in HOLD
