"""The tlog reader on real files: companion-style, MAVProxy-style, pymavlink-written, damaged."""

from __future__ import annotations

import os
import socket
import struct
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.replay.tlog import TIMESTAMP_LEN, TlogError, TlogReader, read_tlog

T0_US = 1_765_000_000_000_000  # a wall-clock microsecond timestamp like the companion writes


def _vehicle_and_companion() -> tuple[mavlink.MAVLink, mavlink.MAVLink]:
    return (
        mavlink.MAVLink(None, srcSystem=1, srcComponent=1),
        mavlink.MAVLink(None, srcSystem=1, srcComponent=191),
    )


def _traffic(n: int) -> list[bytes]:
    """Packets like a companion run: telemetry from 1/1 and commands from 1/191, MAVLink2."""
    vehicle, companion = _vehicle_and_companion()
    out: list[bytes] = []
    for i in range(n):
        k = i % 6
        if k == 0:
            msg = mavlink.MAVLink_heartbeat_message(10, 3, 129, 15, 4, 3)
            out.append(msg.pack(vehicle))
        elif k == 1:
            msg = mavlink.MAVLink_named_value_float_message(i * 50, b"LIGHT", 100.0 + i)
            out.append(msg.pack(vehicle))
        elif k == 2:
            msg = mavlink.MAVLink_distance_sensor_message(i * 50, 3, 255, 40 + i % 200, 1, 0, 0, 0)
            out.append(msg.pack(vehicle))
        elif k == 3:
            msg = mavlink.MAVLink_global_position_int_message(
                i * 50, -353632610 + i, 1491652300, 584000, 100, 10, 20, 0, 9000
            )
            out.append(msg.pack(vehicle))
        elif k == 4:
            msg = mavlink.MAVLink_command_long_message(
                1, 1, 183, 0, 9, 1000 + 125 * (i % 8), 0, 0, 0, 0, 0
            )
            out.append(msg.pack(companion))
        else:
            msg = mavlink.MAVLink_set_attitude_target_message(
                i * 50, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.25
            )
            out.append(msg.pack(companion))
    return out


def _write_tlog(path: Path, packets: list[bytes], low_bits: list[int] | None = None) -> list[int]:
    """Write packets as tlog records; returns each record's offset."""
    offsets, chunks, pos = [], [], 0
    for i, pkt in enumerate(packets):
        ts = T0_US + i * 20_000
        if low_bits is not None:
            ts = (ts & ~3) | low_bits[i]
        chunks.append(struct.pack(">Q", ts) + pkt)
        offsets.append(pos)
        pos += TIMESTAMP_LEN + len(pkt)
    path.write_bytes(b"".join(chunks))
    return offsets


def test_reads_every_record_in_order_with_source_and_timestamp(tmp_path):
    packets = _traffic(120)
    offsets = _write_tlog(tmp_path / "run.tlog", packets)
    records, stats = read_tlog(tmp_path / "run.tlog")
    assert [bytes(r.message.get_msgbuf()) for r in records] == packets
    assert [r.offset for r in records] == offsets
    assert [r.timestamp_us for r in records] == [T0_US + i * 20_000 for i in range(120)]
    assert {r.source for r in records} == {(1, 1), (1, 191)}
    assert records[4].message.get_type() == "COMMAND_LONG" and records[4].source == (1, 191)
    assert stats.messages == 120 and stats.skipped_bytes == 0 and not stats.truncated


def test_agrees_with_pymavlink_mavutil_on_the_same_file(tmp_path):
    from pymavlink import mavutil

    path = tmp_path / "run.tlog"
    _write_tlog(path, _traffic(60))
    os.environ.setdefault("MAVLINK20", "1")
    conn = mavutil.mavlink_connection(str(path))
    try:
        theirs = []
        while (m := conn.recv_msg()) is not None:
            theirs.append((round(m._timestamp, 6), m.get_type(), m.to_dict()))
    finally:
        conn.close()
    mine = [
        (round(r.message._timestamp, 6), r.message.get_type(), r.message.to_dict())
        for r in TlogReader(path)
    ]
    assert mine == theirs


