"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as a vehicle without files answers it: at once.

Ground stations fetch parameters by FTP first (MAVProxy opens "@PARAM/param.pck") and fall
back to PARAM_REQUEST_LIST when the open fails. Unanswered, each waits for its timeout; a
NAK ends the attempt at once. The simulator has no filesystem, so every open, list, read or
write is refused as ArduPilot's GCS_FTP refuses a path that does not exist (NAK FailErrno,
errno ENOENT); session housekeeping (None, TerminateSession, ResetSessions) is acknowledged.
Payload layout and codes: libraries/GCS_MAVLink/GCS_FTP.h, mavlink.io/en/services/ftp.html.
"""

from __future__ import annotations

import errno
import struct

OP_NONE = 0
OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_ACK = 128
OP_NAK = 129
ERR_FAIL_ERRNO = 2
HOUSEKEEPING = frozenset({OP_NONE, OP_TERMINATE_SESSION, OP_RESET_SESSIONS})
PAYLOAD_LEN = 251
# seq (uint16), session, opcode, size, req_opcode, burst_complete, padding, offset (uint32)
_HEADER = struct.Struct("<HBBBBBxI")


def reply(payload: bytes) -> bytes | None:
    """The reply payload to one request payload; None for an ACK or NAK (nothing to say)."""
    seq, session, opcode, _size, _req, _burst, offset = _HEADER.unpack_from(bytes(payload))
    if opcode in (OP_ACK, OP_NAK):
        return None
    if opcode in HOUSEKEEPING:
        answer, data = OP_ACK, b""
    else:
        answer, data = OP_NAK, bytes((ERR_FAIL_ERRNO, errno.ENOENT))
    head = _HEADER.pack((seq + 1) & 0xFFFF, session, answer, len(data), opcode, 0, offset)
    return (head + data).ljust(PAYLOAD_LEN, b"\x00")
