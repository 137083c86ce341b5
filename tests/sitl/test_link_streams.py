"""Link's stream schedule (a heap of next-due times) must pick exactly the streams a plain
scan of every stream picks, in the same order, with the same next-due times: through
interval changes, stops, restarts, group rates, new message ids and stalls."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.config import load_config
from sitl.faults import FaultInjector
from sitl.link import STREAM_GROUPS, Link

TICK_S = 0.02
TICKS = 6000
SLACK_S = 1e-9
INTERVALS = (0.0, -1.0, 0.02, 0.05, 0.1, 1.0 / 3.0, 0.25, 1.0, 2.5)
RATES_HZ = (0.0, 1.0, 2.0, 4.0, 10.0, 50.0)
EXTRA_IDS = (mav.MAVLINK_MSG_ID_HOME_POSITION, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
CHANGE_CHANCE = 0.03
STALL_CHANCE = 0.002
STALL_TICKS = 150


def _scan(streams: dict[int, list[float]], now: float) -> tuple[list[int], float]:
    """The plain schedule: every stream looked at, in dict order (what Link did before)."""
    due = []
    soonest = float("inf")
    for msgid, entry in streams.items():
        interval, t = entry
        if interval <= 0.0:
            continue
        if now >= t - SLACK_S:
            due.append(msgid)
            t += interval
            if t <= now:
                t = now + interval
            entry[1] = t
        soonest = min(soonest, t)
    return due, soonest


def _requests(rng: random.Random, ids: list[int]) -> list[tuple[int, float]]:
    """One random client request as (message id, interval) pairs: a SET_MESSAGE_INTERVAL,
    or a REQUEST_DATA_STREAM's rate for a whole group (what Link.set_group_rate applies)."""
    if rng.random() < 0.5:
        return [(rng.choice([*ids, *EXTRA_IDS]), rng.choice(INTERVALS))]
    rate = rng.choice(RATES_HZ)
    group = rng.choice(list(STREAM_GROUPS.values()))
    return [(msgid, 1.0 / rate if rate > 0 else 0.0) for msgid in group]


def _plain_set(streams: dict[int, list[float]], msgid: int, interval: float, now: float) -> float:
    """The plain SET_MESSAGE_INTERVAL bookkeeping; returns the stream's next-due time."""
    entry = streams.setdefault(msgid, [0.0, now])
    entry[0] = interval
    entry[1] = now + interval if interval > 0 else now
    return entry[1]


@pytest.mark.parametrize("seed", range(4))
def test_schedule_equals_a_plain_scan(seed: int) -> None:
    rng = random.Random(seed)
    link = Link(0, 1, 1, 0.0, FaultInjector(load_config().faults, random.Random(0)), 1 << 20)
    plain = {msgid: list(entry) for msgid, entry in link.streams.items()}
    plain_next = link.next_stream_due
    tick = 0
    while tick < TICKS:
        tick += STALL_TICKS if rng.random() < STALL_CHANCE else 1
        now = tick * TICK_S
        while rng.random() < CHANGE_CHANCE:
            for msgid, interval in _requests(rng, list(plain)):
                link.set_interval(msgid, interval, now)
                plain_next = min(plain_next, _plain_set(plain, msgid, interval, now))
        assert link.next_stream_due == plain_next
        if now >= plain_next or rng.random() < 0.1:  # sometimes called when nothing is due
            want, soonest = _scan(plain, now) if now >= plain_next else ([], plain_next)
            assert link.due_streams(now) == want
            plain_next = soonest
            assert link.next_stream_due == plain_next
        assert link.streams == plain
        assert list(link.streams) == list(plain)
