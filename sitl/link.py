"""One MAVLink link (a TCP client or an in-process endpoint): parser, streams, signing, faults.

ArduPilot keeps all of this per channel — its own sequence numbers, message intervals,
"has this link sent anything" flag — so a GCS and a companion on two links never disturb each
other's streams. The TCP server and the virtual endpoint only carry this object's bytes.
"""

from __future__ import annotations

import collections
import hashlib
import inspect
import operator
import random
import re
import struct
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.faults import FaultInjector
from sitl.streams import GROUP_BY_STREAM_ID, GROUPS, Stream

_FAST_CRC = getattr(mav, "mcrf4xx", None)  # fastcrc's C routine, when pymavlink found it
# len, incompat (0: unsigned), compat (0), seq, sysid, compid, msgid: after the marker
_HEADER = struct.Struct("<BxxBBB3s")
_CRC_FIELD = struct.Struct("<H")


_CRC_INIT = 0xFFFF
# pymavlink's generated MAVLink_*_message classes: untyped, so Any to the type checker
MessageClass: TypeAlias = Any


def _crc16(data: bytes) -> int:
    """MAVLink's X.25 CRC, as pymavlink computes it."""
    return _FAST_CRC(data, _CRC_INIT) if _FAST_CRC is not None else mav.x25crc(data).crc


def _trim(payload: bytes) -> bytes:
    """MAVLink2 payload truncation: trailing zeros dropped, at least one byte kept."""
    return payload.rstrip(b"\x00") or payload[:1]


def _ident(cls: MessageClass) -> tuple[bytes, bytes]:
    """A message type's id (3 bytes, little-endian) and CRC extra byte: fixed per type."""
    msgid = cls.id
    return bytes((msgid & 0xFF, msgid >> 8 & 0xFF, msgid >> 16)), bytes((cls.crc_extra,))


class _PayloadSpec:
    """How pymavlink's generated `pack()` lays one message type out, worked out once: its
    wire-order fields (char arrays packed from the raw bytes, other arrays flattened) read
    by one attrgetter, the message id bytes and the CRC extra byte."""

    __slots__ = ("arrays", "get", "ident", "pack")

    def __init__(self, cls: MessageClass) -> None:
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        names = []
        arrays = []
        for i, (name, length) in enumerate(
            zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)
        ):
            if types[name] == "char":
                names.append(f"_{name}_raw")
            else:
                names.append(name)
                if length:
                    arrays.append(i)
        # attrgetter of one name gives the value itself, not a 1-tuple
        get: Any = operator.attrgetter(*names)
        self.get = get if len(names) > 1 else (lambda m: (get(m),))
        self.arrays = frozenset(arrays)
        self.pack = cls.unpacker.pack
        self.ident = _ident(cls)


_PAYLOAD_SPECS: dict[MessageClass, _PayloadSpec] = {}


def _payload_spec(cls: MessageClass) -> _PayloadSpec:
    spec = _PAYLOAD_SPECS.get(cls)
    if spec is None:
        spec = _PAYLOAD_SPECS[cls] = _PayloadSpec(cls)
    return spec


def _flatten(values: Sequence[Any], arrays: frozenset[int]) -> list[Any]:
    """Wire values with the array fields (at positions `arrays`) spread out element-wise."""
    flat: list[Any] = []
    for i, v in enumerate(values):
        if i in arrays:
            flat.extend(v)
        else:
            flat.append(v)
    return flat


def payload_of(msg: mav.MAVLink_message | Outgoing) -> bytes:
    """The message's MAVLink2 payload (trailing zeros trimmed), computed once per message
    object, so one telemetry message built per tick is serialised once for all links."""
    if type(msg) is Outgoing:
        return msg.payload
    cached = msg.__dict__.get("_sitl_payload")
    if cached is None:
        spec = _PAYLOAD_SPECS.get(type(msg)) or _payload_spec(type(msg))
        values: Sequence[Any] = spec.get(msg)
        if spec.arrays:
            values = _flatten(values, spec.arrays)
        cached = _trim(spec.pack(*values))
        msg._sitl_payload = cached  # type: ignore[union-attr]
    return cached


