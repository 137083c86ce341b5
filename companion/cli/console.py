"""What a person sees of a companion run: log records for its events, one line per update.

Events (connected, preflight, link lost, the vehicle's STATUSTEXT) are `logging` records of
the `companion` logger on stderr: with a time and a level in a terminal; under systemd, whose
journal stamps every line itself, with a syslog priority prefix instead (`<4>` = warning), so
`journalctl -u humaq-companion -p warning` finds the warnings. Updates are lines on stdout,
short by default; `--verbose` adds the sweep per sector and the core's full description
(the run record's updates.jsonl holds all of it anyway).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import TextIO

from companion.humaq import describe_update
from companion.humaq.types import Observation, UpdateRecord

LOGGER = "companion"
LEVELS = ("debug", "info", "warning", "error")
DEFAULT_LEVEL = "info"
TERMINAL_FORMAT = "%(asctime)s %(levelname)s %(message)s"
TERMINAL_TIME = "%H:%M:%S"
# logging level -> syslog priority, which journald reads from a "<N>" line prefix
SYSLOG_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
                   logging.CRITICAL: 2}  # fmt: skip
# reward names as the short line shows them, in the order it shows them
REWARD_LABELS = {"goal": "goal", "obstacle": "obst", "hunger": "hunger"}


def add_output_arguments(p: argparse.ArgumentParser) -> None:
    """`--log-level` and `--verbose`, the same on every command that runs the companion."""
    p.add_argument(
        "--log-level", choices=LEVELS, default=DEFAULT_LEVEL, help="least severe event shown"
    )
    p.add_argument(
        "-v", "--verbose", action="store_true", help="per update also the sweep and decision"
    )


def under_journald(stream: TextIO) -> bool:
    """Whether `stream` is a journal stream: systemd sets JOURNAL_STREAM=DEVICE:INODE for it."""
    try:
        device, inode = (int(x) for x in os.environ.get("JOURNAL_STREAM", "").split(":"))
        st = os.fstat(stream.fileno())
    except (ValueError, OSError, AttributeError):  # unset, malformed, or not a real file
        return False
    return (st.st_dev, st.st_ino) == (device, inode)


class JournalFormatter(logging.Formatter):
    """The message after its syslog priority: journald adds the time, unit and process."""

    def format(self, record: logging.LogRecord) -> str:
        return f"<{SYSLOG_PRIORITY.get(record.levelno, 6)}>{super().format(record)}"


def setup_logging(level: str = DEFAULT_LEVEL, stream: TextIO | None = None) -> None:
    """Show the companion's events at `level` and above on `stream` (stderr)."""
    stream = sys.stderr if stream is None else stream
    handler = logging.StreamHandler(stream)
    journal = under_journald(stream)
    handler.setFormatter(
        JournalFormatter() if journal else logging.Formatter(TERMINAL_FORMAT, TERMINAL_TIME)
    )
    logger = logging.getLogger(LOGGER)
    logger.handlers[:] = [handler]
    logger.setLevel(level.upper())


def _action(rec: UpdateRecord) -> str:
    d = rec.decision
    if d.shutdown:
        why = "battery critical" if d.info.get("safety_floor") else "hunger"
        return f"SHUT DOWN ({why})"
    if d.sector is None:
        return "stand still"
    action = f"s{d.sector} speed {d.speed_level}"
    explored = (d.info.get("actions") or {}).get("explored", {})
    if any(explored.values()):
        action += " (explored " + ",".join(n for n, flag in explored.items() if flag) + ")"
    return action


def format_update(rec: UpdateRecord, obs: Observation) -> str:
    """One short line: the sweep the decision was made on (time, heading, battery, the
    brightest sector and the nearest range), the decision and the rewards that followed."""
    s = obs.sweep
    bright = max(range(len(s.light)), key=s.light.__getitem__)
    near = min(range(len(s.range_cm)), key=s.range_cm.__getitem__)
    batt = "?" if obs.battery_v is None else f"{obs.battery_v:.2f}V"
    named = [n for n in REWARD_LABELS if n in rec.rewards]
    named += [n for n in rec.rewards if n not in REWARD_LABELS]
    rewards = " ".join(f"{REWARD_LABELS.get(n, n)} {rec.rewards[n]:+.1f}" for n in named)
    return (
        f"#{rec.index} t={s.time_s:.1f}s hdg {round(s.heading_deg) % 360}° bat {batt} "
        f"light max {s.light[bright]:.0f}@s{bright} near {s.range_cm[near]:.0f}cm@s{near} "
        f"-> {_action(rec)} | r {rewards or 'none'}"
    )


def format_detail(rec: UpdateRecord, obs: Observation) -> str:
    """The `--verbose` second line: light and range per sector, then the core's states,
    proposals, the Modifier's rules and the rewards."""
    light, rng = (" ".join(f"{x:.0f}" for x in xs) for xs in (obs.sweep.light, obs.sweep.range_cm))
    return f"    light [{light}] range cm [{rng}] | {describe_update(rec)}"
