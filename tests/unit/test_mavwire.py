"""mavwire against pymavlink, message type by message type, in both directions.

- encode: the frame of every message type of the ardupilotmega dialect, from a message object
  and from a Packer (all fields, or the MAVLink2 extensions left out), is pymavlink's pack();
- decode: every type's frame (full, cut by MAVLink2's zero trimming, longer than the dialect
  knows) gives the object pymavlink's decode() gives: class, attributes in order, header;
  frames that are pymavlink's business (MAVLink1, signed, unknown id, bad CRC) give None;
- Parser: random streams of good, foreign, MAVLink1, signed, unknown-id, CRC-damaged and
  bad-flag frames with junk between them, cut into random reads, give what pymavlink's
  parse_buffer gives for the same reads (bad data included), with and without signing.
"""

from __future__ import annotations

import random
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavwire

KEY = bytes(range(32))
ZERO_CHANCE = 0.4  # zeros exercise MAVLink2's trailing-zero truncation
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
TYPES = [mavlink.mavlink_map[i] for i in sorted(mavlink.mavlink_map)]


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


def random_args(rng: random.Random, cls: type) -> list[Any]:
    """Constructor arguments: arrays as lists, char fields as NUL-free (maybe short) bytes."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args: list[Any] = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = lengths[name]
        if ftype == "char":
            args.append(bytes(rng.choice(b"ABCxyz_09") for _ in range(rng.randint(0, length))))
        elif length:
            args.append([_value(rng, ftype) for _ in range(length)])
        else:
            args.append(_value(rng, ftype))
    return args


def _packed(msg: Any, seq: int, sysid: int = 1, compid: int = 1) -> bytes:
    encoder = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    encoder.seq = seq
    return bytes(msg.pack(encoder))


def _frame(msgid: int, payload: bytes, seq: int = 7) -> bytes:
    """A MAVLink2 frame of `payload` as it is (no trimming), CRC right."""
    cls = mavlink.mavlink_map[msgid]
    head = bytes([0xFD, len(payload), 0, 0, seq, 1, 1]) + msgid.to_bytes(3, "little")
    crc = mavlink.x25crc(head[1:] + payload + bytes((cls.crc_extra,))).crc
    return head + payload + crc.to_bytes(2, "little")


def _state(msg: Any) -> list[tuple[str, Any]]:
    """Everything pymavlink keeps on a message, in order (repr: NaN equals itself)."""
    state = [(k, repr(v)) for k, v in vars(msg).items() if k != "_header"]
    state += [(k, type(v).__name__) for k, v in vars(msg).items()]
    return [*state, ("header", list(vars(msg._header).items())), ("class", type(msg))]


# -- encode ------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2])
def test_every_type_encodes_as_pymavlink_packs(seed: int) -> None:
    rng = random.Random(seed)
    for cls in TYPES:
        args = random_args(rng, cls)
        seq, sysid, compid = rng.randrange(256), rng.randrange(1, 256), rng.randrange(256)
        plain, ours = cls(*args), cls(*args)
        want = _packed(plain, seq, sysid, compid)
        assert mavwire.encode(ours, seq, sysid, compid) == want, cls.msgname
        assert _state(ours) == _state(plain)  # as pack() leaves it
        packed = mavwire.Packer(cls)(*args)
        assert mavwire.encode(packed, seq, sysid, compid) == want, cls.msgname
        assert packed.get_type() == cls.msgname
        assert _state(packed.message()) == _state(cls(*args))


@pytest.mark.parametrize("shape", ["random", "zero tail", "all zero"])
def test_decoded_messages_encode_as_pymavlink_packs(shape: str) -> None:
    """Values as pymavlink's own decoded objects hold them (NaNs, strings cut at NUL)."""
    rng = random.Random(shape)
    reference = mavlink.MAVLink(None)
    checked = 0
    for cls in TYPES:
        payload = bytearray(rng.randrange(256) for _ in range(cls.unpacker.size))
        if shape == "zero tail":
            cut = rng.randrange(len(payload) + 1)
            payload[cut:] = bytes(len(payload) - cut)
        elif shape == "all zero":
            payload = bytearray(len(payload))
        msg = reference.decode(bytearray(_frame(cls.id, bytes(payload))))
        try:
            want = _packed(msg, 9)
        except struct.error:  # a decoded value pymavlink cannot pack back (it raises too)
            with pytest.raises(struct.error):
                mavwire.encode(msg, 9, 1, 1)
            continue
        assert mavwire.encode(msg, 9, 1, 1) == want, cls.msgname
        checked += 1
    assert checked > 250


