"""The Link's frame splitter sorts exactly what pymavlink's parse_buffer returns, byte for byte.

Random streams of good, foreign, MAVLink1, signed, unknown-id, CRC-damaged and bad-flag
frames with junk between them, cut into random reads, go through the Link and through a
plain pymavlink parser; the accepted messages (type, fields, header, buffer), what was
recorded, the link's counts of foreign, unknown and bad frames and the parser's counters
must be what the plain parser's output, sorted by source, gives.
"""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link import Link


class _NoTransport(Link):
    def _write(self, data: bytes) -> None:
        pass

    def _read(self) -> bytes:
        return b""

    def _wait(self, timeout_s: float) -> None:
        pass

    def _close(self) -> None:
        pass


def _frames(rng: random.Random) -> list[bytes]:
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    signed = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1
    makers = [
        lambda m: m.heartbeat_encode(10, 3, 1, 15, 4),
        lambda m: m.attitude_encode(rng.randrange(1 << 32), 0.0, 0.0, rng.uniform(-3, 3), 0, 0, 0),
        lambda m: m.named_value_float_encode(rng.randrange(1 << 20), b"LIGHT", rng.random()),
        lambda m: m.distance_sensor_encode(5, 3, 255, rng.randrange(256), 1, 0, 0, 0),
        lambda m: m.statustext_encode(6, b"hello world", 0, 0),
        lambda m: m.battery_status_encode(0, 0, 0, 0, [8400] + [65535] * 9, 0, 0, 0, 90),
        lambda m: m.system_time_encode(0, rng.randrange(1 << 32)),
    ]
    out = []
    for _ in range(300):
        kind = rng.random()
        src = other if kind < 0.1 else v1 if kind < 0.15 else signed if kind < 0.2 else ap
        frame = bytearray(rng.choice(makers)(src).pack(src, force_mavlink1=src is v1))
        damage = rng.random()
        if damage < 0.05:
            frame[-1] ^= 0x55  # CRC
        elif damage < 0.08 and frame[0] == 0xFD:
            frame[7] = 0xEE  # unknown id
            frame[8] = 0xEE
        elif damage < 0.10 and frame[0] == 0xFD:
            frame[2] |= 0x04  # unknown incompat flag
        out.append(bytes(frame))
        if rng.random() < 0.08:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20))))
    return out


def _key(msg) -> tuple:
    fields = {} if msg.get_type() == "BAD_DATA" else msg.to_dict()
    header = vars(msg._header) if hasattr(msg, "_header") else None
    return (msg.get_type(), bytes(msg.get_msgbuf()), repr(sorted(fields.items())), header)


class _Sink:
    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write_packet(self, data: bytes) -> None:
        self.packets.append(bytes(data))


def _sort(msgs: list) -> tuple[list, dict[str, int]]:
    """pymavlink's messages as the link sorts them: the autopilot's (1/1), and counts."""
    ours, counts = [], {"bad": 0, "unknown": 0, "foreign": 0}
    for m in msgs:
        if m.get_type() == "BAD_DATA":
            counts["bad"] += 1
        elif isinstance(m, mavlink.MAVLink_unknown):
            counts["unknown"] += 1
        elif (m.get_srcSystem(), m.get_srcComponent()) != (1, 1):
            counts["foreign"] += 1
        else:
            ours.append(m)
    return ours, counts


@pytest.mark.parametrize("seed", range(8))
def test_split_equals_pymavlink_parse_buffer(seed):
    rng = random.Random(seed)
    stream = b"".join(_frames(rng))
    reads = []
    i = 0
    while i < len(stream):
        n = rng.choice([1, 2, 7, 30, 200, 5000])
        reads.append(stream[i : i + n])
        i += n
    sink = _Sink()
    link = _NoTransport(recorder=sink)
    ref = mavlink.MAVLink(None)
    ref.robust_parsing = True
    want = []
    for data in reads:
        link._feed(data)
        want.extend(ref.parse_buffer(data) or [])
    ours, counts = _sort(want)
    got = list(link._pending)
    assert [_key(m) for m in got] == [_key(m) for m in ours]
    assert sink.packets == [bytes(m.get_msgbuf()) for m in ours]
    c = link.counters
    assert (c.bad_frames, c.unknown_ignored, c.foreign_ignored) == (
        counts["bad"], counts["unknown"], counts["foreign"],
    )  # fmt: skip
    assert c.received == len(ours) and c.bytes_received == len(stream)
    assert link.mav.total_packets_received == ref.total_packets_received
    assert link.mav.total_receive_errors == ref.total_receive_errors
    assert link.mav.signing.sig_count == ref.signing.sig_count
    assert link._rx == bytes(ref.buf[ref.buf_index :])
    assert link.mav.total_bytes_received + len(link._rx) == ref.total_bytes_received
