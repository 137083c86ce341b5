"""The telemetry-log (tlog) writer: both directions, in the order the companion saw them.

The format is the one MAVProxy and Mission Planner write and pymavlink reads: per packet an
8-byte big-endian wall-clock timestamp in microseconds, then the raw MAVLink frame. A reader
lives in mission/ (replay); pymavlink's mavlogdump.py and MAVExplorer open the files too.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path

_STAMP = struct.Struct(">Q")
_US_PER_S = 1_000_000


class TlogWriter:
    """Append packets to a tlog file; usable as a link's `recorder` (PacketSink)."""

    def __init__(
        self, path: str | Path, *, clock: Callable[[], float] = time.time, append: bool = False
    ) -> None:
        self.path = Path(path)
        self._clock = clock
        self._file = open(self.path, "ab" if append else "wb")  # noqa: SIM115
        self.packets = 0

    def write_packet(self, data: bytes) -> None:
        """Write one packet stamped with the wall clock now."""
        if self._file.closed:
            raise ValueError(f"tlog {self.path} is closed")
        self._file.write(_STAMP.pack(int(self._clock() * _US_PER_S)) + data)
        self.packets += 1

    def flush(self) -> None:
        """Push buffered packets to the OS (called at each update so a crash loses little)."""
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
