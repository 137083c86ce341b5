"""The MAVLink link: one small interface over every transport the companion runs on.

Modelled on python-can's Bus: `send(msg)`, `recv(timeout_s) -> msg | None`, `close()`.
Every backend shares one pymavlink `MAVLink` object (the companion's identity: vehicle
sysid, compid 191; sequence numbers; signing) and encodes and parses through mavwire, so
filtering (only the configured autopilot), signing, counters and the tlog hook behave the
same whether the bytes come from a TCP socket, a serial port, the in-process simulator or a
recorded log.

Backends implement three byte-level methods: `_write(data)`, `_read() -> bytes` (what is
ready now, b"" if nothing) and `_wait(timeout_s)` (block until bytes may be ready).
"""

from __future__ import annotations

import hashlib
import os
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

import mavwire

# pymavlink's message base class; pymavlink is untyped, so Any to the type checker
MAVLinkMessage: TypeAlias = mavlink.MAVLink_message

# MAVLink2 signing timestamps count 10 us units since 2015-01-01 (MAVLink signing spec).
_SIGNING_EPOCH_S = 1420070400
_SIGNING_TICKS_PER_S = 100_000
_READ_CHUNK = 65536
_SEQ_MOD = 256  # MAVLink's sequence number is one byte
_BAD_DATA = mavlink.MAVLink_bad_data  # junk, CRC errors, refused signatures
_UNKNOWN = mavlink.MAVLink_unknown  # a message id the dialect does not define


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
            None, srcSystem=self.identity.sysid, srcComponent=self.identity.compid
        )
        self.mav.robust_parsing = True  # junk and CRC errors become BAD_DATA, never exceptions
        self._parser = mavwire.Parser(self.mav)
        self._source = (self.identity.target_sysid, self.identity.target_compid)
        self._pending: deque[MAVLinkMessage] = deque()
        self._closed = False
        self._seen_badsig = 0
        if signing is not None:
            self._setup_signing(signing)

    # -- public interface -------------------------------------------------------------------

    def send(self, msg: MAVLinkMessage) -> None:
        """Encode `msg` with the companion identity (signed if configured) and send it."""
        mav = self.mav
        try:
            if self._closed:
                raise LinkLost("send on a closed link")
            if mav.signing.sign_outgoing:
                frame = msg.pack(mav)  # pymavlink signs (timestamp, link id, SHA-256)
            else:
                frame = mavwire.encode(msg, mav.seq, mav.srcSystem, mav.srcComponent)
            self._write(frame)
            mav.seq = (mav.seq + 1) % _SEQ_MOD
        except LinkLost as exc:
            exc.sending = msg.get_type()
            raise
        self.counters.sent += 1
        if self.recorder is not None:
            self.recorder.write_packet(frame)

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

    def _feed(self, data: bytes) -> None:
        """Parse one read: the autopilot's messages queue up for `recv` and go to the tlog;
        bad frames, unknown ids and other systems' messages are counted."""
        counters = self.counters
        counters.bytes_received += len(data)
        by_type, recorder, autopilot = counters.by_type, self.recorder, self._source
        for msg in self._parser.parse(data):
            header = msg.get_header()
            source = (header.srcSystem, header.srcComponent)
            if isinstance(msg, _BAD_DATA):
                self._count_bad(msg)
            elif isinstance(msg, _UNKNOWN):
                # a message id outside the dialect: nothing can use it, and one by_type and
                # telemetry-cache entry per garbage id would grow without bound
                counters.unknown_ignored += 1
            elif source != autopilot:
                counters.foreign_ignored += 1
                if msg.get_type() == "HEARTBEAT":  # says what is on the link instead
                    counters.foreign_heartbeats[source] = msg.type
            else:
                counters.received += 1
                mtype = msg.get_type()
                by_type[mtype] = by_type.get(mtype, 0) + 1
                if recorder is not None:
                    recorder.write_packet(bytes(msg.get_msgbuf()))
                self._pending.append(msg)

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
        mavwire.check_hash_first(self.mav)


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
        if not self._pending:
            self._poll()
        if not self._pending:
            self._wait(timeout_s)
            self._poll()
        return self._pending.popleft() if self._pending else None

    def _poll(self) -> None:
        """Parse what the transport has ready."""
        data = self._read()
        if data:
            self._feed(data)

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
