"""A companion `Link` whose far end is a recorded log.

`recv()` hands the controller the autopilot's recorded messages one at a time, in the order
the companion read them; `send()` encodes with the companion identity exactly like a live link
and keeps what was sent for comparison with the log. When the recording runs out the link
reports the loss of the vehicle (`ReplayEnded`, a `LinkLost`), which is how the recorded run
ended too if it was cut off.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from typing import Any

from companion.link import Identity, Link, LinkError, LinkLost, MAVLinkMessage
from mission.replay.verify import NOT_COMPARED


class ReplayEnded(LinkLost):
    """Every recorded incoming message has been delivered."""


class ReplayLink(Link):
    """A Link over recorded incoming messages; see the module docstring."""

    def __init__(
        self,
        incoming: Iterable[MAVLinkMessage],
        identity: Identity | None = None,
        link_losses: Sequence[dict[str, Any]] = (),
    ) -> None:
        """`link_losses`: run.json's record of where the recorded links ended and which
        reopens failed, in order; the replay ends and reopens its link at the same points."""
        super().__init__(identity)
        self._incoming = iter(incoming)
        self.delivered = 0  # position in the log (messages handed out or skipped)
        self.sent: list[MAVLinkMessage] = []  # what the replayed controller sent, in order
        self.commands_sent = 0  # sent messages other than the (wall-clock) HEARTBEAT
        self._losses = deque(link_losses)
        self._down = False

    def recv(self, timeout_s: float) -> MAVLinkMessage | None:
        """The next recorded message; the wait is irrelevant (the log is all there)."""
        self._check_loss(on_send=False)
        msg = next(self._incoming, None)
        if msg is None:
            raise ReplayEnded(f"end of the recorded log after {self.delivered} messages")
        self.delivered += 1
        self.counters.received += 1
        return msg

    def _check_loss(self, *, on_send: bool) -> None:
        """Raise LinkLost where the recorded link was found gone: at a receive once the
        recorded position is reached, or at the send that found it (run.json `on_send`)."""
        if self._down:
            raise LinkLost("replay: the recorded link is down")
        if not self._losses or self.delivered < self._losses[0].get("after_messages", math.inf):
            return
        if on_send and not self._losses[0].get("on_send"):
            return  # the recorded sends at this point went out; the receive found the loss
        end = self._losses.popleft()
        self._down = True
        # queued by the recorded link but never handed out: in the log, not to be delivered
        for _ in range(int(end.get("skipped", 0))):
            if next(self._incoming, None) is None:
                break
            self.delivered += 1
        raise LinkLost(f"replay: the recorded link was lost after {end['after_messages']} messages")

    def send(self, msg: MAVLinkMessage) -> None:
        """Encode like a live link (sequence numbers, signing) and keep the message."""
        self._check_loss(on_send=True)
        super().send(msg)
        self.sent.append(msg)
        if msg.get_type() not in NOT_COMPARED:
            self.commands_sent += 1

    # nothing is on the other end: the captured message is the record
    def _write(self, data: bytes) -> None: ...
    def _wait(self, timeout_s: float) -> None: ...
    def _close(self) -> None: ...
    def _read(self) -> bytes:
        return b""

    def reopen(self) -> Link:
        """The controller's link_factory for a run that reconnected: this same link (one
        stream of recorded messages, one list of sent commands; counters carry on) comes back
        up, or the reopen fails where the recorded one failed."""
        if not self._down:
            raise ReplayEnded("replay: the recorded run did not reconnect here")
        if self._losses and self._losses[0].get("open_failed"):
            self._losses.popleft()
            raise LinkError("replay: the recorded reconnect attempt failed to open here")
        self._down = False
        self._closed = False
        return self
