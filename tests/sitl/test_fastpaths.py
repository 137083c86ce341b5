"""Packing from constructor arguments (sitl.link.Packer) gives pymavlink's own pack(), bit
for bit."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.link import Packer, frame_v2

MESSAGES = [
    (mav.MAVLink_attitude_message, (123, 0.0, -0.0, 1.5, 0.0, 0.0, -0.25)),
    (mav.MAVLink_named_value_float_message, (77, b"LIGHT", 612.0)),
    (mav.MAVLink_distance_sensor_message, (5, 3, 255, 100, 1, 0, 0, 0, 0.0, 0.0, [0.0] * 4, 0)),
    (mav.MAVLink_distance_sensor_message, (5, 3, 255, 0, 1, 0, 0, 0)),  # extensions defaulted
    (
        mav.MAVLink_battery_status_message,
        (0, 0, 0, 32767, [8300] + [65535] * 9, 40, 12, -1, 99),
    ),
    (mav.MAVLink_sys_status_message, (1, 2, 3, 100, 8300, 40, 99, 0, 0, 0, 0, 0, 0)),
    (mav.MAVLink_servo_output_raw_message, (10**9, 0, *range(1000, 1016))),
    (mav.MAVLink_statustext_message, (4, b"target not received last 3secs, stopping", 0, 0)),
]


@pytest.mark.parametrize(("cls", "args"), MESSAGES, ids=lambda v: getattr(v, "msgname", ""))
def test_packer_frames_equal_pymavlink_pack(cls: type, args: tuple) -> None:
    out = Packer(cls)(*args)
    for seq in (0, 200):
        encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        encoder.seq = seq
        assert frame_v2(out, seq, 1, 1) == cls(*args).pack(encoder)
    assert out.message().get_type() == cls.msgname


def test_packer_rejects_a_wrong_argument_count() -> None:
    with pytest.raises(TypeError):
        Packer(mav.MAVLink_attitude_message)(1, 2.0)
