"""The MAVLink link: one small interface over every transport the companion runs on.

Modelled on python-can's Bus: `send(msg)`, `recv(timeout_s) -> msg | None`, `close()`.
Every backend shares one pymavlink `MAVLink` object that encodes with the companion's
identity (vehicle sysid, compid 191) and parses incoming bytes, so filtering (only the
configured autopilot), signing, counters and the tlog hook behave the same whether the
bytes come from a TCP socket, a serial port, the in-process simulator or a recorded log.

Backends implement three byte-level methods: `_write(data)`, `_read() -> bytes` (what is
ready now, b"" if nothing) and `_wait(timeout_s)` (block until bytes may be ready).
"""

from __future__ import annotations

import hashlib
import os
import re
import select
import socket
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeAlias

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mavframe import V2_HEADER, FastDecoder, FastEncoder

# pymavlink's message base class; pymavlink is untyped, so Any to the type checker
MAVLinkMessage: TypeAlias = mavlink.MAVLink_message

# MAVLink2 signing timestamps count 10 us units since 2015-01-01 (MAVLink signing spec).
_SIGNING_EPOCH_S = 1420070400
_SIGNING_TICKS_PER_S = 100_000
_READ_CHUNK = 65536
_V1 = mavlink.PROTOCOL_MARKER_V1
_V2 = mavlink.PROTOCOL_MARKER_V2
_MAGIC = re.compile(b"[\xfd\xfe]")  # where pymavlink's parser ends a run of junk bytes
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
# a frame's bytes around its payload: header (magic included) and CRC, and the signature
_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2
_V2_SIGNED_OVERHEAD = _V2_OVERHEAD + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_V1_OVERHEAD = mavlink.HEADER_LEN_V1 + 2
_DECODER = FastDecoder()  # plans are per message type, shared by every link
_ENCODER = FastEncoder()  # likewise (each send reads the link's own MAVLink object)
_HEADER_V2 = mavlink.HEADER_LEN_V2
# a frame's payload length byte; MAVLink2's incompat flags
_LENGTH_AT = 1
_FLAGS_AT = 2


class LinkError(Exception):
    """The link cannot be opened or used (bad URL, unreachable port, bad signing key)."""


class LinkLost(LinkError):
    """The peer went away (TCP EOF/reset, serial device gone): stop commanding.

    `sending` is the type of the message whose `Link.send` found the link gone (None when
    a receive did): a message that was never sent is not in the tlog, and replay must know."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.sending: str | None = None  # (set by Link.send)


class PacketSink(Protocol):
    """Receives every packet in the order the companion read or sent it (the tlog)."""

    def write_packet(self, data: bytes) -> None: ...


@dataclass(frozen=True)
class Identity:
    """Who the companion is and whom it listens to (DESIGN §3 'Identity and links')."""

    sysid: int = 1  # the vehicle's sysid: a companion shares it
    compid: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_sysid: int = 1  # the autopilot
    target_compid: int = 1


@dataclass(frozen=True)
class Signing:
    """MAVLink2 signing: sign outgoing with `key`; optionally refuse unsigned incoming."""

    key: bytes  # the 32-byte secret
    reject_unsigned: bool = False
    link_id: int = 0


@dataclass
class LinkCounters:
    """What the link saw: the companion's health figures and the tests' evidence."""

    bytes_received: int = 0
    received: int = 0  # accepted messages handed to the caller
    sent: int = 0
    bad_frames: int = 0  # junk bytes, CRC errors, bad lengths
    foreign_ignored: int = 0  # well-formed packets from a sysid/compid we do not listen to
    unknown_ignored: int = 0  # frames of message ids the dialect does not know (no CRC check)
    unsigned_rejected: int = 0  # unsigned packets refused while signing is required
    bad_signature_rejected: int = 0  # signed with another key or a replayed timestamp
    by_type: dict[str, int] = field(default_factory=dict)
    # (sysid, compid) -> MAV_TYPE of heartbeats we ignored: says what is on the link instead
    foreign_heartbeats: dict[tuple[int, int], int] = field(default_factory=dict)


def signing_key_from_text(text: str) -> bytes:
    """Turn a key file's content or an environment variable into the 32-byte secret.

    64 hex digits are the raw key; anything else is a passphrase hashed with SHA-256, the
    convention of MAVProxy's `signing setup` and Mission Planner, so a user can share one
    passphrase between the GCS and the companion.
    """
    text = text.strip()
    if not text:
        raise LinkError("signing key is empty: expected 64 hex digits or a passphrase")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


def load_signing_key(key_file: str | None, key_env: str | None) -> bytes | None:
    """The signing key from a file or an environment variable (file wins), None if neither."""
    if key_file:
        path = Path(key_file).expanduser()
        try:
            return signing_key_from_text(path.read_text())
        except OSError as exc:
            raise LinkError(f"signing key file {path}: cannot read it ({exc})") from exc
    if key_env:
        value = os.environ.get(key_env)
        if value is None:
            raise LinkError(f"signing key: environment variable {key_env} is not set")
        return signing_key_from_text(value)
    return None


class _EncoderFile:
    """The `file` pymavlink's encoder writes packed frames to: forwards to the link."""

    def __init__(self, link: Link) -> None:
        self._link = link

    def write(self, data: bytes) -> None:
        # (pymavlink writes a bytearray, the fast encoder bytes: those need no copy)
        self._link._write(data if type(data) is bytes else bytes(data))


