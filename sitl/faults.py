"""Link fault injection: drop, delay, corrupt, outage and disconnect, on simulated time.

Faults act per packet on one link, with the link's own seeded generator, so a reliability
test that injects 20 % loss gets the same losses on every run with the same seed.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from sitl.config import FaultsSection


@dataclass
class FaultCounters:
    dropped_out: int = 0
    dropped_in: int = 0
    corrupted_out: int = 0
    corrupted_in: int = 0
    delayed: int = 0


class FaultInjector:
    """Decides the fate of each packet crossing one link."""

    def __init__(self, cfg: FaultsSection, rng: random.Random) -> None:
        self.rng = rng
        self.counters = FaultCounters()
        self.cfg = cfg

    @property
    def cfg(self) -> FaultsSection:
        return self._cfg

    @cfg.setter
    def cfg(self, cfg: FaultsSection) -> None:
        self._cfg = cfg
        # whether any fault is configured: without one every packet passes untouched
        self.active = bool(
            cfg.drop_out
            or cfg.drop_in
            or cfg.corrupt_out
            or cfg.corrupt_in
            or cfg.delay_s
            or cfg.disconnect_after_s
            or cfg.outage_s
        )

    def in_outage(self, now: float) -> bool:
        """Inside the configured outage window."""
        c = self.cfg
        return c.outage_s > 0.0 and c.outage_start_s <= now < c.outage_start_s + c.outage_s

    def should_disconnect(self, now: float, opened_at: float) -> bool:
        """Time for the injected disconnect of a link opened at `opened_at`."""
        c = self.cfg
        return c.disconnect_after_s > 0.0 and now - opened_at >= c.disconnect_after_s

    def outgoing(self, packet: bytes, now: float) -> tuple[float, bytes] | None:
        """(deliver_at, bytes) for a packet the simulator sends, or None if it is lost."""
        c = self.cfg
        if self.in_outage(now) or (c.drop_out and self.rng.random() < c.drop_out):
            self.counters.dropped_out += 1
            return None
        if c.corrupt_out and self.rng.random() < c.corrupt_out:
            self.counters.corrupted_out += 1
            buf = bytearray(packet)
            i = self.rng.randrange(1, len(buf))  # keep the start marker: the CRC must catch it
            buf[i] ^= 1 << self.rng.randrange(8)
            packet = bytes(buf)
        if c.delay_s:
            self.counters.delayed += 1
        return now + c.delay_s, packet

    def incoming(self, now: float) -> float | None:
        """Delivery time for a packet the client sent, or None if it is lost or corrupted."""
        c = self.cfg
        if self.in_outage(now) or (c.drop_in and self.rng.random() < c.drop_in):
            self.counters.dropped_in += 1
            return None
        if c.corrupt_in and self.rng.random() < c.corrupt_in:
            # a corrupted packet fails its CRC in the autopilot's parser: it is never seen
            self.counters.corrupted_in += 1
            return None
        if c.delay_s:
            self.counters.delayed += 1
        return now + c.delay_s
