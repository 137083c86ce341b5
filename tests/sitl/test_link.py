"""The simulator's per-client Link: sequence numbers, its transmit buffer, faults, parsing."""

from __future__ import annotations

import random

from pymavlink.dialects.v20 import ardupilotmega as mav

import mavwire
from sitl.telemetry import ATTITUDE, DISTANCE_SENSOR
from sitl.virtual import VirtualSitl
from tests.unit.test_mavwire import random_args

MESSAGES = 300  # more than 256: the sequence number wraps
SMALL_TX_LIMIT = 500  # a few dozen frames: the buffer overflows
DRAIN_EVERY = 25  # messages between reads: more than SMALL_TX_LIMIT holds


def _link(tx_limit: int = 1 << 20, **kw):
    sitl = VirtualSitl("indoor", seed=1, **kw)
    link = sitl.sim.open_link()
    link.tx_limit = tx_limit
    return link


def _messages(rng: random.Random) -> list:
    """Packed messages and pymavlink message objects of random types."""
    msgs = []
    classes = [mav.mavlink_map[i] for i in sorted(mav.mavlink_map)]
    for _ in range(MESSAGES):
        cls = rng.choice(classes)
        args = random_args(rng, cls)
        msgs.append(mavwire.Packer(cls)(*args) if rng.random() < 0.8 else cls(*args))
    return msgs


def test_sends_frames_in_sequence_and_counts_what_did_not_fit() -> None:
    msgs = _messages(random.Random(1))
    link, small = _link(), _link(SMALL_TX_LIMIT)
    want, kept, lost = b"", b"", 0
    for seq, msg in enumerate(msgs):
        frame = mavwire.encode(msg, seq % 256, 1, 1)
        want += frame
        link.send(msg, 1.0)
        small.send(msg, 1.0)
        if len(kept) + len(frame) > SMALL_TX_LIMIT:  # the client did not read: lost
            lost += 1
        else:
            kept += frame
        if seq % DRAIN_EVERY == 0:  # read now and then, as a client would
            assert small.take() == kept
            kept = b""
    assert link.take() == want and link.mav.seq == MESSAGES % 256
    assert small.take() == kept
    assert small.tx_overflow == lost > 0


def test_faults_drop_frames_but_the_sequence_goes_on() -> None:
    link = _link(faults={"drop_out": 0.5})
    for _ in range(50):
        link.send(DISTANCE_SENSOR(1, 3, 255, 100, 1, 0, 0, 0), 1.0)
    assert link.faults.counters.dropped_out > 0
    assert link.mav.seq == 50
    frames = mav.MAVLink(None).parse_buffer(link.take()) or []
    assert len(frames) == 50 - link.faults.counters.dropped_out
    assert len({m.get_seq() for m in frames}) == len(frames)


def test_feed_hands_on_messages_and_counts_bad_packets() -> None:
    link = _link()
    client = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    good = client.heartbeat_encode(6, 8, 0, 0, 0).pack(client)
    bad_crc = bytearray(client.system_time_encode(1, 2).pack(client))
    bad_crc[-1] ^= 0xFF
    got = link.feed(b"\x00junk" + good + bytes(bad_crc) + good[:5], 0.0)
    got += link.feed(good[5:] + ATTITUDE(1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0).pack(client), 0.0)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "HEARTBEAT", "ATTITUDE"]
    assert link.received == 3 and link.active
    assert link.bad_packets == 2  # a run of junk, a CRC error
