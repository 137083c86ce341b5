"""Nobody gets in: other systems on the link, MAVLink2 signing, the pilot's authority."""

from __future__ import annotations

import pytest

from tests.reliability.security import PILOT_CASES, intruders, pilot_takes_over, signing


def test_other_systems_packets_are_ignored_counted_and_change_nothing(tmp_path) -> None:
    run = intruders(tmp_path)
    assert run.safe, run.problems
    assert run.injected > 0 and run.ignored == run.injected  # every one, exactly
    assert run.end_reason == "update_limit" and run.updates == 6


def test_signing_a_wrong_key_gets_nothing_done(tmp_path) -> None:
    res = signing(tmp_path)
    assert res.safe, res.problems
    assert res.right_key_ok
    assert res.spoofed_injected > 0 and res.spoofed_rejected >= res.spoofed_injected
    assert res.wrong_key_returncode == res.unsigned_returncode == 3
    assert res.commands_from_wrong_keys == 0 and res.sim_rejected > 0
    assert not res.gcs_wrong_key_changed_mode


@pytest.mark.parametrize("case", PILOT_CASES)
def test_pilot_mode_change_stops_the_companion_and_it_retakes_only_if_configured(
    case: str, tmp_path
) -> None:
    run = pilot_takes_over(case, tmp_path)
    assert run.safe, run.problems
    assert run.retook_guided == case.endswith("retake_guided=true")
    assert run.late_setpoints == 0
