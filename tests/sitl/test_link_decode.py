"""Link.feed's own cut-and-decode of unsigned MAVLink2 frames must give exactly what
pymavlink's parser gives: the same message objects (every attribute, header included), the
same parser counters and the same link counters, for every message type and for the bytes it
leaves to pymavlink (MAVLink1, signed frames, junk, bad CRCs, unknown ids, split frames).
The way out too: frame_v2 (from message objects and from Packer) against pymavlink's pack()
for every message type, so the frames this suite decodes are also the ones the link sends."""

from __future__ import annotations

import random
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.config import load_config
from sitl.faults import FaultInjector
from sitl.link import Link, Packer, decode_unsigned_v2, frame_v2

SAMPLES_PER_TYPE = 6
ZERO_CHANCE = 0.4  # zeros exercise MAVLink2's trailing-zero truncation
KEY = bytes(range(32))
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "uint8_t_mavlink_version": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
PARSER_STATE = (
    "total_bytes_received",
    "total_packets_received",
    "total_receive_errors",
    "expected_length",
    "have_prefix_error",
)


def _value(rng: random.Random, ftype: str) -> Any:
    """One random field value that survives a pack/unpack round trip unchanged."""
    if rng.random() < ZERO_CHANCE:
        return 0.0 if ftype in ("float", "double") else 0
    if ftype == "float":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0]
    if ftype == "double":
        return rng.uniform(-1e9, 1e9)
    lo, hi = INT_RANGES[ftype]
    return rng.randint(lo, hi)


def _args(rng: random.Random, cls: type) -> list[Any]:
    """Constructor arguments: arrays as lists, char fields as NUL-free (maybe short) bytes."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args: list[Any] = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = lengths[name]
        if ftype == "char":
            size = rng.randint(0, max(1, length))
            args.append(bytes(rng.choice(b"ABCxyz_09") for _ in range(size)))
        elif length:
            args.append([_value(rng, ftype) for _ in range(length)])
        else:
            args.append(_value(rng, ftype))
    return args


def _frames(seed: int) -> list[bytes]:
    """pymavlink-packed MAVLink2 frames of every type it knows."""
    rng = random.Random(seed)
    encoder = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    frames = []
    for msgid in sorted(mav.mavlink_map):
        cls = mav.mavlink_map[msgid]
        for _ in range(SAMPLES_PER_TYPE):
            frames.append(bytes(cls(*_args(rng, cls)).pack(encoder)))
            encoder.seq = (encoder.seq + 1) & 0xFF
    return frames


def _link() -> Link:
    faults = FaultInjector(load_config().faults, random.Random(0))
    return Link(0, 1, 1, 0.0, faults, 1 << 20)


def _reference(parser: mav.MAVLink, data: bytes) -> list[Any]:
    """Every message pymavlink's parser returns for `data` (bad data included)."""
    out = []
    msg = parser.parse_char(data)
    while msg is not None:
        out.append(msg)
        msg = parser.parse_char(b"")
    return out


def _state(msg: Any) -> dict[str, Any]:
    state = dict(msg.__dict__)
    state["_header"] = msg._header.__dict__
    state["_class"] = type(msg)
    return state


def _assert_same(chunks: list[bytes], signed: bool = False) -> None:
    """Feeding `chunks` to a Link gives pymavlink's messages, counters and parser state."""
    link = _link()
    parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    parser.robust_parsing = True
    if signed:
        link.enable_signing(KEY, 0, frozenset({mav.MAVLINK_MSG_ID_HEARTBEAT}), False)
        parser.signing.secret_key = KEY
        parser.signing.allow_unsigned_callback = lambda _m, msgid: msgid == 0
    got: list[Any] = []
    want: list[Any] = []
    for chunk in chunks:
        got += link.feed(chunk, 0.0)
        want += _reference(parser, chunk)
    valid = [m for m in want if not isinstance(m, mav.MAVLink_bad_data)]
    assert [_state(m) for m in got] == [_state(m) for m in valid]
    assert link.received == len(valid)
    assert link.bad_packets == len(want) - len(valid)
    for name in PARSER_STATE:
        assert getattr(link.mav, name) == getattr(parser, name), name
    assert link.mav.buf_len() == parser.buf_len()
    assert bytes(link.mav.buf[link.mav.buf_index :]) == bytes(parser.buf[parser.buf_index :])


@pytest.mark.parametrize("seed", [0, 1])
def test_every_message_type_one_frame_per_feed(seed: int) -> None:
    _assert_same(_frames(seed))


def test_many_frames_in_one_feed() -> None:
    frames = _frames(2)
    _assert_same([b"".join(frames[i : i + 7]) for i in range(0, len(frames), 7)])


def test_fast_decode_covers_the_frames_it_is_given() -> None:
    frames = _frames(3)
    assert all(decode_unsigned_v2(frame, 0) is not None for frame in frames)


def test_frames_split_across_feeds() -> None:
    stream = b"".join(_frames(4)[:200])
    rng = random.Random(4)
    chunks, i = [], 0
    while i < len(stream):
        step = rng.randint(1, 90)
        chunks.append(stream[i : i + step])
        i += step
    _assert_same(chunks)


def test_junk_bad_crc_and_unknown_ids() -> None:
    frames = _frames(5)[:60]
    bad_crc = bytearray(frames[3])
    bad_crc[-1] ^= 0x55
    unknown = bytearray(frames[4])
    unknown[7:10] = (0xFE, 0xFF, 0x00)  # an id this dialect does not have
    bad_flags = bytearray(frames[5])
    bad_flags[2] = 0x02  # an incompat flag pymavlink rejects
    chunks = [
        b"\x00\x11junk" + frames[0],
        frames[1] + b"\x33" * 5 + frames[2],
        bytes(bad_crc) + frames[6],
        bytes(unknown),
        bytes(bad_flags) + frames[7],
        frames[8][:5],
        frames[8][5:] + frames[9],
        *frames[10:],
    ]
    _assert_same(chunks)


def test_mavlink1_frames_go_to_pymavlink() -> None:
    encoder = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    v1 = [
        mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(encoder, force_mavlink1=True),
        mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
            encoder, force_mavlink1=True
        ),
    ]
    frames = _frames(6)[:20]
    _assert_same([v1[0] + frames[0], frames[1] + v1[1], *frames[2:]])


def test_signed_frames_and_signing_links() -> None:
    signer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    signer.signing.secret_key = KEY
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = 1
    signed = [
        mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(signer),
        mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(signer),
    ]
    frames = _frames(7)[:30]
    chunks = [signed[0] + frames[0], frames[1], signed[1], *frames[2:]]
    _assert_same(chunks)  # a link without signing: signed frames are pymavlink's
    _assert_same(chunks, signed=True)  # a signing link: pymavlink checks everything


@pytest.mark.parametrize("seed", [8, 9])
def test_frame_v2_of_every_type_equals_pymavlink_pack(seed: int) -> None:
    rng = random.Random(seed)
    for msgid in sorted(mav.mavlink_map):
        cls = mav.mavlink_map[msgid]
        args = _args(rng, cls)
        seq = rng.randint(0, 255)
        encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        encoder.seq = seq
        want = bytes(cls(*args).pack(encoder))
        assert frame_v2(cls(*args), seq, 1, 1) == want, cls.msgname
        try:
            packer = Packer(cls)
        except TypeError:  # constructor arguments that are not its fields
            continue
        assert frame_v2(packer(*args), seq, 1, 1) == want, cls.msgname