class _Layout:
    """How pymavlink's generated `pack()` lays out the first `count` constructor arguments of
    one message type (all of them, or the base fields without the MAVLink2 extensions, which
    come last both as arguments and on the wire): the wire order, the non-char array fields
    to spread, and the struct of those wire fields."""

    __slots__ = ("arrays", "order", "pack")

    def __init__(self, cls: MessageClass, count: int) -> None:
        position = {name: i for i, name in enumerate(cls.fieldnames)}
        wire = cls.ordered_fieldnames[:count]
        order = [position[name] for name in wire]
        if sorted(order) != list(range(count)):
            raise TypeError(
                f"{cls.__name__}: its first {count} fields are not its first on the wire"
            )
        getter: Any = operator.itemgetter(*order)  # (one index: the item, see above)
        self.order = getter if len(order) > 1 else (lambda args: (getter(args),))
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        # spread from the last so the earlier wire positions stay where they are
        self.arrays = tuple(
            i for i in reversed(range(count)) if lengths[wire[i]] and types[wire[i]] != "char"
        )
        # one struct code (with its count) per wire field: "<IHHHBBBBff4fB" -> I, H, ... 4f, B
        codes = _FORMAT_CODE.findall(cls.unpacker.format[1:])
        self.pack = struct.Struct("<" + "".join(codes[:count])).pack

    def payload(self, args: tuple[Any, ...]) -> bytes:
        """The packed wire fields, untrimmed."""
        values: Any = self.order(args)
        if self.arrays:
            values = list(values)
            for i in self.arrays:
                values[i : i + 1] = values[i]  # an array field becomes its elements
        return self.pack(*values)


_FORMAT_CODE = re.compile(r"\d*[a-zA-Z?]")


class Packer:
    """One message type packed straight from its constructor arguments: the bytes of
    pymavlink's generated `pack()` without building the message object first (which costs
    more than the packing, for a message only ever serialised).

    Called without the MAVLink2 extension arguments, it packs the base fields alone when the
    extensions' defaults pack to zero bytes: those trailing zeros are what MAVLink2 trims
    from every payload, so the trimmed payload is the same."""

    __slots__ = (
        "_arrays",
        "_base",
        "_full",
        "_n",
        "_pack",
        "_wire_order",
        "cls",
        "defaults",
        "ident",
    )

    def __init__(self, cls: MessageClass) -> None:
        self.cls = cls
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        if [p.name for p in params] != list(cls.fieldnames):
            raise TypeError(f"{cls.__name__}: constructor arguments are not its fields")
        self._n = len(params)
        # trailing optional arguments (MAVLink2 extensions), filled in as the constructor does
        self.defaults = tuple(p.default for p in params if p.default is not inspect.Parameter.empty)
        self._full = full = _Layout(cls, self._n)
        # the full layout's parts as attributes: __call__ inlines its payload() (every message)
        self._wire_order, self._arrays, self._pack = full.order, full.arrays, full.pack
        self._base: _Layout | None = None
        if self.defaults:
            n_base = self._n - len(self.defaults)
            base = _Layout(cls, n_base)
            zeros = tuple(_zero(cls, name) for name in cls.fieldnames[:n_base])
            whole = full.payload(zeros + self.defaults)
            head = base.payload(zeros)
            if whole == head + bytes(len(whole) - len(head)):
                self._base = base  # the defaults are zeros on the wire, after the base fields
        self.ident = _ident(cls)

    def __call__(self, *args: Any) -> Outgoing:
        """The message with these constructor arguments, its payload packed now."""
        if len(args) == self._n:
            values = self._wire_order(args)
            if self._arrays:
                values = list(values)
                for i in self._arrays:
                    values[i : i + 1] = values[i]  # an array field becomes its elements
            payload = self._pack(*values)
        else:
            args, payload = self._short(args)
        # Outgoing(...) without its Python-level __new__ (a tuple built in C); _trim, inline
        return _new_tuple(Outgoing, (self, args, payload.rstrip(b"\x00") or payload[:1]))

    def _short(self, args: tuple[Any, ...]) -> tuple[tuple[Any, ...], bytes]:
        """Arguments without some trailing extensions: (the arguments, the untrimmed payload)."""
        missing = self._n - len(args)
        if not 0 < missing <= len(self.defaults):
            raise TypeError(f"{self.cls.__name__}: {len(args)} arguments for {self._n}")
        if missing == len(self.defaults) and self._base is not None:
            return args, self._base.payload(args)  # the constructor fills in the same defaults
        args += self.defaults[-missing:]
        return args, self._full.payload(args)


