"""The simulator's own MAVLink2 framing must be byte-identical to pymavlink's `pack()`."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.link import frame_v2
from sitl.virtual import VirtualSitl


def test_frames_match_pymavlink_for_every_message_the_simulator_sends():
    sitl = VirtualSitl("indoor", config={"sim": {"ekf_warmup_s": 0.0}})
    sitl.step()
    encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [build() for build in sitl.sim.telemetry.builders.values()]
    msgs += [
        mav.MAVLink_named_value_float_message(5, b"LIGHT", 612.0),
        mav.MAVLink_statustext_message(4, b"target not received last 3secs, stopping", 0, 0),
        mav.MAVLink_command_ack_message(176, 0, 0, 0, 1, 191),
        mav.MAVLink_param_value_message(b"WP_SPEED", 2.0, 9, 100, 3),
        mav.MAVLink_timesync_message(5, 7),
    ]
    assert all(m is not None for m in msgs)
    for seq, msg in enumerate(msgs):
        encoder.seq = seq
        ours = frame_v2(msg, seq, 1, 1)
        assert ours == msg.pack(encoder), msg.get_type()
        decoded = mav.MAVLink(None).parse_buffer(ours)
        assert decoded and decoded[0].get_type() == msg.get_type()
