"""A fast, damage-tolerant reader of MAVLink telemetry logs (tlogs).

A tlog is a sequence of records: an 8-byte big-endian microsecond timestamp followed by one raw
MAVLink v1 or v2 packet. The companion, MAVProxy and pymavlink's `logfile=` all write this shape
(MAVProxy and pymavlink keep the low two timestamp bits for a link number; pymavlink's own logs
hold received messages only).

Why not `mavutil.mavlink_connection(tlog).recv_msg()`: it feeds the parser a few bytes at a
time and runs the connection's per-message bookkeeping, which is most of its cost. Here the file
is mapped once, each frame is located from its length byte, its CRC checked with pymavlink's
x25crc (fastcrc) and its payload turned into pymavlink's message object by `mavwire.decode`
(equal to `MAVLink.decode()`, which decodes the rest). Frames whose ids the consumer filters out
are CRC-checked but never decoded.

Damage (a field log cut off by a power loss, a flipped byte on a flaky SD card) does not stop
the read: the reader skips forward to the next offset where a plausible timestamp, a MAVLink
magic byte and a valid CRC line up, and reports every skipped region (offset and length).
"""

from __future__ import annotations

import mmap
import re
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavwire
from mission.replay.settings import ReaderSettings, load_settings

TIMESTAMP_LEN = 8
_TIMESTAMP = struct.Struct(">Q")
# A record's timestamp and its MAVLink2 header up to the sender's ids, read in one call:
# timestamp, magic, payload length, incompat flags, compat flags, sequence, sysid, compid.
_RECORD_V2 = struct.Struct(">QBBBBBBB")
_MAGIC_V1 = mavlink.PROTOCOL_MARKER_V1
_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
# Bytes around the payload: magic..msgid header plus the 2-byte CRC.
_OVERHEAD_V1 = mavlink.HEADER_LEN_V1 + 2
_OVERHEAD_V2 = mavlink.HEADER_LEN_V2 + 2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
# msg id -> its CRC_EXTRA seed byte, appended to the checked bytes as MAVLink prescribes
_CRC_EXTRA = {i: bytes((t.crc_extra,)) for i, t in mavlink.mavlink_map.items()}
_MAGIC = re.compile(b"[%c%c]" % (_MAGIC_V1, _MAGIC_V2))  # either frame start byte


class TlogError(ValueError):
    """The file cannot be read as a tlog at all (missing, unreadable, or no frame in it)."""


class TlogRecord(NamedTuple):
    """One message of the log, in file order."""

    timestamp_us: int  # the tlog timestamp (writer's wall clock, microseconds)
    message: mavlink.MAVLink_message
    source: tuple[int, int]  # (sysid, compid) of the sender, from the MAVLink header
    offset: int  # byte offset of the record (its timestamp) in the file


# TlogRecord((ts, msg, source, offset)) without the Python-level __new__ of a NamedTuple:
# the reader makes one per message
_new_record = partial(tuple.__new__, TlogRecord)


@dataclass(frozen=True)
class Damage:
    """A region of the file that held no readable frame and was skipped."""

    offset: int
    length: int
    reason: str


@dataclass
class ReadStats:
    """What the reader saw; complete once iteration has finished."""

    messages: int = 0  # frames returned (decoded)
    filtered: int = 0  # valid frames skipped by the consumer's id filter
    unknown: int = 0  # frames with an id the ardupilotmega dialect does not define
    bytes_read: int = 0
    damage: list[Damage] = field(default_factory=list)

    @property
    def skipped_bytes(self) -> int:
        return sum(d.length for d in self.damage)

    @property
    def truncated(self) -> bool:
        """The log ends inside a frame (the writer stopped mid-record)."""
        return bool(self.damage) and self.damage[-1].reason == "truncated"