def _zero(cls: MessageClass, field: str) -> Any:
    """A field's all-zero value: NUL text, a list of zeros for an array, else 0."""
    kind = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))[field]
    length = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))[field]
    if kind == "char":
        return bytes(1)
    return [0] * length if length else 0


_new_tuple = tuple.__new__


class Outgoing(NamedTuple):
    """A message built by a `Packer`: its MAVLink2 payload, plus its arguments for the rare
    link that needs pymavlink's own packing (signing). A tuple, so that making one (one per
    message sent) runs no Python code."""

    packer: Packer
    args: tuple[Any, ...]
    payload: bytes

    def message(self) -> mav.MAVLink_message:
        """The pymavlink message object with the same fields."""
        return self.packer.cls(*self.args)

    def pack(self, m: mav.MAVLink) -> bytes:
        """pymavlink's packing (sequence, signing) of the same message."""
        return self.message().pack(m)

    def get_type(self) -> str:
        return self.packer.cls.msgname


# incoming unsigned MAVLink2 frames: marker, len, incompat, compat, seq, sysid, compid, msgid
_RX_HEADER = struct.Struct("<xBBBBBBHB")  # pymavlink's mav20_unpacker, the marker skipped
_V2_MARKER = mav.PROTOCOL_MARKER_V2
_V2_OVERHEAD = mav.HEADER_LEN_V2 + 2  # header (marker included) and CRC around the payload
_V2_HEADER_LEN = mav.HEADER_LEN_V2
_MSGID_HIGH_SHIFT = 16
_CRC_LEN = 2
_PAYLOAD_COPY_START = 6  # decode() keeps msgbuf[6:-2] as _payload (sic), so do we


class _DecodePlan:
    """How pymavlink's `MAVLink.decode` turns one message type's wire tuple into its
    constructor arguments, worked out once: the same index arithmetic over `orders` and
    `lengths`, with char fields (unpacked as one bytes item) kept whole and NUL-stripped."""

    __slots__ = ("cls", "extra", "pick", "size", "texts", "unpack")

    def __init__(self, cls: MessageClass) -> None:
        self.cls = cls
        self.extra = bytes((cls.crc_extra,))
        self.size = cls.unpacker.size
        self.unpack = cls.unpacker.unpack
        lengths = cls.lengths
        sample = self.unpack(bytes(self.size))  # the item kinds are fixed by the format
        picks: list[int | slice] = []
        texts = []
        for i, order in enumerate(cls.orders):
            count = lengths[order]
            tip = sum(lengths[:order])
            if type(sample[tip]) is bytes:
                texts.append(i)
            picks.append(
                tip if count == 1 or type(sample[tip]) is bytes else slice(tip, tip + count)
            )
        self.texts = tuple(texts)
        self.pick = _picker(picks)

    def message(self, t: tuple[Any, ...]) -> mav.MAVLink_message:
        """The message object decode() builds from the unpacked payload `t`."""
        args = self.pick(t)
        if self.texts:
            args = list(args)
            for i in self.texts:
                args[i] = args[i].rstrip(b"\x00")
        return self.cls(*args)


