"""The simulator's send fast paths give exactly the bytes of the plain ones.

- Packer called without the MAVLink2 extension arguments packs the base fields alone: the
  frame must equal pymavlink's pack() of the message the constructor completes with defaults.
- Link.send frames an Outgoing itself on an unsigned link without faults: the buffer must hold
  what the general path (`_send_any`, through frame_v2) gives, sequence wrap and overflow
  included.
- Telemetry.distance_sensor sends DISTANCE_SENSOR without its (all-zero) extensions: the same
  bytes as with them spelled out.
"""

from __future__ import annotations

import random
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.link import Link, Outgoing, Packer, frame_v2
from sitl.telemetry import DISTANCE_SENSOR
from sitl.virtual import VirtualSitl
from tests.sitl.test_link_decode import _args

SEQ_WRAP_MESSAGES = 300  # more than 256: the sequence number wraps
SMALL_TX_LIMIT = 500  # a few dozen frames: the buffer overflows
SENSOR_TICKS = 400
DRAIN_EVERY = 25  # messages between reads: more than SMALL_TX_LIMIT holds


def _extension_count(packer: Packer) -> int:
    return len(packer.defaults)


@pytest.mark.parametrize("seed", [3, 4])
def test_packer_without_extensions_equals_pymavlink_pack(seed: int) -> None:
    rng = random.Random(seed)
    checked = 0
    for msgid in sorted(mav.mavlink_map):
        cls = mav.mavlink_map[msgid]
        packer = Packer(cls)
        n_ext = _extension_count(packer)
        if not n_ext:
            continue
        args = _args(rng, cls)
        seq = rng.randint(0, 255)
        for given in range(len(args) - n_ext, len(args)):  # none, then some of the extensions
            short = tuple(args[:given])
            encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)
            encoder.seq = seq
            want = bytes(cls(*short).pack(encoder))
            out = packer(*short)
            assert frame_v2(out, seq, 1, 1) == want, (cls.msgname, given)
            assert out.message().to_dict() == cls(*short).to_dict(), cls.msgname
        checked += 1
    assert checked > 50  # the dialect's messages with extensions were all seen


def test_packer_base_only_payload_with_nonzero_and_zero_fields() -> None:
    """An all-zero base payload is trimmed to one byte, as pymavlink trims it."""
    packer = Packer(mav.MAVLink_distance_sensor_message)
    for args in [(0,) * 8, (1, 0, 0, 0, 0, 0, 0, 0), (0, 0, 0, 0, 0, 0, 0, 9)]:
        encoder = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        want = mav.MAVLink_distance_sensor_message(*args).pack(encoder)
        assert frame_v2(packer(*args), 0, 1, 1) == want


def _link(tx_limit: int) -> Link:
    sitl = VirtualSitl("indoor", seed=1)
    link = sitl.sim.open_link()
    link.tx_limit = tx_limit
    return link


def _messages(rng: random.Random) -> list[Outgoing | mav.MAVLink_message]:
    msgs: list[Any] = []
    classes = [mav.mavlink_map[i] for i in sorted(mav.mavlink_map)]
    for _ in range(SEQ_WRAP_MESSAGES):
        cls = rng.choice(classes)
        args = _args(rng, cls)
        msgs.append(Packer(cls)(*args) if rng.random() < 0.8 else cls(*args))
    return msgs


@pytest.mark.parametrize("tx_limit", [1 << 20, SMALL_TX_LIMIT])
def test_link_send_fast_path_equals_the_general_path(tx_limit: int) -> None:
    rng = random.Random(tx_limit)
    msgs = _messages(rng)
    fast, plain = _link(tx_limit), _link(tx_limit)
    want = bytearray()
    for i, msg in enumerate(msgs):
        fast.send(msg, 1.0)
        plain._send_any(msg, 1.0)
        if i % DRAIN_EVERY == 0:  # read now and then, as a client would
            assert fast.take() == plain.take()
    assert fast.take() == plain.take()
    assert (fast.mav.seq, fast.tx_overflow) == (plain.mav.seq, plain.tx_overflow)
    if tx_limit == SMALL_TX_LIMIT:
        assert plain.tx_overflow > 0
    # and the frames are frame_v2's, seq by seq
    link = _link(1 << 20)
    for seq, msg in enumerate(msgs):
        link.send(msg, 1.0)
        want += frame_v2(msg, seq & 0xFF, 1, 1)
    assert link.take() == bytes(want)


def test_link_send_with_faults_or_signing_takes_the_general_path() -> None:
    sitl = VirtualSitl("indoor", seed=2, faults={"drop_out": 0.5})
    link = sitl.sim.open_link()
    msg = DISTANCE_SENSOR(1, 3, 255, 100, 1, 0, 0, 0)
    for _ in range(50):
        link.send(msg, 1.0)
    assert link.faults.counters.dropped_out > 0
    assert link.mav.seq == 50


def _distance_sensor_plain(sitl: VirtualSitl) -> bytes:
    """The builder as it was: every extension spelled out."""
    sim = sitl.sim
    tel = sim.telemetry
    rf = sim.cfg.rangefinder
    lo, hi, orient = tel._range_limits_cm()
    cm = sim.range_cm
    current = rf.no_echo_cm if cm is None or cm > hi else max(lo, cm)
    msg = DISTANCE_SENSOR(
        tel._ms(), lo, hi, current, rf.sensor_type, rf.instance, orient, 0, 0.0, 0.0, [0.0] * 4, 0
    )
    return frame_v2(msg, 0, 1, 1)


def test_distance_sensor_builder_equals_the_one_with_extensions() -> None:
    sitl = VirtualSitl("indoor", seed=5)
    sim = sitl.sim
    rng = random.Random(5)
    for tick in range(SENSOR_TICKS):
        sitl.step()
        if tick % 50 == 0:  # limits changed by PARAM_SET
            sim.params.set("RNGFND1_MIN", rng.choice([0.03, 0.2, 1.0]))
            sim.params.set("RNGFND1_MAX", rng.choice([2.55, 1.5, 0.5]))
        sim.range_cm = rng.choice([None, 0, 2, 3, 50, 149, 150, 255, 400])
        via_build = sim.telemetry.build(mav.MAVLINK_MSG_ID_DISTANCE_SENSOR)
        assert frame_v2(via_build, 0, 1, 1) == _distance_sensor_plain(sitl)
        assert frame_v2(sim.telemetry.distance_sensor(), 0, 1, 1) == _distance_sensor_plain(sitl)
