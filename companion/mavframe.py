"""A cached fast path for pymavlink's `MAVLink.decode()`: the link's receive path, and logs.

The companion's Link splits its received bytes into frames by magic and length and decodes
each whole unsigned frame here (CRC checked); anything else goes through pymavlink's parser.
mission/tlog_reader.py uses the same decoder for reading logs in bulk (mission may import
companion; companion never imports mission).

`decode()` re-derives, on every call, facts that never change for a message type: whether it
has array fields, where each field sits in the unpacked tuple, which fields are strings. Here
those are worked out once per type from pymavlink's own metadata (`unpacker`, `orders`,
`lengths`, `crc_extra`, `fieldnames`), and the instance gets the attributes pymavlink's
constructor gives it (copied from one real instance per type) plus the fields, so the result
is the object `decode()` returns: same class, fields, header, `_msgbuf`, `_payload`, `_crc`
(tests/unit/test_tlog_reader_decode.py checks every message type). Nothing about MAVLink
messages is defined here.

Signed frames and ids the dialect does not know go through `decode()` itself (signature
bookkeeping and `MAVLink_unknown` stay pymavlink's business).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_V1, _V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
# header layouts, as pymavlink's own mav10_unpacker / mav20_unpacker (ints, not a magic char)
_V1_HEADER = struct.Struct("<BBBBBB")
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_HEADER_V1, _HEADER_V2 = mavlink.HEADER_LEN_V1, mavlink.HEADER_LEN_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
# pymavlink's own handle on fastcrc's CRC-16/MCRF4XX (None without fastcrc: x25crc then)
_FASTCRC = getattr(mavlink, "mcrf4xx", None)
_CRC_INIT = 0xFFFF
# pymavlink keeps `_payload` as msgbuf[6:-2] for both versions; mirrored for identical objects
_PAYLOAD_FROM = mavlink.HEADER_LEN_V1


def _plain_attributes() -> frozenset[str]:
    """The attributes a generated constructor sets besides the fields (from HEARTBEAT's)."""
    hb = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    return frozenset(set(vars(hb)) - set(hb.fieldnames))


_PLAIN_ATTRIBUTES = _plain_attributes()


class _Plan:
    """How to turn one message type's unpacked payload tuple into constructor arguments."""

    __slots__ = (
        "base", "cls", "crc_extra", "direct", "fields", "names", "size", "strings", "unpack",
    )  # fmt: skip

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        sample = self.unpack(bytes(self.size))  # zeros: tells bytes (char[]) from numbers
        order, lengths = cls.orders, cls.lengths
        if sum(lengths) == len(lengths):
            picks = [(order[i], 1) for i in range(len(order))]
        else:
            picks = [(sum(lengths[: order[i]]), lengths[order[i]]) for i in range(len(order))]
        self.fields = _picker(picks, sample)
        args = self.fields(sample)
        self.strings = tuple(i for i, v in enumerate(args) if isinstance(v, bytes))
        # What pymavlink's constructor sets besides the fields (type name, field names,
        # instance field...), taken from one real instance so it follows pymavlink's version.
        # Constructors that transform a field (string fields kept as str plus a `_raw` copy)
        # are not copied: `base` is None and the constructor runs for each message.
        self.names = tuple(cls.fieldnames)
        made = vars(cls(*args))
        extra = set(made) - set(self.names)
        plain = extra == _PLAIN_ATTRIBUTES and all(
            type(made[n]) is type(a) and made[n] == a for n, a in zip(self.names, args, strict=True)
        )
        self.base = {k: made[k] for k in extra} if plain else None
        # no arrays, no strings: the unpacked tuple maps straight onto the field names
        self.direct: tuple[str, ...] | None = None
        if self.base is not None and not self.strings and sum(lengths) == len(lengths):
            wire = [""] * len(order)
            for i, name in enumerate(self.names):
                wire[order[i]] = name
            self.direct = tuple(wire)


def _picker(picks: list[tuple[int, int]], sample: tuple[Any, ...]) -> Callable[[tuple], list]:
    """A function from the unpacked tuple to the constructor's argument list."""
    if all(n == 1 or isinstance(sample[tip], bytes) for tip, n in picks):
        if len(picks) == 1:
            only = picks[0][0]
            return lambda t: [t[only]]
        get = operator.itemgetter(*(tip for tip, _ in picks))
        return lambda t: list(get(t))
    spans = [
        (tip, None if n == 1 or isinstance(sample[tip], bytes) else tip + n) for tip, n in picks
    ]
    return lambda t: [t[a] if b is None else list(t[a:b]) for a, b in spans]


class FastDecoder:
    """Decode whole frames (bytes from the magic to the CRC) like `MAVLink.decode()`."""

    def __init__(self) -> None:
        self._mav = mavlink.MAVLink(None)
        self._plans: dict[int, _Plan | None] = {}

    def _plan(self, msg_id: int) -> _Plan | None:
        try:
            return self._plans[msg_id]
        except KeyError:
            cls = mavlink.mavlink_map.get(msg_id)
            plan = self._plans[msg_id] = _Plan(cls) if cls is not None else None
            return plan

    def decode(self, frame: bytes) -> mavlink.MAVLink_message:
        """The message in `frame`; MAVError on a CRC or payload error (as pymavlink raises)."""
        if frame[0] == _V2:
            _magic, mlen, flags, compat, seq, src, comp, low, high = _V2_HEADER.unpack_from(frame)
            msg_id = low | high << 16
            header_len = _HEADER_V2
            signed = flags & _SIGNED
        else:
            _magic, mlen, seq, src, comp, msg_id = _V1_HEADER.unpack_from(frame)
            flags = compat = signed = 0
            header_len = _HEADER_V1
        plan = self._plans.get(msg_id) or self._plan(msg_id)
        if plan is None or signed:
            return self._mav.decode(bytearray(frame))
        if mlen != len(frame) - header_len - 2:
            raise mavlink.MAVError(f"invalid MAVLink message length {mlen} for msgId={msg_id}")
        crc = frame[-2] | frame[-1] << 8
        covered = frame[1:-2] + plan.crc_extra
        if (_FASTCRC(covered, _CRC_INIT) if _FASTCRC else mavlink.x25crc(covered).crc) != crc:
            raise mavlink.MAVError(f"invalid MAVLink CRC in msgID {msg_id}")
        payload = frame[header_len:-2]
        if len(payload) != plan.size:
            # MAVLink2 drops trailing zero bytes; extensions unknown to this dialect are cut
            payload = (payload + bytes(plan.size))[: plan.size]
        if plan.direct is not None:
            # the instance pymavlink's constructor would build, without running it per message
            msg = object.__new__(plan.cls)
            state = msg.__dict__
            state.update(plan.base)
            state.update(zip(plan.direct, plan.unpack(payload), strict=True))
        else:
            args = plan.fields(plan.unpack(payload))
            for i in plan.strings:
                args[i] = args[i].rstrip(b"\x00")
            if plan.base is None:
                try:
                    msg = plan.cls(*args)
                except Exception as exc:  # as pymavlink's decode() reports constructor failures
                    raise mavlink.MAVError(
                        f"Unable to instantiate {plan.cls.__name__}: {exc}"
                    ) from None
                state = msg.__dict__
            else:
                msg = object.__new__(plan.cls)
                state = msg.__dict__
                state.update(plan.base)
                state.update(zip(plan.names, args, strict=True))
        # what decode() sets after construction: buffers, CRC, header
        buf = bytearray(frame)
        state["_signed"] = False
        state["_msgbuf"] = buf
        state["_payload"] = buf[_PAYLOAD_FROM:-2]
        state["_crc"] = crc
        state["_header"] = mavlink.MAVLink_header(msg_id, flags, compat, mlen, seq, src, comp)
        return msg