def test_id_filter_skips_decoding_but_keeps_order(tmp_path):
    path = tmp_path / "run.tlog"
    _write_tlog(path, _traffic(60))
    reader = TlogReader(path, msg_ids={mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR})
    records = list(reader)
    assert [r.message.get_type() for r in records] == ["DISTANCE_SENSOR"] * 10
    assert reader.stats.messages == 10 and reader.stats.filtered == 50


def test_mavproxy_style_log_mixed_versions_link_bits_and_gcs(tmp_path):
    """MAVProxy logs both directions, MAVLink1 and 2 mixed, link number in the low 2 bits."""
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    packets, links = [], []
    for i in range(40):
        if i % 3 == 2:
            msg = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
            packets.append(msg.pack(gcs, force_mavlink1=(i % 2 == 0)))
            links.append(3)
        else:
            msg = mavlink.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
            packets.append(msg.pack(vehicle, force_mavlink1=(i % 2 == 0)))
            links.append(0)
    _write_tlog(tmp_path / "mav.tlog", packets, low_bits=links)
    records, stats = read_tlog(tmp_path / "mav.tlog")
    assert stats.messages == 40 and stats.skipped_bytes == 0
    assert [r.timestamp_us & 3 for r in records] == links
    assert [bytes(r.message.get_msgbuf())[0] for r in records] == [p[0] for p in packets]
    assert {r.source for r in records} == {(1, 1), (255, 190)}


def test_signed_and_unknown_frames(tmp_path):
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    vehicle.signing.secret_key = bytes(range(32))
    vehicle.signing.sign_outgoing = True
    vehicle.signing.link_id = 2
    signed = mavlink.MAVLink_system_time_message(123, 456).pack(vehicle)
    assert signed[2] & mavlink.MAVLINK_IFLAG_SIGNED
    # a MAVLink2 frame with an id the dialect does not define (a vendor message)
    payload = b"\x01\x02\x03"
    unknown = (
        bytes([0xFD, len(payload), 0, 0, 9, 1, 1])
        + (60123).to_bytes(3, "little")
        + payload
        + b"\xab\xcd"
    )
    plain = mavlink.MAVLink_system_time_message(789, 1000).pack(mavlink.MAVLink(None, 1, 1))
    _write_tlog(tmp_path / "x.tlog", [signed, unknown, plain])
    reader = TlogReader(tmp_path / "x.tlog")
    records = list(reader)
    assert [r.message.get_type() for r in records] == [
        "SYSTEM_TIME",
        "UNKNOWN_60123",
        "SYSTEM_TIME",
    ]
    assert records[1].source == (1, 1)
    assert reader.stats.unknown == 1 and reader.stats.skipped_bytes == 0


@pytest.fixture
def mavlink_tcp_source():
    """A real TCP server on 127.0.0.1 that streams vehicle telemetry to one client, then closes."""
    srv = socket.create_server(("127.0.0.1", 0))
    packets = [p for p in _traffic(90) if p[5:7] == b"\x01\x01"]  # vehicle traffic only
    stop = threading.Event()

    def serve() -> None:
        srv.settimeout(10)
        try:
            conn, _ = srv.accept()
        except OSError:
            return
        with conn:
            conn.sendall(b"".join(packets))
            stop.wait(10)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield srv.getsockname()[1], packets
    finally:
        stop.set()
        srv.close()
        thread.join(timeout=10)


def test_pymavlink_received_only_log(tmp_path, mavlink_tcp_source):
    """A log written by pymavlink's own `setup_logfile` on a live TCP link (received only)."""
    from pymavlink import mavutil

    port, packets = mavlink_tcp_source
    log = tmp_path / "received.tlog"
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", dialect="ardupilotmega")
    try:
        conn.setup_logfile(str(log))
        got = 0
        while got < len(packets):
            if conn.recv_match(blocking=True, timeout=10) is None:
                break
            got += 1
    finally:
        conn.logfile.close()
        conn.close()
    records, stats = read_tlog(log)
    assert got == len(packets)
    assert [bytes(r.message.get_msgbuf()) for r in records] == packets
    assert all(r.timestamp_us & 3 == 0 for r in records)  # pymavlink masks the link bits
    assert stats.skipped_bytes == 0


