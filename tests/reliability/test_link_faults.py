"""Link faults during real runs (companion subprocess, simulator over TCP on 127.0.0.1).

Each fault gets one run; the verdict comes from the simulator's own record in simulated time
(see scenarios.judge_end): the companion ended by itself with a documented exit code and its
JSON summary, the Q-table file loads, the rover never moved on a setpoint older than the
GUIDED timeout (+ braking) and is at rest at the end, and every new link began stopped.
"""

from __future__ import annotations

import pytest

from tests.reliability.scenarios import LINK_FAULTS, run_link_fault


@pytest.mark.parametrize("fault", list(LINK_FAULTS))
def test_run_under_link_fault_ends_safe(fault: str, tmp_path) -> None:
    run = run_link_fault(fault, tmp_path)
    assert run.safe, run.problems
    spec = LINK_FAULTS[fault]
    assert run.expected_end, (run.end_reason, run.detail)
    if spec["end"] == "update_limit":
        assert run.returncode == 0 and run.updates == 6
    else:
        assert run.returncode == 1  # ended cleanly, abnormal end documented as exit code 1
    if "corrupt_out" in spec.get("faults", {}):
        assert run.bad_frames > 0  # the corrupted frames were seen, counted and dropped
    if spec.get("cut") and spec.get("resume", True):
        assert run.reconnects == 1  # one resumed run (a flapped attempt is retried, not fatal)
    if spec.get("flaps"):
        assert run.backoff_s == [0.3, 0.6]  # the flapped attempt, then one after twice the wait
    if spec.get("cut") == "drive":
        assert run.moving_at_cut  # the link died while the rover was under way
