"""A cached fast path for pymavlink's `MAVLink.decode()`: the link's receive path, and logs.

The companion's Link splits its received bytes into frames by magic and length and decodes
each whole unsigned frame here (CRC checked); anything else goes through pymavlink's parser.
mission/tlog_reader.py uses the same decoder for reading logs in bulk (mission may import
companion; companion never imports mission).

`decode()` re-derives, on every call, facts that never change for a message type: whether it
has array fields, where each field sits in the unpacked tuple, which fields are strings. Here
those are worked out once per type from pymavlink's own metadata (`unpacker`, `orders`,
`lengths`, `crc_extra`, `fieldnames`). Each message is made from a template: the
instance dict pymavlink's constructor builds, taken from one real instance per type (per
distinct value of its string fields, whose raw and decoded copies the constructor makes):
a small function generated per type from it (`_state_maker`) stores on a new instance,
attribute by attribute in the constructor's order, the template's values and the numbers
and arrays of the unpacked payload, so the result is the object `decode()` returns: same
class, attributes in the same order, header, `_msgbuf`, `_payload`, `_crc`
(tests/unit/test_tlog_reader_decode.py checks every message type). A constructor that does
more than that (none, as pymavlink generates them now) runs for every message instead.
Nothing about MAVLink messages is defined here.

Signed frames and ids the dialect does not know go through `decode()` itself (signature
bookkeeping and `MAVLink_unknown` stay pymavlink's business).

The other direction, `FastEncoder.send`, is `MAVLink.send()` for the link's unsigned
MAVLink2 sends: the payload laid out as the generated `pack()` lays it out, then what
pymavlink's `_pack()` and `send()` do with it (trailing zeros cut, header, CRC with the
same fastcrc, the message's `_payload`/`_header`/`_msgbuf`/`_crc`, the write, `seq` and the
counters), without the per-send header and CRC objects. Signing and anything unusual stay
pymavlink's (tests/unit/test_mavframe_encode.py compares every message type).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_V1 = mavlink.PROTOCOL_MARKER_V1
_V2 = mavlink.PROTOCOL_MARKER_V2
# header layouts, as pymavlink's own mav10_unpacker / mav20_unpacker (ints, not a magic char)
_V1_HEADER = struct.Struct("<BBBBBB")
_V2_HEADER = struct.Struct("<BBBBBBBHB")
V2_HEADER = _V2_HEADER  # for a splitter that hands decode_v2_fields the fields
_HEADER_V1 = mavlink.HEADER_LEN_V1
_HEADER_V2 = mavlink.HEADER_LEN_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
# pymavlink's own handle on fastcrc's CRC-16/MCRF4XX (None without fastcrc: x25crc then)
_FASTCRC = getattr(mavlink, "mcrf4xx", None)
# pymavlink keeps `_payload` as msgbuf[6:-2] for both versions; mirrored for identical objects
_PAYLOAD_FROM = mavlink.HEADER_LEN_V1
_Header = mavlink.MAVLink_header
_new = object.__new__
_CRC = struct.Struct("<H")  # the CRC after the payload, as pymavlink's _pack() packs it
_SEQ_MOD = 256  # sequence numbers wrap as pymavlink's send() wraps them
_V2_WIRE = "2.0"  # the dialect module's WIRE_PROTOCOL_VERSION when _pack() writes MAVLink2
# `_NO_BYTES + frame` is bytearray(frame), a new bytearray holding a copy of the frame, without
# the constructor's argument parsing (half the instructions); never changed itself
_NO_BYTES = bytearray()


def _plain_attributes() -> frozenset[str]:
    """The attributes a generated constructor sets besides the fields (from HEARTBEAT's)."""
    hb = mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    return frozenset(set(vars(hb)) - set(hb.fieldnames))


_PLAIN_ATTRIBUTES = _plain_attributes()
# what decode() sets after construction; filled in per message
_DECODE_SETS = ("_signed", "_msgbuf", "_payload", "_crc", "_header")
# a string-field probe: a value no zero payload holds, to see what the constructor derives
_PROBE = b"probe"
# templates remembered per type with string fields (one per distinct name or param id;
# STATUSTEXTs vary more: the memo starts afresh when full)
_STRING_MEMO_MAX = 256
_IMMUTABLE = (int, float, str, bytes, type(None))
_ABSENT = object()


class _Plan:
    """How one message type's unpacked payload becomes the object decode() returns."""

    __slots__ = (
        "args", "cls", "crc_extra", "fields", "make", "names", "size", "template", "templates",
        "text_key", "text_tips", "unpack", "unpack_from", "zeros",
    )  # fmt: skip

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self.unpack = cls.unpacker.unpack
        self.unpack_from = cls.unpacker.unpack_from
        self.size = cls.unpacker.size
        self.zeros = bytes(self.size)  # enough to pad any trimmed payload to the full size
        self.crc_extra = bytes((cls.crc_extra,))
        self.names = tuple(cls.fieldnames)
        sample = self.unpack(bytes(self.size))  # zeros: tells bytes (char[]) from numbers
        order, lengths = cls.orders, cls.lengths
        picks = [(sum(lengths[: order[i]]), lengths[order[i]]) for i in range(len(order))]
        self.fields = _picker(picks, sample)
        self.args = _terminated(self.fields(sample))
        text = [i for i, v in enumerate(self.args) if isinstance(v, bytes)]
        # where the string fields sit in the unpacked tuple (their templates: see template_for)
        self.text_tips = tuple(picks[i][0] for i in text)
        # (Any: called only on types with strings, where it is set)
        self.text_key: Any = operator.itemgetter(*self.text_tips) if text else None
        self.templates: dict[Any, dict[str, Any]] = {}  # by string value(s)
        self.template = _template(cls, self.names, self.args, text)
        # the instance's attributes from the unpacked tuple (see _state_maker)
        self.make: Callable[..., None] | None = None
        if self.template is not None:
            skip = set(text)
            scalars = {self.names[i]: tip for i, (tip, n) in enumerate(picks)
                       if n == 1 and i not in skip}  # fmt: skip
            arrays = {self.names[i]: range(tip, tip + n) for i, (tip, n) in enumerate(picks)
                      if n > 1 and i not in skip}  # fmt: skip
            self.make = _state_maker(cls.msgname, self.template, scalars, arrays, bool(text))

    def template_for(self, t: tuple[Any, ...]) -> dict[str, Any]:
        """The instance dict for a message with these string values: what the constructor
        makes of them (raw and decoded copies), run once per distinct set of values."""
        key = self.text_key(t)
        try:
            return self.templates[key]
        except KeyError:
            pass
        args = list(self.args)
        raws = iter(key if len(self.text_tips) > 1 else (key,))
        for i, v in enumerate(args):
            if isinstance(v, bytes):
                args[i] = next(raws).rstrip(b"\x00")  # as decode() terminates strings
        template = dict(vars(self.cls(*args)))
        if len(self.templates) >= _STRING_MEMO_MAX:
            self.templates.clear()
        self.templates[key] = template
        return template


def _terminated(args: list[Any]) -> list[Any]:
    """Constructor arguments with strings cut at their NULs, as decode() passes them."""
    return [v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in args]


def _template(
    cls: type, names: tuple[str, ...], args: list[Any], text: list[int]
) -> dict[str, Any] | None:
    """The instance dict a message starts from: every attribute the constructor sets, in its
    order (decode() sets its own afterwards). None when the constructor does more than store
    its arguments (and keep string fields raw and decoded), so it must run for every message.
    """
    made = vars(cls(*args))
    plain = set(made) - set(names)
    for i in text:  # a string field: what the constructor derives from it, and only that
        probe = list(args)
        probe[i] = _PROBE
        changed = {
            k
            for k, v in vars(cls(*probe)).items()
            if k not in _DECODE_SETS and made.get(k, _ABSENT) != v
        }  # (what decode() sets is replaced anyway; a new _header object differs by identity)
        if names[i] not in changed or changed - plain - {names[i]}:
            return None
        plain -= changed
    if plain != _PLAIN_ATTRIBUTES:
        return None
    if any(
        (type(made[n]) is not type(a) or made[n] != a)
        for i, (n, a) in enumerate(zip(names, args, strict=True))
        if i not in text
    ):
        return None
    class_values = [v for klass in cls.__mro__ for v in vars(klass).values()]
    for k in plain - set(_DECODE_SETS):
        v = made[k]
        if not isinstance(v, _IMMUTABLE) and not any(v is c for c in class_values):
            return None  # a fresh mutable object per instance: cannot be shared
    return dict(made)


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


def _x25crc(covered: bytes) -> int:
    """CRC-16/MCRF4XX of `covered` from its initial value: pymavlink's x25crc (no fastcrc)."""
    return mavlink.x25crc(covered).crc


# fastcrc starts from the algorithm's initial value 0xFFFF, as x25crc does
_CRC16: Callable[[bytes], int] = _FASTCRC if _FASTCRC is not None else _x25crc


class _Encoding:
    """How one message type's fields become its payload, in the order its generated pack()
    passes them to its Struct: numbers as they are, arrays element by element (`a[0]`,
    `a[1]`...), strings (char[]) as the raw bytes kept in `_NAME_raw`."""

    __slots__ = ("crc_extra", "payload")

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.crc_extra = bytes((cls.crc_extra,))
        sample = cls.unpacker.unpack(bytes(cls.unpacker.size))  # zeros: bytes are char[]
        wire = [""] * len(cls.orders)  # field names in wire order
        for i, name in enumerate(cls.fieldnames):
            wire[cls.orders[i]] = name
        args, tip = [], 0
        for name, n in zip(wire, cls.lengths, strict=True):
            text = isinstance(sample[tip], bytes)
            if text:
                args.append(f"m._{name}_raw")
            elif n > 1:
                args += [f"m.{name}[{k}]" for k in range(n)]
            else:
                args.append(f"m.{name}")
            tip += 1 if text else n
        # the untruncated payload pymavlink's pack() would build from a message now: its
        # Struct's pack of the same expressions, generated as pymavlink generates pack()
        source = f"def payload(m):\n    return pack({', '.join(args)})\n"
        namespace = {"pack": cls.unpacker.pack}
        exec(compile(source, f"<payload of {cls.msgname}>", "exec"), namespace)
        self.payload: Callable[[mavlink.MAVLink_message], bytes] = namespace["payload"]


class FastEncoder:
    """`MAVLink.send()` for unsigned MAVLink2 links, with encodings cached per type."""

    def __init__(self) -> None:
        self._encodings: dict[type, _Encoding | None] = {}

    def _encoding(self, cls: type) -> _Encoding | None:
        try:
            return self._encodings[cls]
        except KeyError:
            known = mavlink.mavlink_map.get(getattr(cls, "id", None)) is cls
            enc = self._encodings[cls] = _Encoding(cls) if known else None
            return enc

    def send(self, mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bool:
        """Do what `mav.send(msg)` does and return True, or do nothing and return False (a
        signed link, MAVLink1, a send callback, a class of its own: pymavlink's path).

        Anything that makes pymavlink's pack() raise (a missing field, a value out of range)
        is found before any state changes: False, so pymavlink raises its own error.
        """
        return self.send_frame(mav, msg) is not None

    def send_frame(self, mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes | None:
        """`send`, returning the frame written (what the message's `_msgbuf` now holds), or
        None when pymavlink's path must send it (nothing done)."""
        if (
            mav.signing.sign_outgoing
            or mav.send_callback is not None
            or mavlink.WIRE_PROTOCOL_VERSION != _V2_WIRE
        ):
            return None
        enc = self._encodings.get(type(msg)) or self._encoding(type(msg))
        if enc is None:
            return None
        try:
            payload = enc.payload(msg)
            msg_id, seq = msg._header.msgId, mav.seq
            # _pack(): trailing zero bytes dropped, one kept for an all-zero payload
            body = payload.rstrip(b"\x00") or payload[:1]
            mlen, src, comp = len(body), mav.srcSystem, mav.srcComponent
            head = _V2_HEADER.pack(_V2, mlen, 0, 0, seq, src, comp, msg_id & 0xFFFF, msg_id >> 16)
        except Exception:
            return None
        unsigned = head + body
        crc = _CRC16(unsigned[1:] + enc.crc_extra)
        frame = unsigned + _CRC.pack(crc)
        # what _pack() leaves on the message, in its order
        msg._payload = body
        msg._header = _Header(msg_id, 0, 0, mlen, seq, src, comp)
        msg._msgbuf = _NO_BYTES + frame
        msg._crc = crc
        # what send() does with the frame
        mav.file.write(frame)
        mav.seq = (seq + 1) % _SEQ_MOD
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
        return frame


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
        header = _Header(msg_id, flags, compat, mlen, seq, src, comp)
        return self._build(plan, frame, header_len, header)

    def decode_unsigned_v2(self, frame: bytes) -> mavlink.MAVLink_message | None:
        """`decode()` for a splitter that has cut `frame` as one whole unsigned MAVLink2 frame
        (its length from its own header): the message, or None for an id the dialect does not
        know (pymavlink's parser is the one to report those); MAVError on a bad CRC.

        The link's splitter, which has unpacked the header already, calls
        `decode_v2_fields` directly."""
        _magic, mlen, flags, compat, seq, src, comp, low, high = _V2_HEADER.unpack_from(frame)
        return self.decode_v2_fields(frame, mlen, flags, compat, seq, src, comp, low | high << 16)

    def decode_v2_fields(
        self,
        frame: bytes,
        mlen: int,
        flags: int,
        compat: int,
        seq: int,
        src: int,
        comp: int,
        msg_id: int,
    ) -> mavlink.MAVLink_message | None:
        """`decode_unsigned_v2` given the frame's header fields (as V2_HEADER unpacks them,
        the message id joined), for the link's splitter, which has them already."""
        try:
            plan = self._plans[msg_id]
        except KeyError:
            plan = self._plan(msg_id)
        if plan is None:
            return None
        # _Header(msg_id, flags, compat, mlen, seq, src, comp), its __init__'s stores inline
        header = _new(_Header)
        header.mlen = mlen
        header.seq = seq
        header.srcSystem = src
        header.srcComponent = comp
        header.msgId = msg_id
        header.incompat_flags = flags
        header.compat_flags = compat
        return self._build(plan, frame, _HEADER_V2, header)

    def _build(
        self, plan: _Plan, frame: bytes, header_len: int, header: mavlink.MAVLink_header
    ) -> mavlink.MAVLink_message:
        """The message of a frame of known type and length, after checking its CRC."""
        crc = frame[-2] | frame[-1] << 8
        # what the CRC covers (with crc_extra): the header after the magic, the payload
        covered = frame[1:-2]
        if _CRC16(covered + plan.crc_extra) != crc:
            raise mavlink.MAVError(f"invalid MAVLink CRC in msgID {header.msgId}")
        if header.mlen >= plan.size:
            t = plan.unpack_from(frame, header_len)  # extensions unknown to the dialect: cut
        else:  # MAVLink2 drops trailing zero bytes: the payload padded with zeros, as ljust would
            t = plan.unpack_from(covered + plan.zeros, header_len - 1)
        buf = _NO_BYTES + frame
        make = plan.make
        if make is None:
            msg = _construct(plan, t)
            # what decode() sets after construction (_signed: False, as _construct sets it)
            msg._msgbuf = buf
            msg._payload = buf[_PAYLOAD_FROM:-2]
            msg._crc = crc
            msg._header = header
            return msg
        # the instance pymavlink's constructor would build, without running it per message
        text_key = plan.text_key
        if text_key is None:
            template = plan.template
        else:
            template = plan.templates.get(text_key(t)) or plan.template_for(t)
        msg = _new(plan.cls)
        make(msg, t, template, header, buf, crc)
        return msg


# what decode() sets after construction, from a state maker's arguments
_SET_BY_DECODE = {
    "_msgbuf": "buf",
    "_payload": f"buf[{_PAYLOAD_FROM}:-2]",
    "_crc": "crc",
    "_header": "header",
}


def _state_maker(
    name: str,
    template: dict[str, Any],
    scalars: dict[str, int],
    arrays: dict[str, range],
    per_value: bool,
) -> Callable[..., None]:
    """A function (msg, t, tm, header, buf, crc) that sets on a new, empty `msg` what
    pymavlink's constructor and then decode() leave on it, attribute by attribute in the
    constructor's order (so the instance keeps its attributes as the constructor's would,
    in its class's shared layout): each field from the unpacked tuple `t` at its place (an
    array field as the list of its items, as decode() passes it), what decode() sets from
    the arguments (`_payload` is msgbuf[6:-2], as decode() slices it), and the rest from the
    template: read from `tm` per message when the type has string fields (`per_value`: a
    template per value, what the constructor derives from them), else the template's own
    objects, bound once. Generated per type, as pymavlink generates its own per-type code.
    """
    lines, constants = [], {}
    for k, key in enumerate(template):
        if key in _SET_BY_DECODE:
            value = _SET_BY_DECODE[key]
        elif key in scalars:
            value = f"t[{scalars[key]}]"
        elif key in arrays:
            value = "[" + ", ".join(f"t[{i}]" for i in arrays[key]) + "]"
        elif per_value:
            value = f"tm[{key!r}]"
        else:
            value = f"_c{k}"
            constants[value] = template[key]
        lines.append(f"    msg.{key} = {value}")
    source = "def make(msg, t, tm, header, buf, crc):\n" + "\n".join(lines) + "\n"
    namespace: dict[str, Any] = dict(constants)
    exec(compile(source, f"<state maker of {name}>", "exec"), namespace)
    return namespace["make"]


def _construct(plan: _Plan, t: tuple[Any, ...]) -> mavlink.MAVLink_message:
    """Run the message's own constructor (for types whose constructor transforms fields)."""
    args = _terminated(plan.fields(t))
    try:
        msg = plan.cls(*args)
    except Exception as exc:  # as pymavlink's decode() reports constructor failures
        raise mavlink.MAVError(f"Unable to instantiate {plan.cls.__name__}: {exc}") from None
    msg._signed = False  # as decode() sets it
    return msg
