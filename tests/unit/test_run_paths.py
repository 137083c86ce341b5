"""A run's files are checked before anything is sent to the vehicle."""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import load_config
from companion.controller import run_mission
from companion.humaq import HuMAQ, load_humaq_config
from companion.link import VirtualLink
from companion.record import RunPathError, check_run_dir, check_table_path
from sitl.virtual import VirtualSitl


def _policy() -> HuMAQ:
    return HuMAQ(load_humaq_config({}), np.random.default_rng(0))


@pytest.mark.parametrize("where", ["table", "run_dir"])
def test_run_mission_refuses_unwritable_paths_before_sending_anything(tmp_path, where):
    link = VirtualLink(VirtualSitl("indoor", seed=1).connect())
    blocker = tmp_path / "file"
    blocker.write_text("x\n")
    table = tmp_path / "missing" / "q.npz" if where == "table" else tmp_path / "q.npz"
    run_dir = blocker / "run" if where == "run_dir" else tmp_path / "run"
    try:
        with pytest.raises(RunPathError):
            run_mission(link, load_config(), _policy(), run_dir, qtables_path=table)
        assert link.counters.sent == 0 and link.counters.received == 0
        assert not table.exists()
    finally:
        link.close()


def test_table_path_errors_say_what_was_expected(tmp_path):
    with pytest.raises(RunPathError, match="expected a file, found a directory"):
        check_table_path(tmp_path)
    with pytest.raises(RunPathError, match=r"directory .*nowhere does not exist"):
        check_table_path(tmp_path / "nowhere" / "q.npz")
    check_table_path(tmp_path / "q.npz")  # a new file in a writable directory is fine
    check_run_dir(tmp_path / "a" / "b")
    assert (tmp_path / "a" / "b").is_dir() and not list((tmp_path / "a" / "b").iterdir())
