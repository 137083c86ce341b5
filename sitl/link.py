"""One MAVLink link (a TCP client or an in-process endpoint): parser, streams, signing, faults.

ArduPilot keeps all of this per channel — its own sequence numbers, message intervals,
"has this link sent anything" flag — so a GCS and a companion on two links never disturb each
other's streams. The TCP server and the virtual endpoint only carry this object's bytes.
"""

from __future__ import annotations

import collections
import random
from collections.abc import Iterable, Sequence

from pymavlink.dialects.v20 import ardupilotmega as mav

from mavwire import Message, Outgoing, Parser, check_hash_first, encode
from sitl.faults import FaultInjector
from sitl.streams import GROUP_BY_STREAM_ID, GROUPS, Stream

_SEQ_MASK = 0xFF  # MAVLink's sequence number is one byte


class Link:
    """Per-link protocol state. Messages in via `feed`, packets out via `send` / `take`."""

    def __init__(
        self,
        index: int,
        sysid: int,
        compid: int,
        now: float,
        faults: FaultInjector,
        tx_limit: int,
        streams: Sequence[Stream] = (),
    ) -> None:
        """`streams`: what the link sends before any request (sitl.streams.default_streams)."""
        self.index = index
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self._parser = Parser(self.mav)
        self.opened_at = now
        self.active = False  # has sent a valid packet: gets NAMED_VALUE_FLOAT and STATUSTEXT
        self.closed = False
        self.faults = faults
        self.tx_limit = tx_limit
        self.tx_overflow = 0  # packets lost because the client did not read
        self.bad_packets = 0  # CRC errors, garbage, rejected signatures
        self.received = 0
        self._out = bytearray()
        self._out_delayed: collections.deque[tuple[float, bytes]] = collections.deque()
        self._in_delayed: collections.deque[tuple[float, mav.MAVLink_message]] = collections.deque()
        # message id -> [interval_s, next_due]; interval 0 = not streamed
        self.streams: dict[int, list[float]] = {}
        self.next_stream_due = now
        for stream in streams:
            self.streams[stream.msgid] = [stream.interval_s, now + stream.phase_s]
        self.param_queue: collections.deque[int] = collections.deque()
        self.requested: collections.deque[int] = collections.deque()  # REQUEST_MESSAGE ids

    # --- streams -----------------------------------------------------------------------------

    def set_interval(self, msgid: int, interval_s: float, now: float) -> None:
        """interval_s > 0 streams, 0 stops (both as SET_MESSAGE_INTERVAL leaves them)."""
        entry = self.streams.setdefault(msgid, [0.0, now])
        entry[0] = interval_s
        entry[1] = now + interval_s if interval_s > 0 else now
        self.next_stream_due = min(self.next_stream_due, entry[1])

    def set_group_rate(self, group: int, rate_hz: float, now: float) -> None:
        """REQUEST_DATA_STREAM: one rate for a whole ArduPilot stream group (or all)."""
        chosen = GROUP_BY_STREAM_ID.get(group)
        groups: Iterable[tuple[int, ...]] = (
            [g.messages for g in GROUPS]
            if group == mav.MAV_DATA_STREAM_ALL
            else [chosen.messages if chosen is not None else ()]
        )
        for msgs in groups:
            for msgid in msgs:
                self.set_interval(msgid, 1.0 / rate_hz if rate_hz > 0 else 0.0, now)

    def due_streams(self, now: float) -> list[int]:
        """Message ids due now; advances their schedules (no catch-up bursts after a stall)."""
        if now < self.next_stream_due:
            return []
        due = []
        soonest = float("inf")
        for msgid, entry in self.streams.items():
            interval, t = entry
            if interval <= 0.0:
                continue
            if now >= t - 1e-9:
                due.append(msgid)
                t += interval
                if t <= now:
                    t = now + interval
                entry[1] = t
            soonest = min(soonest, t)
        self.next_stream_due = soonest
        return due

    # --- bytes in ----------------------------------------------------------------------------

    def feed(self, data: bytes, now: float) -> list[mav.MAVLink_message]:
        """Parse client bytes; returns the messages to handle now (faults may hold some back)."""
        if self.closed:
            return []
        out: list[mav.MAVLink_message] = []
        for msg in self._parser.parse(data):
            if isinstance(msg, mav.MAVLink_bad_data):
                self.bad_packets += 1
            else:
                self._accept(msg, now, out)
        return out

    def _accept(self, msg: mav.MAVLink_message, now: float, out: list[mav.MAVLink_message]) -> None:
        """A valid client packet: counted, then handled now or held back by a fault."""
        self.received += 1
        when = self.faults.incoming(now) if self.faults.active else now
        if when is not None:
            self.active = True
            if when <= now:
                out.append(msg)
            else:
                self._in_delayed.append((when, msg))

    @property
    def holds_incoming(self) -> bool:
        """Client packets held back by an injected delay."""
        return bool(self._in_delayed)

    @property
    def holds_outgoing(self) -> bool:
        """Packets to the client held back by an injected delay."""
        return bool(self._out_delayed)

    def due_incoming(self, now: float) -> list[mav.MAVLink_message]:
        out = []
        while self._in_delayed and self._in_delayed[0][0] <= now:
            out.append(self._in_delayed.popleft()[1])
        return out

    # --- bytes out ---------------------------------------------------------------------------

    def send(self, msg: Message | Outgoing, now: float) -> None:
        """Encode with this link's sequence/signing and queue (through the fault injector)."""
        if self.closed:
            return
        m = self.mav
        if m.signing.sign_outgoing:
            packet = msg.pack(m)  # pymavlink signs (timestamp, link id, SHA-256)
        else:
            packet = encode(msg, m.seq, m.srcSystem, m.srcComponent)
        m.seq = (m.seq + 1) & _SEQ_MASK
        if self.faults.active:
            fate = self.faults.outgoing(packet, now)
            if fate is None:
                return
            when, packet = fate
            if when > now:
                self._out_delayed.append((when, packet))
                return
        self._append(packet)

    def _append(self, packet: bytes) -> None:
        if len(self._out) + len(packet) > self.tx_limit:
            self.tx_overflow += 1
            return
        self._out += packet

    def flush_delayed(self, now: float) -> None:
        while self._out_delayed and self._out_delayed[0][0] <= now:
            self._append(self._out_delayed.popleft()[1])

    def pending(self) -> int:
        return len(self._out)

    def take(self, limit: int | None = None) -> bytes:
        """Bytes ready for the client (at most `limit`), removed from the buffer."""
        if not self._out:
            return b""
        if limit is None or limit >= len(self._out):
            data = bytes(self._out)
            self._out.clear()
            return data
        data = bytes(self._out[:limit])
        del self._out[:limit]
        return data

    def unread(self, data: bytes) -> None:
        """Put back bytes a socket did not accept (they go out first next time)."""
        self._out[:0] = data

    # --- signing -----------------------------------------------------------------------------

    def enable_signing(
        self, key: bytes, timestamp: int, accept_unsigned: frozenset[int], trust_link: bool
    ) -> None:
        """Sign outgoing packets and reject unsigned ones, as ArduPilot's GCS_Signing does."""
        s = self.mav.signing
        s.secret_key = key
        s.timestamp = max(s.timestamp, timestamp)
        s.link_id = self.index & 0xFF
        s.sign_outgoing = True
        s.allow_unsigned_callback = (
            (lambda _m, _id: True) if trust_link else (lambda _m, msgid: msgid in accept_unsigned)
        )
        check_hash_first(self.mav)

    def disable_signing(self) -> None:
        s = self.mav.signing
        s.secret_key = None
        s.sign_outgoing = False
        s.allow_unsigned_callback = None

    @property
    def signing_rejected(self) -> int:
        """Packets refused for a missing or bad signature on this link."""
        return self.mav.signing.reject_count

    def close(self) -> None:
        """Stop the link: nothing more in or out."""
        self.closed = True
        self._out.clear()
        self._out_delayed.clear()
        self._in_delayed.clear()


def make_link_rng(seed: int, index: int) -> random.Random:
    """A link's own fault generator: independent of world noise and of the other links."""
    return random.Random(f"link-faults:{seed}:{index}")
