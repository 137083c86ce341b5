"""The companion's console: the short per-update line, its --verbose detail, and log records
formatted for a terminal or for the journal."""

from __future__ import annotations

import logging
import os

from companion.cli.console import format_detail, format_update, setup_logging
from companion.humaq.types import Decision, Observation, Sweep, UpdateRecord

SWEEP = Sweep(
    light=(40.0, 344.0, 39.0, 38.0, 41.0, 39.0, 44.0, 42.0),
    range_cm=(255.0, 255.0, 247.0, 153.0, 153.0, 255.0, 155.0, 255.0),
    heading_deg=359.8,
    time_s=33.44,
)
OBS = Observation(SWEEP, battery_v=8.314, battery_low=False, battery_critical=False)


def record(decision: Decision) -> UpdateRecord:
    rewards = {"hunger": 0.1, "obstacle": 61.8, "goal": 95.2}
    return UpdateRecord(index=7, decision=decision, rewards=rewards, q_changes={})


def test_update_line_names_sweep_decision_and_rewards():
    info = {"actions": {"explored": {"goal": True, "obstacle": False}}}
    line = format_update(record(Decision(False, 1, 4, info)), OBS)
    assert line == (
        "#7 t=33.4s hdg 0° bat 8.31V light max 344@s1 near 153cm@s3 "
        "-> s1 speed 4 (explored goal) | r goal +95.2 obst +61.8 hunger +0.1"
    )


def test_update_line_for_shutdown_and_standing_still_and_unknown_battery():
    obs = Observation(SWEEP, None, True, True)
    shut = format_update(record(Decision(True, None, 0, {"safety_floor": True})), obs)
    assert "bat ?" in shut and "-> SHUT DOWN (battery critical) |" in shut
    assert "-> stand still |" in format_update(record(Decision(False, None, 0)), OBS)


def test_detail_line_has_every_sector():
    detail = format_detail(record(Decision(False, 1, 4)), OBS)
    assert "light [40 344 39 38 41 39 44 42]" in detail
    assert "range cm [255 255 247 153 153 255 155 255]" in detail


def test_log_records_in_a_terminal_and_in_the_journal(tmp_path, monkeypatch):
    log = logging.getLogger("companion.controller")
    path = tmp_path / "err.txt"
    with path.open("w") as stream:
        monkeypatch.delenv("JOURNAL_STREAM", raising=False)
        setup_logging("info", stream)
        log.info("in control: GUIDED, armed")
        log.debug("not shown at info")
        st = os.fstat(stream.fileno())
        monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
        setup_logging("debug", stream)
        log.warning("link lost: reconnect attempt 1/5 in 0.5 s")
        log.debug("shown at debug")
    first, second, third = path.read_text().splitlines()
    assert first.endswith(" INFO in control: GUIDED, armed") and first[2] == ":"
    assert second == "<4>link lost: reconnect attempt 1/5 in 0.5 s"
    assert third == "<7>shown at debug"
    logging.getLogger("companion").handlers[:] = [logging.NullHandler()]
    logging.getLogger("companion").setLevel(logging.NOTSET)