@pytest.mark.parametrize("seed", [3, 4])
def test_packer_without_extensions_packs_as_the_constructor_fills_them_in(seed: int) -> None:
    rng = random.Random(seed)
    checked = 0
    for cls in TYPES:
        required = mavwire.Packer(cls).type.required
        args = random_args(rng, cls)
        for given in range(required, len(args)):  # none, then some of the extensions
            short = args[:given]
            packed = mavwire.Packer(cls)(*short)
            assert mavwire.encode(packed, 5, 1, 1) == _packed(cls(*short), 5), cls.msgname
            assert _state(packed.message()) == _state(cls(*short))
            checked += given == required
    assert checked > 50  # the dialect's messages with extensions were all seen


def test_wrong_field_counts_and_foreign_classes_say_what_was_expected() -> None:
    attitude = mavwire.Packer(mavlink.MAVLink_attitude_message)
    with pytest.raises(TypeError, match=r"ATTITUDE: expected 7 to 7 fields \(time_boot_ms, "):
        attitude(1, 2.0)
    with pytest.raises(TypeError, match="DISTANCE_SENSOR: expected 8 to 12 fields"):
        mavwire.Packer(mavlink.MAVLink_distance_sensor_message)(*range(13))
    with pytest.raises(TypeError, match="not a message of the ardupilotmega dialect"):
        mavwire.encode(mavlink.MAVLink_bad_data(b"x", "junk"), 0, 1, 1)


# -- decode ------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", ["full", "trimmed", "longer"])
def test_every_type_decodes_as_pymavlink_decodes(shape: str) -> None:
    rng = random.Random(shape)
    reference = mavlink.MAVLink(None)
    for cls in TYPES:
        payload = bytes(rng.randrange(256) for _ in range(cls.unpacker.size))
        if shape == "trimmed":  # MAVLink2 senders drop trailing zero bytes
            payload = payload[: max(1, len(payload) // 2)]
        elif shape == "longer":  # extensions of a newer dialect: cut off
            payload = (payload + bytes(rng.randrange(256) for _ in range(8)))[:255]
        frame = _frame(cls.id, payload, seq=rng.randrange(256))
        got = mavwire.decode(frame)
        assert _state(got) == _state(reference.decode(bytearray(frame))), cls.msgname
        assert bytes(got.get_msgbuf()) == frame


def test_decoded_messages_share_nothing_mutable() -> None:
    frame = _packed(mavlink.MAVLink_distance_sensor_message(5, 3, 255, 87, 1, 0, 0, 0, 0.0, 0.0,
                                                            [1.0, 0.5, 0.0, 0.0]), 0)  # fmt: skip
    a, b = mavwire.decode(frame), mavwire.decode(frame)
    assert a.quaternion == b.quaternion and a.quaternion is not b.quaternion
    assert a._msgbuf is not b._msgbuf and a._header is not b._header
    assert a._fieldnames is mavlink.MAVLink_distance_sensor_message.fieldnames  # as pymavlink's


def test_frames_for_pymavlink_decode_to_none() -> None:
    msg = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    good = _packed(msg, 0)
    v1 = mavlink.MAVLink(None, 1, 1)
    signer = mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key, signer.signing.sign_outgoing = KEY, True
    bad_crc, unknown, flags = bytearray(good), bytearray(good), bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown[7:10] = (0xEE, 0xEE, 0x00)
    flags[2] = 0x02
    assert mavwire.decode(good) is not None
    for frame in (
        bytes(msg.pack(v1, force_mavlink1=True)),
        bytes(msg.pack(signer)),
        bytes(bad_crc),
        bytes(unknown),
        bytes(flags),
        good[:-1],
        good + b"\x00",
        good[:9],
    ):
        assert mavwire.decode(frame) is None, frame.hex()


# -- the parser: split and decode ----------------------------------------------------------------


def random_stream(rng: random.Random, frames: int = 300) -> bytes:
    """The autopilot's frames with others' (sysid 7), MAVLink1, signed, unknown-id, bad-CRC
    and bad-flag frames and runs of junk between them."""
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signed = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key, signed.signing.sign_outgoing, signed.signing.timestamp = KEY, True, 1
    out = []
    for _ in range(frames):
        kind = rng.random()
        src = other if kind < 0.1 else v1 if kind < 0.15 else signed if kind < 0.2 else ap
        cls = rng.choice(TYPES)
        msg = cls(*random_args(rng, cls))
        try:
            frame = bytearray(msg.pack(src, force_mavlink1=src is v1))
        except (struct.error, KeyError):  # ids above 255 have no MAVLink1 frame
            frame = bytearray(msg.pack(ap))
        src.seq = (src.seq + 1) % 256
        damage = rng.random()
        if damage < 0.05:
            frame[-1] ^= 0x55  # CRC
        elif damage < 0.08 and frame[0] == mavwire.V2:
            frame[7:10] = (0xEE, 0xEE, 0x00)  # an id the dialect does not have
        elif damage < 0.10 and frame[0] == mavwire.V2:
            frame[2] |= 0x04  # an incompat flag pymavlink does not know
        out.append(bytes(frame))
        if rng.random() < 0.08:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20))))
    return b"".join(out)


