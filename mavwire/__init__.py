"""Unsigned MAVLink2 frames of the ardupilotmega dialect, encoded and decoded as pymavlink does.

The companion and the simulator both speak MAVLink through pymavlink, and both send and receive
tens of messages per simulated second. pymavlink's generic `MAVLink.send()` and parser work out
each message type's layout again for every message; here it is worked out once per type from
the metadata pymavlink generates for it (field order on the wire, array lengths, CRC extra):

- `Packer(cls)(*fields)` packs a message straight from its fields (no message object);
  `encode(msg, seq, sysid, compid)` frames it, or a pymavlink message object;
- `decode(frame)` turns one whole unsigned MAVLink2 frame into the object pymavlink's parser
  would return (same class, attributes, header, `_msgbuf`);
- `Parser` is pymavlink's `parse_buffer` with that shortcut for unsigned MAVLink2 frames:
  everything else (MAVLink1, signed frames, unknown ids, bad CRCs, junk, links that check
  signatures) is handed to pymavlink's own parser, byte for byte what it would have consumed.

tests/unit/test_mavwire.py checks every message type of the dialect against pymavlink in both
directions; pyproject.toml pins pymavlink to the versions it was run against.
"""

from __future__ import annotations

import hashlib
import inspect
import operator
import re
import struct
from collections.abc import Callable, Sequence
from typing import Any, TypeAlias

from fastcrc.crc16 import mcrf4xx as crc16  # MAVLink's X.25 CRC, the one pymavlink uses
from pymavlink.dialects.v20 import ardupilotmega as mavlink

# pymavlink's generated message classes are untyped: Any to the type checker
Message: TypeAlias = Any

V1 = mavlink.PROTOCOL_MARKER_V1
V2 = mavlink.PROTOCOL_MARKER_V2
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
# magic, payload length, incompat flags, compat flags, seq, sysid, compid, msgid (24 bits)
HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")  # after the payload; covers the header without its magic
_CRC_INIT = 0xFFFF  # X.25's initial value
_LENGTH_AT, _FLAGS_AT = 1, 2  # header bytes: payload length, incompat flags
# bytes around the payload: header (magic included) and CRC, and a signature
V2_OVERHEAD = mavlink.HEADER_LEN_V2 + _CRC.size
V2_SIGNED_OVERHEAD = V2_OVERHEAD + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
V1_OVERHEAD = mavlink.HEADER_LEN_V1 + _CRC.size
_PAYLOAD_AT = mavlink.HEADER_LEN_V2
_PYMAVLINK_PAYLOAD_AT = mavlink.HEADER_LEN_V1  # pymavlink keeps msgbuf[6:-2] as `_payload`
_MAGIC = re.compile(b"[%c%c]" % (V1, V2))  # where a run of junk bytes ends
_FORMAT_CODE = re.compile(r"\d*[a-zA-Z?]")  # one struct code (with its count) per field
_SIGNATURE_LEN = 6  # the signature block's last bytes: SHA-256 of the frame before them, cut
_MSGID_LOW = 0xFFFF
_MSGID_HIGH_SHIFT = 16


def _getter(make: Callable[..., Any], keys: Sequence[Any]) -> Callable[[Any], tuple]:
    """operator.itemgetter/attrgetter that always gives a tuple, for any number of keys."""
    if not keys:
        return lambda _obj: ()
    get = make(*keys)
    return get if len(keys) > 1 else lambda obj: (get(obj),)


class MessageType:
    """One message type's wire layout, worked out once from pymavlink's generated class.

    On the wire a MAVLink2 payload holds the fields sorted by type size (`ordered_fieldnames`),
    char arrays as one string, other arrays element by element, trailing zero bytes dropped.
    The constructor takes the fields in their XML order (`fieldnames`), the MAVLink2 extensions
    last and optional."""

    def __init__(self, cls: type) -> None:
        self.cls = cls
        self.id: int = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        names, wire = list(cls.fieldnames), list(cls.ordered_fieldnames)
        texts = {n for n, kind in zip(names, cls.fieldtypes, strict=True) if kind == "char"}
        # elements of each array field; 0 for a number or a string (one item of the payload)
        arrays = zip(wire, cls.array_lengths, strict=True)
        length = {n: 0 if n in texts else k for n, k in arrays}
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        if [p.name for p in params] != names:
            raise TypeError(f"{cls.__name__}: constructor arguments are not its fields")
        # encoding: a layout for each number of arguments the constructor accepts. The
        # extensions come last in both orders and default to zeros, which a MAVLink2 payload
        # drops from its end: leaving some out packs the fields before them alone.
        codes = _FORMAT_CODE.findall(cls.unpacker.format[1:])  # one per wire field: I, 4f, 10s
        self.required = sum(p.default is p.empty for p in params)  # the fields before extensions
        self._layouts = {
            count: _layout(names, wire[:count], length, codes[:count])
            for count in range(self.required, len(names) + 1)
        }
        # a message object's fields, as its pack() reads them (char arrays as raw bytes)
        self.fields = _getter(
            operator.attrgetter, [f"_{n}_raw" if n in texts else n for n in names]
        )
        # decoding
        self.args_of = _constructor_args(names, wire, texts, length)
        self.unpack = cls.unpacker.unpack_from
        self.zeros = bytes(cls.unpacker.size)  # pads a payload that MAVLink2 cut

    def payload(self, args: Sequence[Any]) -> bytes:
        """The MAVLink2 payload of a message with these constructor arguments."""
        try:
            order, spread, pack = self._layouts[len(args)]
        except KeyError:
            raise TypeError(
                f"{self.cls.msgname}: expected {min(self._layouts)} to {max(self._layouts)} "
                f"fields ({', '.join(self.cls.fieldnames)}), got {len(args)}"
            ) from None
        values = order(args)
        if spread:
            values = list(values)
            for i in spread:
                values[i : i + 1] = values[i]
        data = pack(*values)
        return data.rstrip(b"\x00") or data[:1]  # at least one byte stays