def _picker(picks: Sequence[int | slice]) -> Any:
    """Constructor arguments from the wire tuple: one C call for the scalars (an array
    field's first element stands in for it), then each array field as its list."""
    tips = [p if isinstance(p, int) else p.start for p in picks]
    get: Any = operator.itemgetter(*tips) if len(tips) > 1 else (lambda t: (t[tips[0]],))
    arrays = [(i, p) for i, p in enumerate(picks) if type(p) is slice]
    if not arrays:
        return get

    def pick(t: tuple[Any, ...]) -> list[Any]:
        args = list(get(t))
        for i, span in arrays:
            args[i] = list(t[span])
        return args

    return pick


_DECODE_PLANS: dict[int, _DecodePlan] = {}


def _decode_plan(msgid: int) -> _DecodePlan | None:
    """The plan of a message id pymavlink knows (None: decode() makes MAVLink_unknown)."""
    plan = _DECODE_PLANS.get(msgid)
    if plan is None:
        cls = mav.mavlink_map.get(msgid)
        if cls is None:
            return None
        plan = _DECODE_PLANS[msgid] = _DecodePlan(cls)
    return plan


def decode_unsigned_v2(data: bytes, start: int) -> mav.MAVLink_message | None:
    """The complete unsigned MAVLink2 frame at data[start:] decoded exactly as pymavlink's
    parser and `MAVLink.decode` (on a link without signing) would; None for anything else
    (another marker, signed or unknown incompat flags, a partial frame, an id pymavlink does
    not know, a bad CRC), which the caller leaves to pymavlink."""
    n = len(data)
    if (
        n - start < _V2_OVERHEAD
        or data[start] != _V2_MARKER
        or data[start + 2]
        or _FAST_CRC is None
    ):
        return None
    end = start + _V2_OVERHEAD + data[start + 1]
    if end > n:
        return None
    mlen, incompat, compat, seq, sysid, compid, low, high = _RX_HEADER.unpack_from(data, start)
    msgid = low | high << _MSGID_HIGH_SHIFT
    plan = _DECODE_PLANS.get(msgid) or _decode_plan(msgid)
    if plan is None:
        return None
    crc = data[end - 2] | data[end - 1] << 8
    if _FAST_CRC(data[start + 1 : end - _CRC_LEN] + plan.extra, _CRC_INIT) != crc:
        return None
    frame = bytearray(data[start:end])
    payload = frame[_V2_HEADER_LEN:-_CRC_LEN]
    size = plan.size
    if len(payload) < size:  # decode() zero-pads a trimmed payload...
        payload = payload.ljust(size, b"\x00")
    elif len(payload) > size:  # ...and cuts a long one
        payload = payload[:size]
    try:
        msg = plan.message(plan.unpack(payload))
    except Exception:  # decode() turns this into MAVLink_bad_data: let it
        return None
    msg._signed = False
    msg._msgbuf = frame
    msg._payload = frame[_PAYLOAD_COPY_START:-_CRC_LEN]
    msg._crc = crc
    msg._header = mav.MAVLink_header(msgid, incompat, compat, mlen, seq, sysid, compid)
    return msg


