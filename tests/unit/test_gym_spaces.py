"""HumaqRover-v0's action indices and sensor Box: every decision the controller carries out
has exactly one index, and every index is a decision."""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import load_config
from companion.humaq.types import N_SECTORS, Decision, Observation, Sweep
from mission.gym.spaces import ActionSet, SensorBounds

LEVELS = len(load_config().motion.speed_rpm)


@pytest.mark.parametrize("shutdown", [False, True])
def test_every_index_round_trips_through_the_controllers_decision(shutdown):
    actions = ActionSet(LEVELS, shutdown)
    assert actions.n == N_SECTORS * LEVELS + 1 + int(shutdown)
    for index in range(actions.n):
        c = actions.choice(index)
        decision = Decision(shutdown=c.shutdown, sector=c.sector, speed_level=c.speed_level)
        assert actions.index(decision) == index
    assert actions.choice(2 * LEVELS + 3).sector == 2
    assert actions.choice(2 * LEVELS + 3).speed_level == 3


def test_shutdown_without_the_action_stands_still_and_bad_input_is_named():
    actions = ActionSet(LEVELS, shutdown=False)
    assert actions.index(Decision(True, None, 0)) == actions.stand_still
    with pytest.raises(ValueError, match=r"action expected an integer in \[0, 40\], got -1"):
        actions.choice(-1)
    with pytest.raises(ValueError, match=r"speed level expected 0\.\.4, got 7"):
        actions.index(Decision(False, 1, 7))


def test_sensors_are_the_sweep_the_battery_and_the_heading_inside_the_box():
    bounds = SensorBounds.of(load_config())
    sweep = Sweep(tuple(float(10 * k) for k in range(8)), (255.0,) * 7 + (300.0,), 359.5, 12.0)
    values = bounds.sensors(Observation(sweep, None, False, False))
    assert values[:8].tolist() == list(sweep.light)
    assert values[15] == bounds.range_max_cm  # clipped to the sensor's range
    assert values[16] == 0.0 and values[17] == 359.5  # battery unknown -> 0
    assert values in bounds.box()
    assert values.dtype == np.float64
