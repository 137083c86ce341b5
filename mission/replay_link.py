"""A companion `Link` whose far end is a recorded log.

`recv()` hands the controller the autopilot's recorded messages one at a time, in the order
the companion read them; `send()` encodes with the companion identity exactly like a live link
and keeps what was sent for comparison with the log. When the recording runs out the link
reports the loss of the vehicle (`ReplayEnded`, a `LinkLost`), which is how the recorded run
ended too if it was cut off.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from companion.link import Identity, Link, LinkLost, MAVLinkMessage
from mission.replay_verify import NOT_COMPARED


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
        self, incoming: Iterable[MAVLinkMessage], identity: Identity | None = None
    ) -> None:
        super().__init__(identity)
        self._incoming = iter(incoming)
        self.delivered = 0
        self.sent: list[SentMessage] = []
        self.commands_sent = 0  # sent messages other than the (wall-clock) HEARTBEAT

    def recv(self, timeout_s: float) -> MAVLinkMessage | None:
        """The next recorded message; the wait is irrelevant (the log is all there)."""
        msg = next(self._incoming, None)
        if msg is None:
            raise ReplayEnded(f"end of the recorded log after {self.delivered} messages")
        self.delivered += 1
        self.counters.received += 1
        return msg

    def send(self, msg: MAVLinkMessage) -> None:
        """Encode like a live link (sequence numbers, signing) and keep the message."""
        super().send(msg)
        self.sent.append(SentMessage(msg, self.delivered))
        if msg.get_type() not in NOT_COMPARED:
            self.commands_sent += 1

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