def frame_v2(msg: mav.MAVLink_message | Outgoing, seq: int, sysid: int, compid: int) -> bytes:
    """An unsigned MAVLink2 frame, byte-identical to pymavlink's `msg.pack(mav)`."""
    if type(msg) is Outgoing:
        payload = msg.payload
        ident, extra = msg.packer.ident
    else:
        payload = payload_of(msg)
        # by class, not msg.id: some messages have a field called "id"
        ident, extra = (_PAYLOAD_SPECS.get(type(msg)) or _payload_spec(type(msg))).ident
    covered = _HEADER.pack(len(payload), seq, sysid, compid, ident) + payload
    data = covered + extra
    # the C CRC called directly when present: a wrapper call costs as much as the CRC
    crc = _FAST_CRC(data, _CRC_INIT) if _FAST_CRC is not None else _crc16(data)
    return b"\xfd" + covered + _CRC_FIELD.pack(crc)  # struct: cheaper than int.to_bytes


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
            if t < soonest:  # min(soonest, t) without the call: ~14 streams per due tick
                soonest = t
        self.next_stream_due = soonest
        return due

    # --- bytes in ----------------------------------------------------------------------------

    def feed(self, data: bytes, now: float) -> list[mav.MAVLink_message]:
        """Parse client bytes; returns the messages to handle now (faults may hold some back).

        Whole unsigned MAVLink2 frames are cut and decoded here (`decode_unsigned_v2`), with
        the parser's counters kept as pymavlink keeps them; from the first byte that is not
        such a frame on (or with bytes already buffered, or signing on) pymavlink parses."""
        if self.closed:
            return []
        out: list[mav.MAVLink_message] = []
        m = self.mav
        start = 0
        if not m.buf_len() and m.signing.secret_key is None and m.callback is None:
            n = len(data)
            while start < n:
                msg = decode_unsigned_v2(data, start)
                if msg is None:
                    break
                start += len(msg._msgbuf)
                m.total_packets_received += 1
                self._accept(msg, now, out)
            if start:
                m.total_bytes_received += start
                m.expected_length = _V2_OVERHEAD  # where pymavlink leaves it after a frame
                m.have_prefix_error = False
                if start == n:
                    return out
                data = data[start:]
        parse = m.parse_char
        msg = parse(data)
        while msg is not None:
            if isinstance(msg, mav.MAVLink_bad_data):
                self.bad_packets += 1
            else:
                self._accept(msg, now, out)
            # more only from bytes still buffered: with robust parsing, parse_char(b"") on an
            # empty buffer changes nothing and returns None (and costs a tenth of a decode)
            msg = parse(b"") if m.buf_len() else None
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

    def send(self, msg: mav.MAVLink_message | Outgoing, now: float) -> None:
        """Encode with this link's sequence/signing and queue (through the fault injector).

        An Outgoing on an unsigned link without faults (every message of a plain campaign
        run) is queued here at once, without the fault injector's and signing's steps."""
        if self.closed:
            return
        m = self.mav
        if type(msg) is not Outgoing or m.signing.sign_outgoing or self.faults.active:
            self._send_any(msg, now)
            return
        seq = m.seq
        packet = frame_v2(msg, seq, m.srcSystem, m.srcComponent)
        m.seq = (seq + 1) & 0xFF
        out = self._out
        if len(out) + len(packet) > self.tx_limit:
            self.tx_overflow += 1
            return
        out += packet

    def _send_any(self, msg: mav.MAVLink_message | Outgoing, now: float) -> None:
        """send() for any message on any link: pymavlink signs, the fault injector decides."""
        m = self.mav
        if m.signing.sign_outgoing:
            packet = msg.pack(m)  # pymavlink signs (timestamp, link id, SHA-256)
        else:
            packet = frame_v2(msg, m.seq, m.srcSystem, m.srcComponent)
        m.seq = (m.seq + 1) & 0xFF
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
        if "check_signature" not in self.mav.__dict__:
            self.mav.check_signature = _hash_first(self.mav)  # type: ignore[method-assign]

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


def _hash_first(m: mav.MAVLink) -> object:
    """pymavlink's check_signature, with the signature compared before the timestamp is kept.

    pymavlink stores a packet's timestamp for its stream before comparing the hash, so one
    forged packet (no key needed) with a far-future timestamp would make every later genuine
    packet of that stream "old". ArduPilot's mavlink_signature_check compares the hash first.
    """
    check = m.check_signature

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        key = m.signing.secret_key
        if key is None or hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6] != msgbuf[-6:]:
            return False
        return check(msgbuf, src_system, src_component)

    return check_signature


def make_link_rng(seed: int, index: int) -> random.Random:
    """A link's own fault generator: independent of world noise and of the other links."""
    return random.Random(f"link-faults:{seed}:{index}")