@pytest.mark.parametrize("cut", [1, 5, 8, 9, 11, 20])
def test_truncated_log_reads_up_to_the_cut(tmp_path, cut):
    packets = _traffic(30)
    offsets = _write_tlog(tmp_path / "full.tlog", packets)
    data = (tmp_path / "full.tlog").read_bytes()
    end = offsets[-1] + cut  # the writer stopped `cut` bytes into the last record
    (tmp_path / "cut.tlog").write_bytes(data[:end])
    records, stats = read_tlog(tmp_path / "cut.tlog")
    assert len(records) == 29
    assert stats.truncated
    assert stats.damage[-1].offset == offsets[-1] and stats.skipped_bytes == cut


@pytest.mark.parametrize(
    ("where", "delta"),
    [
        ("magic", 0),  # the MAVLink start byte
        ("length", 1),  # the payload length byte
        ("seq", 4),  # a header byte covered by the CRC
        ("payload", 12),
        ("crc", -1),  # the last CRC byte
    ],
)
def test_corrupted_frame_is_skipped_and_reported(tmp_path, where, delta):
    packets = _traffic(30)
    offsets = _write_tlog(tmp_path / "run.tlog", packets)
    data = bytearray((tmp_path / "run.tlog").read_bytes())
    k = 13
    pos = offsets[k] + TIMESTAMP_LEN + (delta if delta >= 0 else len(packets[k]) + delta)
    data[pos] ^= 0x5A
    (tmp_path / "bad.tlog").write_bytes(bytes(data))
    records, stats = read_tlog(tmp_path / "bad.tlog")
    assert [bytes(r.message.get_msgbuf()) for r in records] == packets[:k] + packets[k + 1 :]
    assert len(stats.damage) == 1
    assert stats.damage[0].offset == offsets[k]
    assert stats.skipped_bytes == TIMESTAMP_LEN + len(packets[k])


def test_several_damaged_regions_and_garbage_between_records(tmp_path):
    packets = _traffic(40)
    offsets = _write_tlog(tmp_path / "run.tlog", packets)
    data = bytearray((tmp_path / "run.tlog").read_bytes())
    for k in (3, 17, 30):
        data[offsets[k] + TIMESTAMP_LEN + 3] ^= 0xFF
    junk = b"\x00\xfe\xfd garbage \xfd\x09" * 3
    at = offsets[25]
    data[at:at] = junk
    (tmp_path / "bad.tlog").write_bytes(bytes(data))
    records, stats = read_tlog(tmp_path / "bad.tlog")
    kept = [p for i, p in enumerate(packets) if i not in (3, 17, 30)]
    assert [bytes(r.message.get_msgbuf()) for r in records] == kept
    assert [d.offset for d in stats.damage] == [
        offsets[3],
        offsets[17],
        offsets[25],
        offsets[30] + len(junk),
    ]
    assert stats.damage[2].length == len(junk)


@settings(
    max_examples=60,
    derandomize=True,
    deadline=None,  # no timing: an example is slow only on a loaded machine
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(position=st.integers(min_value=0), flip=st.integers(min_value=1, max_value=255))
def test_any_single_byte_flip_loses_at_most_the_frame_it_hit(tmp_path, position, flip):
    packets = _traffic(24)
    offsets = _write_tlog(tmp_path / "run.tlog", packets)
    data = bytearray((tmp_path / "run.tlog").read_bytes())
    position %= len(data)
    data[position] ^= flip
    (tmp_path / "flip.tlog").write_bytes(bytes(data))
    records, stats = read_tlog(tmp_path / "flip.tlog")
    hit = max(i for i, off in enumerate(offsets) if off <= position)
    got = [bytes(r.message.get_msgbuf()) for r in records]
    assert got in (packets, packets[:hit] + packets[hit + 1 :])
    if got != packets:
        assert stats.damage[0].offset == offsets[hit]


def test_not_a_tlog_is_a_clear_error(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("these are not the telemetry records you are looking for\n" * 20)
    with pytest.raises(TlogError, match="not a tlog"):
        read_tlog(path)
    with pytest.raises(TlogError, match="no such tlog"):
        TlogReader(tmp_path / "missing.tlog")


def test_empty_file_has_no_records(tmp_path):
    (tmp_path / "empty.tlog").write_bytes(b"")
    records, stats = read_tlog(tmp_path / "empty.tlog")
    assert records == [] and stats.bytes_read == 0
