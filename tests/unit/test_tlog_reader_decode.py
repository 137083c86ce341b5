"""The reader's cached decoder builds exactly the objects pymavlink's MAVLink.decode() builds,
for every message type of the ardupilotmega dialect, MAVLink1 and 2, full and zero-trimmed;
so does the link splitter's entry for unsigned MAVLink2 frames (decode_unsigned_v2)."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import mavframe
from companion.mavframe import FastDecoder


def _frame(msg_id: int, payload: bytes, *, v2: bool, seq: int = 7) -> bytes:
    cls = mavlink.mavlink_map[msg_id]
    if v2:
        head = bytes([0xFD, len(payload), 0, 0, seq, 1, 1]) + msg_id.to_bytes(3, "little")
    else:
        head = bytes([0xFE, len(payload), seq, 1, 1, msg_id])
    crc = mavlink.x25crc(head[1:] + payload + bytes((cls.crc_extra,))).crc
    return head + payload + crc.to_bytes(2, "little")


def _same(a: mavlink.MAVLink_message, b: mavlink.MAVLink_message) -> None:
    assert type(a) is type(b)
    assert repr(a.to_dict()) == repr(b.to_dict())  # repr: NaN compares equal to itself
    assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
    assert bytes(a._payload) == bytes(b._payload) and a._crc == b._crc
    assert vars(a._header) == vars(b._header)
    state_a = sorted((k, repr(v)) for k, v in vars(a).items() if k != "_header")
    state_b = sorted((k, repr(v)) for k, v in vars(b).items() if k != "_header")
    assert state_a == state_b  # every attribute pymavlink's constructor sets, same values
    assert list(vars(a)) == list(vars(b))  # in the same order
    assert [type(v) for v in vars(a).values()] == [type(v) for v in vars(b).values()]
    assert type(a._msgbuf) is bytearray and type(a._payload) is bytearray
    assert a.get_seq() == b.get_seq() and a.get_srcComponent() == b.get_srcComponent()


@pytest.mark.parametrize("trim", [False, True])
def test_every_message_type_decodes_like_pymavlink(trim):
    rng = random.Random(5)
    reference = mavlink.MAVLink(None)
    fast = FastDecoder()
    checked = 0
    for msg_id, cls in sorted(mavlink.mavlink_map.items()):
        payload = bytes(rng.randrange(256) for _ in range(cls.unpacker.size))
        if trim:  # MAVLink2 senders drop trailing zero bytes of the payload
            payload = payload[: max(1, len(payload) // 2)]
        for v2 in (True, False) if msg_id < 256 and not trim else (True,):
            frame = _frame(msg_id, payload, v2=v2)
            try:
                want = reference.decode(bytearray(frame))
            except mavlink.MAVError:
                with pytest.raises(mavlink.MAVError):
                    fast.decode(frame)
                continue
            _same(fast.decode(frame), want)
            if v2:  # the link splitter's entry, the header built attribute by attribute
                got = fast.decode_unsigned_v2(frame)
                _same(got, want)
                assert list(vars(got._header).items()) == list(vars(want._header).items())
                assert type(got._header) is type(want._header)
            checked += 1
    assert checked > 200
    assert not mavframe._NO_BYTES  # the empty bytearray copies are made from, still empty


def test_unknown_ids_are_left_to_pymavlink_by_the_splitters_entry():
    frame = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0xEE, 0xEE, 0x00, 0, 0, 0])
    assert FastDecoder().decode_unsigned_v2(frame) is None


def test_bad_crc_and_length_raise_like_pymavlink():
    msg = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    frame = bytearray(msg.pack(mavlink.MAVLink(None, 1, 1)))
    frame[-1] ^= 0xFF
    with pytest.raises(mavlink.MAVError, match="CRC"):
        FastDecoder().decode(bytes(frame))
    frame[-1] ^= 0xFF
    frame[1] += 1
    with pytest.raises(mavlink.MAVError, match="length"):
        FastDecoder().decode(bytes(frame))


def test_messages_share_only_what_pymavlinks_share():
    """Two decodes of one frame: new lists for array fields, new buffers, the class's own
    objects (_fieldnames) as the constructor stores them."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(
        mav.distance_sensor_encode(5, 3, 255, 87, 1, 0, 0, 0, 0.0, 0.0, [1.0, 0.5, 0.0, 0.0]).pack(
            mav
        )
    )
    fast = FastDecoder()
    a, b = fast.decode_unsigned_v2(frame), fast.decode_unsigned_v2(frame)
    want = mavlink.MAVLink(None).decode(bytearray(frame))
    _same(a, want)
    assert a.quaternion == b.quaternion and a.quaternion is not b.quaternion
    assert a._msgbuf is not b._msgbuf and a._payload is not b._payload
    assert a._header is not b._header
    assert a._fieldnames is want._fieldnames
    a.quaternion[0] = 2.0
    a.distance = 1
    _same(b, want)


def test_the_constructor_path_decodes_like_pymavlink():
    """Types whose constructor must run (no template; none in the dialect today) take
    _build's general path: still pymavlink's objects."""
    rng = random.Random(9)
    reference = mavlink.MAVLink(None)
    fast = FastDecoder()
    for msg_id, cls in sorted(mavlink.mavlink_map.items()):
        fast._plan(msg_id).make = None
        payload = bytes(rng.randrange(256) for _ in range(cls.unpacker.size))
        frame = _frame(msg_id, payload, v2=True)
        try:
            want = reference.decode(bytearray(frame))
        except mavlink.MAVError:
            continue
        _same(fast.decode_unsigned_v2(frame), want)
