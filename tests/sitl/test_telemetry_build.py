"""Every telemetry builder is a pure function of the vehicle's state, so two links (or a stream
and a request) in one tick get the same message. Checked on a moving, sensing, armed rover:
each builder called twice after serving the links gives the same payload."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.autopilot import GUIDED
from sitl.virtual import VirtualSitl

TICKS = 600
SPEED_FRACTION = 0.6


def test_every_builder_is_a_pure_function_of_the_state() -> None:
    sitl = VirtualSitl("indoor", seed=3)
    sim = sitl.sim
    links = [sim.open_link(), sim.open_link()]
    ap = sim.autopilot
    sitl.run_for(sim.cfg.sim.ekf_warmup_s + 0.1)
    assert ap.set_mode(GUIDED)
    ap.armed = True
    tel = sim.telemetry
    seen = set()
    for tick in range(TICKS):
        if tick % 100 == 0:  # a fresh heading target before the GUIDED timeout
            q = [0.8775825618903728, 0.0, 0.0, 0.479425538604203]  # yaw 1 rad
            ap.set_attitude_target(
                mav.MAVLink_set_attitude_target_message(0, 1, 1, 0b11, q, 0, 0, 0, SPEED_FRACTION)
            )
        sitl.step()
        for msgid in tel.builders:
            first = tel.build(msgid)
            again = tel.build(msgid)
            if first is None:
                assert again is None
                continue
            seen.add(msgid)
            assert first.payload == again.payload, msgid
        for link in links:
            link.take()
    assert seen == set(tel.builders)  # every builder gave a message at some point
    assert sim.body.distance_m > 0.0  # the rover did move
