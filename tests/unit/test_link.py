"""The Link over real TCP sockets: identity, filtering, counters, signing, EOF, virtual."""

from __future__ import annotations

import hashlib
import random
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link import (
    Identity,
    LinkError,
    LinkLost,
    Signing,
    VirtualLink,
    load_signing_key,
    open_link,
    signing_key_from_text,
)
from tests.unit.test_mavwire import random_reads, random_stream

KEY = hashlib.sha256(b"test passphrase").digest()


def heartbeat(mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return mav.heartbeat_encode(10, 3, 1, 15, 4)


def recv_all(link, n: int, timeout_s: float = 5.0) -> list:
    out = []
    for _ in range(200):
        msg = link.recv(timeout_s / 50)
        if msg is not None:
            out.append(msg)
        if len(out) >= n:
            break
    return out


def send_heartbeat(link, peer) -> list:
    """Send one heartbeat on `link`; the heartbeats `peer` has accepted once it has one."""
    link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
    peer.wait_client()
    for _ in range(100):
        if peer.messages("HEARTBEAT"):
            break
        link.recv(0.02)
    return peer.messages("HEARTBEAT")


def test_accepts_only_the_autopilot_and_counts_the_rest(tcp_peer):
    peer = tcp_peer()
    other = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    gimbal = mavlink.MAVLink(None, srcSystem=1, srcComponent=154)
    with open_link(peer.url) as link:
        peer.send(heartbeat(other), other)
        peer.send(heartbeat(gimbal), gimbal)
        peer.send_bytes(b"\x00\x01junk\x02")
        peer.send(peer.mav.system_time_encode(0, 1234))
        peer.send(heartbeat(peer.mav))
        got = recv_all(link, 2)
        assert [m.get_type() for m in got] == ["SYSTEM_TIME", "HEARTBEAT"]
        assert got[0].time_boot_ms == 1234
        c = link.counters
        assert c.foreign_ignored == 2
        assert c.foreign_heartbeats == {(7, 1): 10, (1, 154): 10}
        assert c.bad_frames >= 1
        assert c.received == 2


def test_crc_error_is_a_bad_frame_not_a_message(tcp_peer):
    peer = tcp_peer()
    with open_link(peer.url) as link:
        frame = bytearray(peer.mav.system_time_encode(0, 1).pack(peer.mav))
        frame[-1] ^= 0xFF
        peer.send_bytes(bytes(frame))
        peer.send(heartbeat(peer.mav))
        got = recv_all(link, 1)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert link.counters.bad_frames == 1


def test_sends_with_the_companion_identity(tcp_peer):
    peer = tcp_peer()
    with open_link(peer.url, Identity(sysid=3, compid=191, target_sysid=3)) as link:
        (hb,) = send_heartbeat(link, peer)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (3, 191)
        assert (hb.type, hb.autopilot) == (18, 8)
        assert link.counters.sent == 1


def test_records_both_directions_in_order(tcp_peer):
    class Sink:
        def __init__(self):
            self.packets: list[bytes] = []

        def write_packet(self, data: bytes) -> None:
            self.packets.append(data)

    sink = Sink()
    peer = tcp_peer()
    with open_link(peer.url, recorder=sink) as link:
        out = link.mav.heartbeat_encode(18, 8, 0, 0, 4)
        link.send(out)
        peer.send(peer.mav.system_time_encode(5, 6))
        (msg,) = recv_all(link, 1)
    parser = mavlink.MAVLink(None)
    types = [parser.decode(bytearray(p)).get_type() for p in sink.packets]
    assert types == ["HEARTBEAT", "SYSTEM_TIME"]
    assert sink.packets[1] == bytes(msg.get_msgbuf())


def test_peer_closing_raises_link_lost(tcp_peer):
    peer = tcp_peer()
    with open_link(peer.url) as link:
        peer.wait_client()
        peer.drop_client()
        with pytest.raises(LinkLost, match="closed") as lost:
            for _ in range(100):
                link.recv(0.05)
    assert lost.value.sending is None  # found by a receive: nothing was being sent


def test_unreachable_and_malformed_urls_say_what_was_expected(refused_url):
    with pytest.raises(LinkError, match="expected tcp:HOST:PORT"):
        open_link("tcp:nohostport")
    with pytest.raises(LinkError, match="expected tcp:HOST:PORT, udpin"):
        open_link("bogus://x")
    with pytest.raises(LinkError, match="integer baud"):
        open_link("/dev/ttyNOPE,fast")
    with pytest.raises(LinkError, match="cannot connect"):
        open_link(refused_url, connect_timeout_s=2.0)


def test_signing_outgoing_verifies_at_a_peer_with_the_key(tcp_peer):
    peer = tcp_peer()
    peer.parser.signing.secret_key = KEY
    peer.parser.signing.allow_unsigned_callback = lambda mav, msgid: False
    with open_link(peer.url, signing=Signing(KEY)) as link:
        assert send_heartbeat(link, peer), "signed heartbeat was not accepted by the peer"
    assert peer.parser.signing.goodsig_count == 1


def _signed_mav(key: bytes, timestamp: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = timestamp
    return mav


def test_reject_unsigned_and_wrongly_signed(tcp_peer):
    peer = tcp_peer()
    now = int((time.time() - 1420070400) * 100_000)  # signing clock: 10 us since 2015
    wrong = _signed_mav(hashlib.sha256(b"another").digest(), now)
    good = _signed_mav(KEY, now + 100)  # later: timestamps may only grow per stream
    with open_link(peer.url, signing=Signing(KEY, reject_unsigned=True)) as link:
        peer.send(peer.mav.system_time_encode(0, 1))  # unsigned
        peer.send(wrong.system_time_encode(0, 2), wrong)  # wrong key
        peer.send(good.system_time_encode(0, 3), good)
        got = recv_all(link, 1)
        assert [m.time_boot_ms for m in got] == [3]
        assert link.counters.unsigned_rejected == 1
        assert link.counters.bad_signature_rejected == 1


def test_unsigned_accepted_when_not_required(tcp_peer):
    peer = tcp_peer()
    with open_link(peer.url, signing=Signing(KEY, reject_unsigned=False)) as link:
        peer.send(peer.mav.system_time_encode(0, 9))
        (msg,) = recv_all(link, 1)
        assert msg.time_boot_ms == 9


def test_signing_key_sources(tmp_path, monkeypatch):
    raw = "ab" * 32
    assert signing_key_from_text(raw) == bytes.fromhex(raw)
    assert signing_key_from_text("  secret\n") == hashlib.sha256(b"secret").digest()
    key_file = tmp_path / "key"
    key_file.write_text("secret\n")
    assert load_signing_key(str(key_file), None) == hashlib.sha256(b"secret").digest()
    monkeypatch.setenv("HUMAQ_KEY", raw)
    assert load_signing_key(None, "HUMAQ_KEY") == bytes.fromhex(raw)
    assert load_signing_key(None, None) is None
    with pytest.raises(LinkError, match="NOPE_UNSET is not set"):
        load_signing_key(None, "NOPE_UNSET")
    with pytest.raises(LinkError, match="cannot read"):
        load_signing_key(str(tmp_path / "missing"), None)
    with pytest.raises(LinkError, match="empty"):
        signing_key_from_text("  ")


class LoopTransport:
    """A ByteTransport whose wait() 'advances time' by releasing one queued chunk."""

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = chunks
        self.ready = b""
        self.written = b""
        self.waits = 0
        self.closed = False
        self.fail_writes = False  # a peer that reset the connection

    def write(self, data: bytes) -> None:
        if self.fail_writes:
            raise ConnectionResetError("connection reset by peer")
        self.written += data

    def read(self) -> bytes:
        data, self.ready = self.ready, b""
        return data

    def wait(self, timeout_s: float) -> None:
        self.waits += 1
        if self.chunks:
            self.ready += self.chunks.pop(0)

    def close(self) -> None:
        self.closed = True


def test_virtual_link_waits_on_the_transport():
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [bytes(ap.system_time_encode(0, t).pack(ap)) for t in (10, 20)]
    transport = LoopTransport([frames[0], b"", frames[1]])
    link = VirtualLink(transport)
    assert link.recv(0.02).time_boot_ms == 10
    assert link.recv(0.02) is None  # one tick without data
    assert link.recv(0.02).time_boot_ms == 20
    assert transport.waits == 3
    link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
    assert mavlink.MAVLink(None).parse_buffer(transport.written)[0].get_srcComponent() == 191
    link.close()
    assert transport.closed
    with pytest.raises(LinkLost) as lost:
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
    assert lost.value.sending == "HEARTBEAT"  # the send that found it gone (not in the tlog)


def test_a_send_on_a_dead_transport_names_its_message():
    """Replay must fail the same send (run.json's link_losses `on_send`): the loss says which."""
    transport = LoopTransport([])
    link = VirtualLink(transport)
    transport.fail_writes = True
    with pytest.raises(LinkLost) as lost:
        link.send(link.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert lost.value.sending == "COMMAND_LONG"


class _Sink:
    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write_packet(self, data: bytes) -> None:
        self.packets.append(bytes(data))


@pytest.mark.parametrize("seed", range(3))
def test_a_damaged_stream_is_sorted_as_pymavlink_parses_it(seed):
    """Random reads of the autopilot's, others', MAVLink1, signed, unknown-id, damaged frames
    and junk: the link hands on, records and counts what pymavlink's parser makes of them."""
    rng = random.Random(seed)
    sink = _Sink()
    link = VirtualLink(LoopTransport([]), recorder=sink)
    reference = mavlink.MAVLink(None)
    reference.robust_parsing = True
    want = []
    stream = random_stream(rng)
    for data in random_reads(rng, stream):
        link._feed(data)
        want += reference.parse_buffer(data) or []
    ours, counts = [], {"bad": 0, "unknown": 0, "foreign": 0}
    for m in want:
        if isinstance(m, mavlink.MAVLink_bad_data):
            counts["bad"] += 1
        elif isinstance(m, mavlink.MAVLink_unknown):
            counts["unknown"] += 1
        elif (m.get_srcSystem(), m.get_srcComponent()) != (1, 1):
            counts["foreign"] += 1
        else:
            ours.append(m)
    got = [link.recv(0.0) for _ in ours]
    assert [bytes(m.get_msgbuf()) for m in got] == [bytes(m.get_msgbuf()) for m in ours]
    assert [m.to_dict() for m in got] == [m.to_dict() for m in ours]
    assert sink.packets == [bytes(m.get_msgbuf()) for m in ours]
    c = link.counters
    assert (c.bad_frames, c.unknown_ignored, c.foreign_ignored) == tuple(counts.values())
    assert min(counts.values()) > 0
    assert c.received == len(ours) and sum(c.by_type.values()) == len(ours)
    assert c.bytes_received == len(stream)
