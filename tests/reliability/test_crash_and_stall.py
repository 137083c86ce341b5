"""Crash safety (SIGKILL during table saves and during real runs) and the stall watchdog."""

from __future__ import annotations

import pytest

from tests.reliability.scenarios import (
    STALLS,
    damaged_table_error,
    kill_companion_runs,
    kill_table_saves,
    watchdog_stall,
)


def test_sigkill_during_table_saves_never_loses_or_mixes_a_table(tmp_path) -> None:
    res = kill_table_saves(tmp_path, kills=60, seed=0)
    assert res.problems == []
    assert res.tables_lost == res.mixed == res.backup_bad == 0
    assert res.mid_write > 0  # some kills did land inside a write (a temp file was left)


def test_sigkill_of_real_runs_leaves_tables_and_record_intact(tmp_path) -> None:
    res = kill_companion_runs(tmp_path, kills=4, seed=0)
    assert res.problems == []
    assert res.tables_lost == res.records_damaged == 0
    assert res.final_run_ok  # the next run starts from what the killed ones left


def test_damaged_table_names_the_file_and_the_backup(tmp_path) -> None:
    code, err = damaged_table_error(tmp_path)
    qfile = tmp_path / "qtables.npz"
    assert code == 2  # bad input, before anything is commanded
    assert f"{qfile}: damaged Q-table file" in err
    assert f"{qfile}.bak" in err and "Traceback" not in err


@pytest.mark.parametrize("kind", STALLS)
def test_stalled_loop_goes_silent_and_the_autopilot_stops_the_rover(kind: str, tmp_path) -> None:
    run = watchdog_stall(kind, tmp_path)
    assert run.safe, run.problems
    assert run.heartbeats_before > 0 and run.heartbeats_after == 0
    assert run.setpoints_after == 0
    if kind == STALLS[0]:
        assert run.moving_at_stall  # the stall hit while the rover was under way
