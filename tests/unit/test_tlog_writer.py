"""The tlog writer's files open in pymavlink's own tools (mavlogdump.py as a subprocess)."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.tlog import TlogWriter


def _write_sample(path: Path) -> list[bytes]:
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    comp = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    packets = [
        bytes(ap.heartbeat_encode(10, 3, 129, 15, 4).pack(ap)),
        bytes(comp.heartbeat_encode(18, 8, 0, 0, 4).pack(comp)),
        bytes(ap.named_value_float_encode(1500, b"LIGHT", 612.5).pack(ap)),
        bytes(ap.distance_sensor_encode(1520, 3, 255, 87, 1, 0, 0, 0).pack(ap)),
    ]
    clock = iter([100.0, 100.5, 101.0, 101.25])
    with TlogWriter(path, clock=lambda: next(clock)) as tlog:
        for p in packets:
            tlog.write_packet(p)
    return packets


def test_records_are_big_endian_microseconds_then_the_frame(tmp_path):
    path = tmp_path / "t.tlog"
    packets = _write_sample(path)
    data = path.read_bytes()
    (stamp,) = struct.unpack(">Q", data[:8])
    assert stamp == 100_000_000
    assert data[8 : 8 + len(packets[0])] == packets[0]
    assert len(data) == sum(8 + len(p) for p in packets)


def test_pymavlink_reads_it_back(tmp_path):
    path = tmp_path / "t.tlog"
    _write_sample(path)
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match()) is not None:
        got.append((m.get_type(), m.get_srcComponent(), round(m._timestamp, 2)))
    assert got == [
        ("HEARTBEAT", 1, 100.0),
        ("HEARTBEAT", 191, 100.5),
        ("NAMED_VALUE_FLOAT", 1, 101.0),
        ("DISTANCE_SENSOR", 1, 101.25),
    ]


def test_mavlogdump_opens_it(tmp_path):
    path = tmp_path / "t.tlog"
    _write_sample(path)
    tool = Path(mavutil.__file__).parent / "tools" / "mavlogdump.py"
    proc = subprocess.run(
        [sys.executable, str(tool), "--types", "NAMED_VALUE_FLOAT,DISTANCE_SENSOR", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert len(lines) == 2
    assert "NAMED_VALUE_FLOAT" in lines[0] and "LIGHT" in lines[0] and "612.5" in lines[0]
    assert "DISTANCE_SENSOR" in lines[1] and "current_distance : 87" in lines[1]
