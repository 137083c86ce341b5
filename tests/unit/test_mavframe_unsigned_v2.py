"""The link's splitter entry `FastDecoder.decode_unsigned_v2` builds exactly the objects
pymavlink's MAVLink.decode() builds (the header included, attribute for attribute and in
the order its constructor sets them), for every message type, full and zero-trimmed."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mavframe import FastDecoder
from tests.unit.test_tlog_reader_decode import _frame, _same


@pytest.mark.parametrize("trim", [False, True])
def test_every_message_type_decodes_like_pymavlink(trim):
    rng = random.Random(8)
    reference = mavlink.MAVLink(None)
    fast = FastDecoder()
    checked = 0
    for msg_id, cls in sorted(mavlink.mavlink_map.items()):
        payload = bytes(rng.randrange(256) for _ in range(cls.unpacker.size))
        if trim:
            payload = payload[: max(1, len(payload) // 3)]
        frame = _frame(msg_id, payload, v2=True, seq=rng.randrange(256))
        try:
            want = reference.decode(bytearray(frame))
        except mavlink.MAVError:
            with pytest.raises(mavlink.MAVError):
                fast.decode_unsigned_v2(frame)
            continue
        got = fast.decode_unsigned_v2(frame)
        _same(got, want)
        assert list(vars(got._header).items()) == list(vars(want._header).items())
        assert type(got._header) is type(want._header)
        checked += 1
    assert checked > 250


def test_unknown_ids_are_left_to_pymavlink():
    frame = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0xEE, 0xEE, 0x00, 0, 0, 0])
    assert FastDecoder().decode_unsigned_v2(frame) is None