def _layout(
    names: list[str], wire: list[str], length: dict[str, int], codes: list[str]
) -> tuple[Callable[[Sequence[Any]], tuple], list[int], Callable[..., bytes]]:
    """How constructor arguments (`names` order) become the payload of the `wire` fields:
    picked in wire order, the arrays (at these positions, from the last) spread element by
    element, packed."""
    order = _getter(operator.itemgetter, [names.index(n) for n in wire])
    spread = [i for i in reversed(range(len(wire))) if length[wire[i]]]
    return order, spread, struct.Struct("<" + "".join(codes)).pack


def _constructor_args(
    names: list[str], wire: list[str], texts: set[str], length: dict[str, int]
) -> Callable[[tuple], list[Any]]:
    """The constructor arguments (`names` order) that pymavlink's decode() passes for an
    unpacked payload `t`, where a char array is one item and another array one item per
    element: strings without their NUL padding, arrays as lists."""
    at, k = {}, 0
    for n in wire:
        at[n] = k
        k += length[n] or 1

    def args(t: tuple) -> list[Any]:
        out: list[Any] = []
        for n in names:
            if n in texts:
                out.append(t[at[n]].rstrip(b"\x00"))
            elif length[n]:
                out.append(list(t[at[n] : at[n] + length[n]]))
            else:
                out.append(t[at[n]])
        return out

    return args


class _Types(dict):
    """Message id -> MessageType, made on first use; None for ids the dialect does not know."""

    def __missing__(self, msgid: int) -> MessageType | None:
        cls = mavlink.mavlink_map.get(msgid)
        if cls is None:
            return None
        kind = self[msgid] = MessageType(cls)
        return kind


TYPES = _Types()


def message_type(cls: type) -> MessageType:
    """The layout of a generated message class (by its class: some have a field called id)."""
    kind = TYPES[cls.id]
    if kind is None or not issubclass(cls, kind.cls):
        raise TypeError(f"{cls.__name__} is not a message of the ardupilotmega dialect")
    return kind


class Outgoing:
    """A message packed by a `Packer`: its type, constructor arguments and MAVLink2 payload."""

    __slots__ = ("args", "payload", "type")

    def __init__(self, kind: MessageType, args: tuple[Any, ...], payload: bytes) -> None:
        self.type = kind
        self.args = args
        self.payload = payload

    def message(self) -> Message:
        """The pymavlink message object with the same fields."""
        return self.type.cls(*self.args)

    def pack(self, mav: mavlink.MAVLink) -> bytes:
        """pymavlink's packing (sequence, signing) of the same message."""
        return self.message().pack(mav)

    def get_type(self) -> str:
        return self.type.cls.msgname


class Packer:
    """Packs one message type straight from its fields: `Packer(cls)(*fields)` is an Outgoing
    holding the payload pymavlink's `cls(*fields).pack()` would frame."""

    def __init__(self, cls: type) -> None:
        self.type = message_type(cls)

    def __call__(self, *args: Any) -> Outgoing:
        return Outgoing(self.type, args, self.type.payload(args))


def encode(msg: Message | Outgoing, seq: int, sysid: int, compid: int) -> bytes:
    """An unsigned MAVLink2 frame of `msg`, byte for byte what pymavlink's `msg.pack()` gives
    on a link with this sequence number and identity: header, payload, CRC (over both, after
    the magic, and the type's CRC extra). A message object is left as pack() leaves it (its
    header, payload, buffer and CRC those of the frame)."""
    packed = type(msg) is Outgoing
    if packed:
        kind, payload = msg.type, msg.payload
    else:
        kind = message_type(type(msg))
        payload = kind.payload(kind.fields(msg))
    msgid = kind.id
    head = HEADER.pack(V2, len(payload), 0, 0, seq, sysid, compid, msgid & _MSGID_LOW,
                       msgid >> _MSGID_HIGH_SHIFT)  # fmt: skip
    unsigned = head + payload
    crc = crc16(unsigned[1:] + kind.crc_extra, _CRC_INIT)
    frame = unsigned + _CRC.pack(crc)
    if not packed:
        msg._payload = payload
        msg._header = mavlink.MAVLink_header(msgid, 0, 0, len(payload), seq, sysid, compid)
        msg._msgbuf = bytearray(frame)
        msg._crc = crc
    return frame