class Link(ABC):
    """A MAVLink link with the companion's identity; see the module docstring."""

    def __init__(
        self,
        identity: Identity | None = None,
        *,
        signing: Signing | None = None,
        recorder: PacketSink | None = None,
    ) -> None:
        self.identity = identity or Identity()
        self.counters = LinkCounters()
        self.recorder = recorder
        self.mav = mavlink.MAVLink(
            _EncoderFile(self), srcSystem=self.identity.sysid, srcComponent=self.identity.compid
        )
        self.mav.robust_parsing = True  # junk and CRC errors become BAD_DATA, never exceptions
        self._pending: deque[MAVLinkMessage] = deque()
        self._rx = b""  # an incomplete frame at the end of the last read (see _feed)
        self._closed = False
        self._seen_badsig = 0
        if signing is not None:
            self._setup_signing(signing)

    # -- public interface -------------------------------------------------------------------

    def send(self, msg: MAVLinkMessage) -> None:
        """Encode `msg` with the companion identity (signed if configured) and send it."""
        try:
            if self._closed:
                raise LinkLost("send on a closed link")
            frame = _ENCODER.send_frame(self.mav, msg)  # unsigned MAVLink2: the same, faster
            if frame is None:
                self.mav.send(msg)
        except LinkLost as exc:
            exc.sending = msg.get_type()
            raise
        self.counters.sent += 1
        if self.recorder is not None:
            # (the encoder's frame is the bytes of the message's _msgbuf)
            self.recorder.write_packet(frame if frame is not None else bytes(msg.get_msgbuf()))

    def recv(self, timeout_s: float) -> MAVLinkMessage | None:
        """The next accepted message, waiting up to `timeout_s`; None if none arrived.

        Callers must not base decisions on a None (replay cannot reproduce wall time); it
        only tells them to look at their own (vehicle-time or link-loss) clocks.
        """
        if self._pending:
            return self._pending.popleft()
        deadline = time.monotonic() + timeout_s
        while True:
            data = self._read()
            if data:
                self._feed(data)
                if self._pending:
                    return self._pending.popleft()
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._wait(remaining)

    def close(self) -> None:
        """Release the transport; further sends raise LinkLost."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def queued(self) -> int:
        """Accepted messages (counted in `counters.received`, already in the tlog) that
        `recv` has not handed out yet: where the caller stands in the log is the difference."""
        return len(self._pending)

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- backend interface ------------------------------------------------------------------

    @abstractmethod
    def _write(self, data: bytes) -> None:
        """Send raw bytes (one or more MAVLink frames)."""

    @abstractmethod
    def _read(self) -> bytes:
        """Return the bytes ready now, b"" if none; raise LinkLost if the peer is gone."""

    @abstractmethod
    def _wait(self, timeout_s: float) -> None:
        """Block up to `timeout_s` until bytes may be ready."""

    @abstractmethod
    def _close(self) -> None:
        """Release the transport."""

    # -- parsing, filtering, signing --------------------------------------------------------

    def _accept(self, msg: Any) -> None:
        """Sort one message of pymavlink's parser: bad, unknown, foreign, or ours."""
        if msg.get_type() == "BAD_DATA":
            self._count_bad(msg)
        elif isinstance(msg, mavlink.MAVLink_unknown):
            # a message id outside the dialect: nothing can use it, and one by_type and
            # telemetry-cache entry per garbage id would grow without bound
            self.counters.unknown_ignored += 1
        elif msg.get_srcSystem() != self.identity.target_sysid or (
            msg.get_srcComponent() != self.identity.target_compid
        ):
            self._foreign(msg)
        else:
            self._take(msg, bytes(msg.get_msgbuf()))

    def _foreign(self, msg: Any) -> None:
        """A well-formed message from a system we do not listen to: counted, not handed on."""
        counters = self.counters
        counters.foreign_ignored += 1
        if msg.get_type() == "HEARTBEAT":
            counters.foreign_heartbeats[(msg.get_srcSystem(), msg.get_srcComponent())] = msg.type

    def _take(self, msg: Any, frame: bytes) -> None:
        """An accepted message: counted, recorded (its frame, as received), queued."""
        counters = self.counters
        counters.received += 1
        by_type = counters.by_type
        mtype = msg._type  # what get_type() returns, without a call per message
        by_type[mtype] = by_type.get(mtype, 0) + 1
        if self.recorder is not None:
            self.recorder.write_packet(frame)
        self._pending.append(msg)

    def _feed(self, data: bytes) -> None:
        """Parse one read: accepted messages queue up for `recv` and go to the tlog. The
        messages are sorted as they come, exactly as `_accept` would sort what pymavlink's
        parse_buffer returns for the read, faster.

        With signing configured (pymavlink checks, or asks about, every frame's signature) or
        bytes left in pymavlink's buffer, pymavlink's parser takes the read. Otherwise frames
        are split by magic and length. Unsigned MAVLink2 frames of ids the dialect knows are
        decoded whole by companion.mavframe (CRC checked) and sorted by their header bytes;
        ours are taken as `_take` takes them (inline: this runs for every message).
        Anything else (MAVLink1, signed, unknown id, bad CRC or flags, a run of junk bytes)
        goes to pymavlink's parser alone, exactly the bytes it would consume for it, so its
        BAD_DATA, MAVLink_unknown and signature bookkeeping stay its own and its buffer is
        empty between calls. An incomplete frame at the end waits in `_rx` for the next read,
        as in pymavlink's buffer.
        """
        counters = self.counters
        counters.bytes_received += len(data)
        buf = data
        if self._rx:
            buf = self._rx + data
            self._rx = b""
        mav = self.mav
        # (len(buf) - buf_index: pymavlink's buf_len(), without a call per read)
        if mav.signing.secret_key is not None or len(mav.buf) - mav.buf_index:
            for msg in mav.parse_buffer(buf) or ():
                self._accept(msg)
            return
        decode = _DECODER.decode_v2_fields
        header_at = V2_HEADER.unpack_from
        identity = self.identity
        tsys, tcomp = identity.target_sysid, identity.target_compid
        by_type = counters.by_type
        recorder = self.recorder
        record = recorder.write_packet if recorder is not None else None
        queue = self._pending.append
        n = len(buf)
        # taken: fast frames of ours (counted in `received` once, in the finally below);
        # foreign_fast: other fast frames; slow_bytes: what pymavlink parsed itself
        i = slow_bytes = taken = foreign_fast = 0
        try:
            while i < n:
                if buf[i] == _V2 and n - i >= _HEADER_V2:
                    _magic, mlen, flags, compat, seq, src, comp, low, high = header_at(buf, i)
                    if not flags:  # unsigned, no other flags: decoded here (the usual case)
                        end = i + mlen + _V2_OVERHEAD
                        if end > n:
                            break  # an incomplete frame
                        frame = buf[i:end]
                        try:  # None for an unknown id: pymavlink's, below
                            msg = decode(frame, mlen, 0, compat, seq, src, comp, low | high << 16)
                        except mavlink.MAVError:
                            msg = None  # bad CRC: pymavlink reports it (BAD_DATA) below
                        if msg is not None:
                            i = end
                            if src == tsys and comp == tcomp:
                                taken += 1
                                mtype = msg._type  # what get_type() returns
                                try:
                                    by_type[mtype] += 1
                                except KeyError:
                                    by_type[mtype] = 1
                                if record is not None:
                                    record(frame)
                                queue(msg)
                            else:
                                foreign_fast += 1
                                self._foreign(msg)
                            continue
                end = _slow_end(buf, i)
                if end is None:
                    break  # an incomplete frame
                for msg in mav.parse_buffer(buf[i:end]) or ():
                    self._accept(msg)
                slow_bytes += end - i
                i = end
        finally:
            counters.received += taken
        if i < n:
            self._rx = buf[i:]
        # pymavlink's own counters, as if it had parsed the fast frames (the bytes before
        # `i` that it did not parse) too
        mav.total_bytes_received += i - slow_bytes
        mav.total_packets_received += taken + foreign_fast

    def _count_bad(self, msg: Any) -> None:
        if getattr(msg, "reason", "") == "Invalid signature":
            sig = self.mav.signing
            # pymavlink counts a wrong signature in badsig_count before asking the callback;
            # parse_buffer parses a whole read first, so consume those counts one at a time
            # (jumping to the total filed all but one wrong signature of a read as unsigned)
            if sig.badsig_count > self._seen_badsig:
                self._seen_badsig += 1
                self.counters.bad_signature_rejected += 1
            else:
                self.counters.unsigned_rejected += 1
        else:
            self.counters.bad_frames += 1

    def _setup_signing(self, signing: Signing) -> None:
        if len(signing.key) != 32:
            raise LinkError(f"signing key must be 32 bytes, got {len(signing.key)}")
        sig = self.mav.signing
        sig.secret_key = signing.key
        sig.sign_outgoing = True
        sig.link_id = signing.link_id
        now = max(time.time(), _SIGNING_EPOCH_S)
        sig.timestamp = int((now - _SIGNING_EPOCH_S) * _SIGNING_TICKS_PER_S)
        if signing.reject_unsigned:
            sig.allow_unsigned_callback = _refuse_unsigned
        else:
            sig.allow_unsigned_callback = _accept_unsigned
        self.mav.check_signature = _hash_first(self.mav)  # type: ignore[method-assign]