def random_reads(rng: random.Random, stream: bytes) -> list[bytes]:
    reads, i = [], 0
    while i < len(stream):
        n = rng.choice([1, 2, 7, 30, 200, 5000])
        reads.append(stream[i : i + n])
        i += n
    return reads


def _key(msg: Any) -> tuple:
    fields = {} if isinstance(msg, mavlink.MAVLink_bad_data) else msg.to_dict()
    header = vars(msg._header) if msg._header is not None else None
    return (type(msg), bytes(msg.get_msgbuf()), repr(sorted(fields.items())), header)


def _even_ids(_mav: mavlink.MAVLink, msgid: int) -> bool:
    return msgid % 2 == 0


def _parsers(signing: bool) -> tuple[mavwire.Parser, mavlink.MAVLink]:
    mavs = [mavlink.MAVLink(None), mavlink.MAVLink(None)]
    for mav in mavs:
        mav.robust_parsing = True
        if signing:  # signed frames checked, unsigned ones of even ids accepted
            mav.signing.secret_key = KEY
            mav.signing.allow_unsigned_callback = _even_ids
    return mavwire.Parser(mavs[0]), mavs[1]


@pytest.mark.parametrize("signing", [False, True], ids=["plain", "signing"])
@pytest.mark.parametrize("seed", range(6))
def test_parser_gives_what_pymavlink_parse_buffer_gives(seed: int, signing: bool) -> None:
    rng = random.Random(seed)
    stream = random_stream(rng)
    parser, reference = _parsers(signing)
    got, want = [], []
    for data in random_reads(rng, stream):
        got += parser.parse(data)
        want += reference.parse_buffer(data) or []
    assert [_key(m) for m in got] == [_key(m) for m in want]
    assert {type(m) for m in want} > {mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown}
    mav = parser.mav
    assert mav.total_receive_errors == reference.total_receive_errors
    assert vars(mav.signing) == vars(reference.signing)
    left = parser._rest + bytes(mav.buf[mav.buf_index :])  # an incomplete frame waits
    assert left == bytes(reference.buf[reference.buf_index :])


def test_parser_hands_over_to_pymavlink_while_signing_and_back() -> None:
    """Signing switched on and off between reads (as SETUP_SIGNING does): the messages are
    still parse_buffer's, with a frame cut by each switch."""
    rng = random.Random(7)
    reads = random_reads(rng, random_stream(rng))
    parser, reference = _parsers(False)
    got, want = [], []
    for i, data in enumerate(reads):
        key = KEY if i % 3 == 1 else None
        parser.mav.signing.secret_key = reference.signing.secret_key = key
        got += parser.parse(data)
        want += reference.parse_buffer(data) or []
    assert [_key(m) for m in got] == [_key(m) for m in want]