def decode(data: bytes) -> Message | None:
    """The message of `data` if it is one whole unsigned MAVLink2 frame of a type the dialect
    knows with a good CRC, as pymavlink's parser returns it; else None (pymavlink's case)."""
    if len(data) < V2_OVERHEAD:
        return None
    magic, mlen, flags, compat, seq, sysid, compid, low, high = HEADER.unpack_from(data)
    msgid = low | high << _MSGID_HIGH_SHIFT
    kind = TYPES[msgid] if magic == V2 and not flags else None
    if kind is None or mlen + V2_OVERHEAD != len(data):
        return None
    covered = data[1:-2]
    crc = data[-2] | data[-1] << 8
    if crc16(covered + kind.crc_extra, _CRC_INIT) != crc:
        return None
    header = mavlink.MAVLink_header(msgid, flags, compat, mlen, seq, sysid, compid)
    payload = kind.unpack(covered + kind.zeros, _PAYLOAD_AT - 1)
    msg = kind.cls(*kind.args_of(payload))
    # what pymavlink's decode() sets after the constructor
    msg._header = header
    msg._msgbuf = bytearray(data)
    msg._payload = msg._msgbuf[_PYMAVLINK_PAYLOAD_AT:-2]
    msg._crc = crc
    return msg


def frame_end(buf: bytes, i: int) -> int | None:
    """Where the bytes pymavlink's parser takes from buf[i] on end: a whole frame (its length
    from its header), or a run of junk up to the next magic byte; None if the frame at `i` is
    not complete yet."""
    magic = buf[i]
    if magic == V2 and len(buf) - i > _FLAGS_AT:
        signed = buf[i + _FLAGS_AT] & SIGNED
        end = i + buf[i + _LENGTH_AT] + (V2_SIGNED_OVERHEAD if signed else V2_OVERHEAD)
    elif magic == V1 and len(buf) - i > _LENGTH_AT:
        end = i + buf[i + _LENGTH_AT] + V1_OVERHEAD
    elif magic in (V1, V2):
        return None  # not even the length byte yet
    else:
        found = _MAGIC.search(buf, i + 1)
        return found.start() if found else len(buf)
    return end if end <= len(buf) else None


class Parser:
    """pymavlink's `MAVLink.parse_buffer` for one link, with unsigned MAVLink2 frames decoded
    here (`decode`). The other bytes go to pymavlink's parser exactly as it would consume them
    (so its bad-data messages, unknown ids and signature bookkeeping stay its own); with
    signing configured, everything does."""

    def __init__(self, mav: mavlink.MAVLink) -> None:
        self.mav = mav
        self._rest = b""  # an incomplete frame at the end of the last read

    def parse(self, data: bytes) -> list[Message]:
        """The messages of `data` (after what an earlier call left incomplete), in order:
        parse_buffer's list, BAD_DATA and MAVLink_unknown included."""
        mav = self.mav
        if self._rest:
            data, self._rest = self._rest + data, b""
        if mav.signing.secret_key is not None or mav.buf_len():
            return mav.parse_buffer(data) or []
        out: list[Message] = []
        i, n = 0, len(data)
        while i < n:
            end = frame_end(data, i)
            if end is None:
                self._rest = data[i:]
                break
            frame = data[i:end]
            msg = decode(frame)
            if msg is not None:
                out.append(msg)
            else:
                out += mav.parse_buffer(frame) or ()
            i = end
        return out


def check_hash_first(mav: mavlink.MAVLink) -> None:
    """Make `mav` compare a signed frame's hash before it looks at the frame's timestamp.

    pymavlink records a packet's timestamp for its stream (link id, sysid, compid) before it
    compares the signature, so one forged packet with a far-future timestamp, made without the
    key, makes every later genuine packet of that stream "old": the link goes silent.
    ArduPilot's mavlink_signature_check compares the hash first; so does this.
    """
    if "check_signature" in vars(mav):
        return  # done already
    check = mav.check_signature

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        key = mav.signing.secret_key
        if key is None:
            return False
        signed = bytes(msgbuf[:-_SIGNATURE_LEN])
        if hashlib.sha256(key + signed).digest()[:_SIGNATURE_LEN] != msgbuf[-_SIGNATURE_LEN:]:
            return False
        return check(msgbuf, src_system, src_component)

    mav.check_signature = check_signature
