"""Cross-check with an independent MAVLink client: MAVSDK (the `mavsdk` 4.x package).

MAVSDK 4.x links the C++ library in-process (no separate mavsdk_server); it connects out to
the simulator's TCP port with a "tcpout://HOST:PORT" URL. It must recognise an ArduPilot
rover, read battery / heading / distance sensor, arm, drive the head with set_actuator
(which MAVSDK turns into DO_SET_SERVO for ArduPilot), and move it in GUIDED — with its
own background requests (AUTOPILOT_VERSION, HOME_POSITION, intervals) answered.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, ConnectionResult, Mavsdk, Vehicle
from mavsdk.plugins.action.action import Action
from mavsdk.plugins.offboard.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry.telemetry import Telemetry

GUARD_S = 30.0


def eventually(probe: Callable[[], Any], ok: Callable[[Any], bool]) -> Any:
    """Poll a MAVSDK getter until its value satisfies `ok` (guard against hangs only)."""
    deadline = time.monotonic() + GUARD_S
    value = None
    while time.monotonic() < deadline:
        try:
            value = probe()
        except Exception:  # MAVSDK raises until the first message of that kind arrived
            value = None
        if value is not None and ok(value):
            return value
        time.sleep(0.05)
    raise AssertionError(f"MAVSDK never saw the expected value (last: {value!r})")


def test_mavsdk_sees_arms_actuates_and_moves(served):
    s = served(mission="concrete", speedup=2.0, overrides={"sim": {"ekf_warmup_s": 1.0}})
    sim = s.sim
    with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as drone:
        assert drone.add_any_connection(f"tcpout://127.0.0.1:{s.port}") == ConnectionResult.SUCCESS
        system = drone.first_autopilot(GUARD_S)
        assert system is not None
        assert system.autopilot_type() == Autopilot.ARDUPILOT
        assert system.vehicle_type() == Vehicle.ROVER
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)

        battery = eventually(telemetry.battery, lambda b: b.voltage_v > 0)
        assert battery.voltage_v == pytest.approx(sim.battery.voltage, abs=0.1)
        heading = eventually(telemetry.heading, lambda h: not math.isnan(h.heading_deg))
        assert heading.heading_deg == pytest.approx(180.0, abs=1.0)  # concrete starts south
        dist = eventually(telemetry.distance_sensor, lambda d: d.maximum_distance_m > 0)
        assert dist.minimum_distance_m == pytest.approx(0.03)
        assert dist.maximum_distance_m == pytest.approx(2.55)
        eventually(telemetry.health, lambda h: h.is_global_position_ok and h.is_home_position_ok)

        action.arm()
        assert sim.autopilot.armed
        action.set_actuator(9, 1500.0)  # DO_SET_SERVO(9, 1500): head to 180 deg
        eventually(lambda: sim.head.angle_deg, lambda a: a == 180.0)

        x0, y0 = sim.body.x, sim.body.y
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.5, 0.0, 90.0))  # east at 0.5 m/s
        offboard.start()  # ArduPilot: GUIDED + SET_POSITION_TARGET_LOCAL_NED
        assert sim.autopilot.mode_name == "GUIDED"
        moved = eventually(lambda: math.hypot(sim.body.x - x0, sim.body.y - y0), lambda d: d > 0.5)
        assert moved > 0.5 and sim.body.y > y0
        offboard.stop()
        action.disarm()
        assert not sim.autopilot.armed