def _hash_first(mav: Any) -> Any:
    """pymavlink's check_signature with the hash checked before the timestamp is taken.

    pymavlink records a packet's timestamp for its stream (link id, sysid, compid) before it
    compares the signature, so one forged packet with a far-future timestamp, made without
    the key, makes every later genuine packet of that stream "old": the autopilot goes
    silent for the companion. ArduPilot checks the signature first; so does this.
    """
    check = mav.check_signature

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        digest = hashlib.sha256(mav.signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        return check(msgbuf, src_system, src_component)

    return check_signature


def _refuse_unsigned(_mav: Any, _msg_id: int) -> bool:
    return False


def _accept_unsigned(_mav: Any, _msg_id: int) -> bool:
    return True


class TcpLink(Link):
    """A TCP client (SITL's port 5760, a MAVLink router). EOF or reset raises LinkLost."""

    def __init__(self, host: str, port: int, connect_timeout_s: float, **kw: Any) -> None:
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise LinkError(f"tcp:{host}:{port}: cannot connect ({exc})") from exc
        self._sock.setblocking(False)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        super().__init__(**kw)

    def _write(self, data: bytes) -> None:
        try:
            self._sock.setblocking(True)
            self._sock.sendall(data)
        except OSError as exc:
            raise LinkLost(f"tcp send failed ({exc})") from exc
        finally:
            if not self._closed:
                self._sock.setblocking(False)

    def _read(self) -> bytes:
        try:
            data = self._sock.recv(_READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            raise LinkLost(f"tcp receive failed ({exc})") from exc
        if not data:
            raise LinkLost("the vehicle closed the TCP connection")
        return data

    def _wait(self, timeout_s: float) -> None:
        select.select([self._sock], [], [], timeout_s)

    def _close(self) -> None:
        self._sock.close()


class MavutilLink(Link):
    """UDP and serial through pymavlink's mavutil transports (its parser is not used)."""

    def __init__(self, url: str, **kw: Any) -> None:
        device, baud = _split_serial(url)
        try:
            self._conn = mavutil.mavlink_connection(device, baud=baud, autoreconnect=False)
        except Exception as exc:  # mavutil raises OSError, SerialException, ValueError ...
            raise LinkError(f"{url}: cannot open ({exc})") from exc
        super().__init__(**kw)

    def _write(self, data: bytes) -> None:
        try:
            self._conn.write(data)
        except OSError as exc:
            raise LinkLost(f"{self._conn.address}: send failed ({exc})") from exc

    def _read(self) -> bytes:
        try:
            data = self._conn.recv(_READ_CHUNK)
        except OSError as exc:
            raise LinkLost(f"{self._conn.address}: receive failed ({exc})") from exc
        return bytes(data) if data else b""

    def _wait(self, timeout_s: float) -> None:
        self._conn.select(timeout_s)

    def _close(self) -> None:
        self._conn.close()


class ByteTransport(Protocol):
    """The simulator's in-process endpoint (docs/interfaces.md §1), duck-typed."""

    def write(self, data: bytes) -> None: ...
    def read(self) -> bytes: ...
    def wait(self, timeout_s: float) -> None: ...
    def close(self) -> None: ...


class VirtualLink(Link):
    """A link over an in-process ByteTransport: on the virtual clock `_wait` advances time."""

    def __init__(self, transport: ByteTransport, **kw: Any) -> None:
        self._transport = transport
        super().__init__(**kw)

    def recv(self, timeout_s: float) -> MAVLinkMessage | None:
        """Like Link.recv, but waits by ticking the simulation, not by wall time.

        The simulator produces messages only when asked to advance, so a wall-clock deadline
        would make the number of simulated ticks per call depend on CPU speed. Instead each
        call advances at most one transport wait (<= `timeout_s` of simulated time).
        """
        pending = self._pending
        if pending:
            return pending.popleft()
        transport = self._transport  # called directly: this runs for every simulator tick
        try:
            data = transport.read()
        except ConnectionError as exc:
            raise _lost(exc) from exc
        if data:
            self._feed(data)
            if pending:
                return pending.popleft()
        try:
            transport.wait(timeout_s)
            data = transport.read()
        except ConnectionError as exc:
            raise _lost(exc) from exc
        if data:
            self._feed(data)
        return pending.popleft() if pending else None

    def _write(self, data: bytes) -> None:
        try:
            self._transport.write(data)
        except ConnectionError as exc:
            raise _lost(exc) from exc

    def _read(self) -> bytes:
        try:
            return self._transport.read()
        except ConnectionError as exc:
            raise _lost(exc) from exc

    def _wait(self, timeout_s: float) -> None:
        try:
            self._transport.wait(timeout_s)
        except ConnectionError as exc:
            raise _lost(exc) from exc

    def _close(self) -> None:
        self._transport.close()


def _slow_end(buf: bytes, i: int) -> int | None:
    """Where the bytes pymavlink's parser gets from buf[i] end: a whole frame (MAVLink1,
    signed or flagged MAVLink2, or one the fast path gave back), or a run of junk up to the
    next magic byte; None when the frame at `i` is not complete yet."""
    n = len(buf)
    magic = buf[i]
    if magic in (_V2, _V1):
        if n - i < _LENGTH_AT + 2:
            return None  # not even the length and flags
        if magic == _V2:
            signed = buf[i + _FLAGS_AT] & _SIGNED
            end = i + buf[i + _LENGTH_AT] + (_V2_SIGNED_OVERHEAD if signed else _V2_OVERHEAD)
        else:
            end = i + buf[i + _LENGTH_AT] + _V1_OVERHEAD
        return end if end <= n else None
    found = _MAGIC.search(buf, i + 1)
    return found.start() if found else n


def _lost(exc: ConnectionError) -> LinkLost:
    """The in-process transport's ConnectionError, as the link reports it."""
    return LinkLost(f"virtual link: {exc}")


def _split_serial(url: str) -> tuple[str, int]:
    """'/dev/ttyAMA0,921600' -> ('/dev/ttyAMA0', 921600); other URLs keep the default baud."""
    if "," in url and not url.startswith(("udp", "tcp")):
        device, _, baud = url.rpartition(",")
        try:
            return device, int(baud)
        except ValueError:
            raise LinkError(
                f"serial URL {url!r}: expected DEVICE,BAUD with an integer baud, got {baud!r}"
            ) from None
    return url, 115200


_URL_HELP = (
    "expected tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or a serial DEVICE,BAUD "
    "(e.g. /dev/ttyAMA0,921600)"
)
_UDP_PREFIXES = ("udpin:", "udpout:", "udp:")


def check_url(url: str) -> str:
    """The URL's kind ('tcp', 'udp', 'serial'), or LinkError saying what was expected: a
    malformed URL is bad input, found before anything is opened."""
    if url.startswith("tcp:") or url.startswith(_UDP_PREFIXES):
        kind = "tcp" if url.startswith("tcp:") else "udp"
        host, _, port = url.split(":", 1)[1].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise LinkError(f"link URL {url!r}: {_URL_HELP}")
        return kind
    device, _, baud = url.partition(",")
    if device.startswith("/dev/") or device.upper().startswith("COM") or baud:
        _split_serial(url)  # the baud must be an integer
        if not device:
            raise LinkError(f"link URL {url!r}: {_URL_HELP}")
        return "serial"
    raise LinkError(f"link URL {url!r}: {_URL_HELP}")


def open_link(
    url: str,
    identity: Identity | None = None,
    *,
    signing: Signing | None = None,
    recorder: PacketSink | None = None,
    connect_timeout_s: float = 5.0,
) -> Link:
    """Open a link from a pymavlink-style URL: tcp:HOST:PORT, udpin:, udpout:, DEVICE,BAUD."""
    kw: dict[str, Any] = {"identity": identity, "signing": signing, "recorder": recorder}
    if check_url(url) == "tcp":
        host, _, port = url[4:].rpartition(":")
        return TcpLink(host, int(port), connect_timeout_s=connect_timeout_s, **kw)
    return MavutilLink(url, **kw)
