"""A companion `Link` whose far end is a recorded log.

`recv()` hands the controller the autopilot's recorded messages one at a time, in the order
the companion read them; `send()` encodes with the companion identity exactly like a live link
and keeps what was sent for comparison with the log. When the recording runs out the link
reports the loss of the vehicle (`ReplayEnded`, a `LinkLost`), which is how the recorded run
ended too if it was cut off.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from companion.link import Identity, Link, LinkLost, MAVLinkMessage


class ReplayEnded(LinkLost):
    """Every recorded incoming message has been delivered."""


@dataclass(frozen=True)
class SentMessage:
    """One message the replayed controller sent."""

    msg: MAVLinkMessage
    after_incoming: int  # how many recorded incoming messages had been delivered before it


class ReplayLink(Link):
    """A Link over recorded incoming messages; see the module docstring."""

    def __init__(
        self, incoming: Sequence[MAVLinkMessage], identity: Identity | None = None
    ) -> None:
        super().__init__(identity)
        self._incoming = incoming
        self.delivered = 0
        self.sent: list[SentMessage] = []

    def recv(self, timeout_s: float) -> MAVLinkMessage | None:
        """The next recorded message; the wait is irrelevant (the log is all there)."""
        if self.delivered >= len(self._incoming):
            raise ReplayEnded(f"end of the recorded log after {self.delivered} messages")
        msg = self._incoming[self.delivered]
        self.delivered += 1
        counters = self.counters
        counters.received += 1
        counters.bytes_received += len(msg.get_msgbuf())
        mtype = msg.get_type()
        counters.by_type[mtype] = counters.by_type.get(mtype, 0) + 1
        return msg

    def send(self, msg: MAVLinkMessage) -> None:
        """Encode like a live link (sequence numbers, signing) and keep the message."""
        super().send(msg)
        self.sent.append(SentMessage(msg, self.delivered))

    @property
    def remaining(self) -> int:
        return len(self._incoming) - self.delivered

    def _write(self, data: bytes) -> None:
        pass  # nothing is on the other end: the captured message is the record

    def _read(self) -> bytes:
        return b""

    def _wait(self, timeout_s: float) -> None:
        pass

    def _close(self) -> None:
        pass


def reopen_refused(*_args: Any, **_kwargs: Any) -> Link:
    """A link factory for replay: a recorded vehicle cannot be reconnected to."""
    raise ReplayEnded("replay: the recorded vehicle cannot be reconnected")
