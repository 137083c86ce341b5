"""The link's cached encoder does exactly what pymavlink's MAVLink.send() does, for every
message type of the ardupilotmega dialect: the bytes written, the state left on the message
(`_payload`, `_header`, `_msgbuf`, `_crc`), the sequence number and the counters; and leaves
everything to pymavlink (touching nothing) when the link signs, has a send callback, is not
MAVLink2, or the message cannot be packed."""

from __future__ import annotations

import random
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mavframe import FastEncoder


class _Capture:
    def __init__(self) -> None:
        self.written: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.written.append(bytes(data))


def _mav(seq: int = 0, sysid: int = 3, compid: int = 191) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(_Capture(), srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mav


def _twins(msg_id: int, payload: bytes) -> tuple[mavlink.MAVLink_message, ...]:
    """Two equal messages of this type holding the fields of `payload` (decoded, so arrays,
    strings and extensions are as pymavlink's own objects keep them)."""
    cls = mavlink.mavlink_map[msg_id]
    head = bytes([0xFD, len(payload), 0, 0, 9, 1, 1]) + msg_id.to_bytes(3, "little")
    crc = mavlink.x25crc(head[1:] + payload + bytes((cls.crc_extra,))).crc
    frame = head + payload + crc.to_bytes(2, "little")
    decoder = mavlink.MAVLink(None)
    return decoder.decode(bytearray(frame)), decoder.decode(bytearray(frame))


def _state(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> tuple:
    fields = sorted((k, repr(v)) for k, v in vars(msg).items() if k != "_header")
    return (
        mav.file.written, mav.seq, mav.total_packets_sent, mav.total_bytes_sent,
        fields, list(vars(msg)), list(vars(msg._header).items()), type(msg._header),
        type(msg._msgbuf), type(msg._payload),
    )  # fmt: skip


def _payload(rng: random.Random, size: int, shape: str) -> bytes:
    data = bytearray(rng.randrange(256) for _ in range(size))
    if shape == "zero tail":  # MAVLink2 drops trailing zero bytes on the wire
        cut = rng.randrange(size + 1)
        data[cut:] = bytes(size - cut)
    elif shape == "all zero":
        data = bytearray(size)
    return bytes(data)


@pytest.mark.parametrize("shape", ["random", "zero tail", "all zero"])
def test_every_message_type_sends_like_pymavlink(shape):
    rng = random.Random(11)
    fast = FastEncoder()
    checked = 0
    for msg_id, cls in sorted(mavlink.mavlink_map.items()):
        seq = rng.choice([0, 1, 254, 255, rng.randrange(256)])
        slow_msg, fast_msg = _twins(msg_id, _payload(rng, cls.unpacker.size, shape))
        slow_mav, fast_mav = _mav(seq), _mav(seq)
        try:
            slow_mav.send(slow_msg)
        except struct.error:  # a decoded value pymavlink cannot pack back: it raises alone
            assert not fast.send(fast_mav, fast_msg)
            continue
        assert fast.send(fast_mav, fast_msg)
        assert _state(fast_mav, fast_msg) == _state(slow_mav, slow_msg)
        checked += 1
    assert checked > 250


def test_consecutive_sends_advance_the_sequence_as_pymavlink():
    slow_mav, fast_mav = _mav(250), _mav(250)
    fast = FastEncoder()
    for i in range(10):
        slow_mav.send(slow_mav.heartbeat_encode(18, 8, 0, i, 4))
        assert fast.send(fast_mav, fast_mav.heartbeat_encode(18, 8, 0, i, 4))
        slow_mav.send(slow_mav.param_request_read_encode(1, 1, b"LIGHT_GAIN", -1))
        assert fast.send(fast_mav, fast_mav.param_request_read_encode(1, 1, b"LIGHT_GAIN", -1))
    assert fast_mav.file.written == slow_mav.file.written
    assert fast_mav.seq == slow_mav.seq == 14


def test_send_frame_returns_the_frame_written():
    fast = FastEncoder()
    mav = _mav(7)
    msg = mav.set_attitude_target_encode(1, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    frame = fast.send_frame(mav, msg)
    assert type(frame) is bytes
    assert mav.file.written == [frame] and frame == bytes(msg.get_msgbuf())
    signed = _mav()
    signed.signing.sign_outgoing = True
    assert fast.send_frame(signed, signed.heartbeat_encode(18, 8, 0, 0, 4)) is None


def _untouched(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> None:
    before = _state(mav, msg)
    assert not FastEncoder().send(mav, msg)
    assert _state(mav, msg) == before


def test_signed_links_and_send_callbacks_stay_pymavlinks():
    signed = _mav()
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    _untouched(signed, signed.heartbeat_encode(18, 8, 0, 0, 4))
    watched = _mav()
    watched.send_callback = lambda msg: None
    _untouched(watched, watched.heartbeat_encode(18, 8, 0, 0, 4))


def test_mavlink1_stays_pymavlinks(monkeypatch):
    monkeypatch.setattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0")
    mav = _mav()
    _untouched(mav, mav.heartbeat_encode(18, 8, 0, 0, 4))


def test_a_message_class_of_its_own_stays_pymavlinks():
    class Heartbeat(mavlink.MAVLink_heartbeat_message):
        pass

    _untouched(_mav(), Heartbeat(18, 8, 0, 0, 4, 3))


def test_what_pymavlink_cannot_pack_is_left_for_it_to_raise():
    mav = _mav()
    out_of_range = mav.heartbeat_encode(300, 8, 0, 0, 4)
    _untouched(mav, out_of_range)
    with pytest.raises(struct.error):
        mav.send(out_of_range)
    short_array = mav.set_attitude_target_encode(0, 1, 1, 0, [1.0, 0.0], 0, 0, 0, 0.5)
    _untouched(mav, short_array)
    with pytest.raises(IndexError):
        mav.send(short_array)
    missing = mav.heartbeat_encode(18, 8, 0, 0, 4)
    del missing.custom_mode
    _untouched(mav, missing)
    bad_seq = _mav(seq=256)
    _untouched(bad_seq, bad_seq.heartbeat_encode(18, 8, 0, 0, 4))