class TlogReader:
    """Iterate over the records of one tlog; `stats` fills in as the iteration goes.

    `msg_ids`: decode only these message ids (others are validated and counted, not decoded).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        msg_ids: Collection[int] | None = None,
        settings: ReaderSettings | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise TlogError(f"{self.path}: no such tlog file")
        self.settings = settings or load_settings().reader
        self.msg_ids = frozenset(msg_ids) if msg_ids is not None else None
        self.stats = ReadStats()
        self._window_us = int(self.settings.resync_window_s * 1e6)
        self._decoder = mavlink.MAVLink(None)  # what mavwire.decode leaves to pymavlink

    def check_found_frames(self) -> None:
        """After reading: TlogError if the file held bytes but not one valid frame."""
        stats = self.stats
        if stats.messages == 0 and stats.filtered == 0 and stats.bytes_read > 0:
            raise TlogError(
                f"{self.path}: not a tlog (expected 8-byte big-endian timestamps each followed "
                f"by a MAVLink packet; found no valid frame in {stats.bytes_read} bytes)"
            )

    def __iter__(self) -> Iterator[TlogRecord]:
        self.stats = ReadStats()  # each pass over the file counts afresh
        with self.path.open("rb") as f:
            size = self.path.stat().st_size
            if size == 0:
                return
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                self.stats.bytes_read = size
                yield from self._records(data, size)

    def _frame_len(self, data: mmap.mmap, p: int, size: int) -> int:
        """Length of the MAVLink frame whose magic byte is at `p`; 0 if it is not a frame start.

        A header cut off by the end of the file gives the shortest frame length, which runs past
        the end: the caller sees a truncated record.
        """
        magic = data[p]
        if magic == _MAGIC_V2:
            if p + 3 > size:
                return _OVERHEAD_V2
            flags = data[p + 2]
            if flags & ~_SIGNED:
                return 0  # an incompat flag this MAVLink does not know: not a frame
            return data[p + 1] + _OVERHEAD_V2 + (_SIGNATURE_LEN if flags & _SIGNED else 0)
        if magic == _MAGIC_V1:
            return data[p + 1] + _OVERHEAD_V1 if p + 2 <= size else _OVERHEAD_V1
        return 0

    def _check(self, data: mmap.mmap, p: int, n: int) -> tuple[int, bool]:
        """(msg id, CRC ok) of the frame at `p`, `n` bytes; CRC unknown (False) for unknown ids."""
        msg_id = _msg_id(data, p)
        sig = _SIGNATURE_LEN if data[p] == _MAGIC_V2 and data[p + 2] & _SIGNED else 0
        extra = _CRC_EXTRA.get(msg_id)
        if extra is None:
            return msg_id, False
        crc_at = p + n - 2 - sig
        crc = mavlink.x25crc(data[p + 1 : crc_at] + extra).crc
        return msg_id, crc == (data[crc_at] | data[crc_at + 1] << 8)

    def _resync(self, data: mmap.mmap, start: int, size: int, last_ts: int | None) -> int:
        """The next offset >= start where a plausible timestamp, a magic and a valid CRC meet."""
        p = start
        while True:
            hit = _MAGIC.search(data, p + TIMESTAMP_LEN)
            if hit is None:
                return size
            m = hit.start()
            p = m - TIMESTAMP_LEN
            n = self._frame_len(data, m, size)
            if n and m + n <= size:
                (ts,) = _TIMESTAMP.unpack_from(data, p)
                if last_ts is None or abs(ts - last_ts) <= self._window_us:
                    _, ok = self._check(data, m, n)
                    if ok:
                        return p
            p += 1

    def _skip(self, data: mmap.mmap, p: int, size: int, last_ts: int | None, why: str) -> int:
        """Record the damaged region starting at `p` and return where reading resumes."""
        q = self._resync(data, p + 1, size, last_ts)
        self.stats.damage.append(Damage(p, q - p, why))
        return q

    def _records(self, data: mmap.mmap, size: int) -> Iterator[TlogRecord]:
        stats = self.stats
        wanted = self.msg_ids
        decode = self._decoder.decode
        decode_v2 = mavwire.decode
        unpack_record = _RECORD_V2.unpack_from
        record_len = _RECORD_V2.size
        unknown_type = mavlink.MAVLink_unknown
        frame_len = self._frame_len
        last_ts: int | None = None
        p = 0
        while p < size:
            m = p + TIMESTAMP_LEN
            source: tuple[int, int] | None = None
            if p + record_len <= size:
                ts, magic, length, incompat, _compat, _seq, sysid, compid = unpack_record(data, p)
                if magic == _MAGIC_V2 and incompat == 0:
                    n = length + _OVERHEAD_V2  # the common case: unsigned MAVLink2
                    source = (sysid, compid)
                else:
                    n = frame_len(data, m, size)
            elif m >= size:
                stats.damage.append(Damage(p, size - p, "truncated"))
                return
            else:  # too short for a whole record (the checks below say so)
                n = frame_len(data, m, size)
                (ts,) = _TIMESTAMP.unpack_from(data, p)
            if n == 0:
                p = self._skip(data, p, size, last_ts, "no MAVLink frame")
                continue
            if m + n > size:
                # the writer stopped inside this record, unless a bad length byte sent us past
                # frames that follow it
                q = self._resync(data, p + 1, size, last_ts)
                stats.damage.append(Damage(p, q - p, "truncated" if q == size else "bad length"))
                p = q
                continue
            if wanted is not None and _msg_id(data, m) not in wanted:
                # not decoded, but its CRC still decides whether the reader is in step
                _, ok = self._check(data, m, n)
                if ok:
                    stats.filtered += 1
                    last_ts = ts
                    p = m + n
                    continue
            frame = data[m : m + n]
            try:
                # a whole unsigned MAVLink2 frame (source known): the decoder's direct path
                msg = decode_v2(frame) if source is not None else None
                if msg is None:  # anything else: ids the dialect does not know, bad CRCs
                    msg = decode(bytearray(frame))
            except mavlink.MAVError:
                p = self._skip(data, p, size, last_ts, "bad CRC or payload")
                continue
            if isinstance(msg, unknown_type):
                # no CRC to check without the dialect: trust it only if a record follows it
                nxt = m + n
                if nxt < size and not (
                    nxt + TIMESTAMP_LEN < size and frame_len(data, nxt + TIMESTAMP_LEN, size)
                ):
                    p = self._skip(data, p, size, last_ts, "unknown frame, no record after it")
                    continue
                stats.unknown += 1
                source = _unknown_source(data, m)
                if wanted is not None and msg.get_msgId() not in wanted:
                    stats.filtered += 1
                    p = nxt
                    continue
            elif source is None:
                source = (msg._header.srcSystem, msg._header.srcComponent)
            msg._timestamp = ts * 1e-6
            last_ts = ts
            stats.messages += 1
            yield _new_record((ts, msg, source, p))
            p = m + n


def _msg_id(data: mmap.mmap, m: int) -> int:
    """The message id in the header of the frame starting at `m`."""
    if data[m] == _MAGIC_V2:
        return data[m + 7] | data[m + 8] << 8 | data[m + 9] << 16
    return data[m + 5]


def _unknown_source(data: mmap.mmap, m: int) -> tuple[int, int]:
    """(sysid, compid) from the header of a frame pymavlink could not decode."""
    if data[m] == _MAGIC_V2:
        return data[m + 5], data[m + 6]
    return data[m + 3], data[m + 4]


def read_tlog(
    path: str | Path,
    *,
    msg_ids: Collection[int] | None = None,
    settings: ReaderSettings | None = None,
) -> tuple[list[TlogRecord], ReadStats]:
    """All records of a tlog and the read statistics; TlogError if it holds no frame at all."""
    reader = TlogReader(path, msg_ids=msg_ids, settings=settings)
    records = list(reader)
    reader.check_found_frames()
    return records, reader.stats
