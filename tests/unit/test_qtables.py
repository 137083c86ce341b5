"""Q-table files: exact round trip, backup, damage detection, survival of SIGKILL mid-save."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from companion.humaq.qtables import (
    HEADER_MEMBER,
    QTableDamagedError,
    QTableError,
    QTableMissingError,
    QTableSchemaError,
    backup_path,
    load_state,
    read_header,
    save_state,
)
from companion.humaq.tablediff import table_changes

PAPER = {"preset": "paper"}  # these tests check the paper's rules, not the default learner's


def policy_state(seed=0):
    return HuMAQ(load_humaq_config(PAPER), np.random.default_rng(seed)).state_dict()


def assert_same_state(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], dict):
            assert_same_state(a[key], b[key])
        elif isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype
            assert a[key].tobytes() == b[key].tobytes()  # bit for bit
        else:
            assert a[key] == b[key]


def test_round_trip_is_bit_exact_with_meta(tmp_path):
    path = tmp_path / "q.npz"
    state = policy_state()
    state["agents"]["goal"]["q"][0, 0] = 0.1 + 0.2  # a float with no short decimal form
    save_state(path, state, {"seed": 7, "run": np.int64(2)})
    loaded, meta = load_state(path)
    assert_same_state(state, loaded)
    assert meta == {"seed": 7, "run": 2}
    assert read_header(path)["version"] == 1


def test_previous_version_is_kept_as_backup(tmp_path):
    path = tmp_path / "q.npz"
    save_state(path, policy_state(1), {"v": 1})
    assert not backup_path(path).exists()
    save_state(path, policy_state(2), {"v": 2})
    assert load_state(path)[1] == {"v": 2}
    assert load_state(backup_path(path))[1] == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.npz", "q.npz.bak"]


def test_a_damaged_file_never_replaces_a_good_backup(tmp_path):
    path = tmp_path / "q.npz"
    save_state(path, policy_state(1), {"v": 1})
    save_state(path, policy_state(2), {"v": 2})
    path.write_bytes(b"junk")
    save_state(path, policy_state(3), {"v": 3})
    assert load_state(backup_path(path))[1] == {"v": 1}


def test_missing_file_is_its_own_error(tmp_path):
    with pytest.raises(QTableMissingError, match=r"q\.npz: no Q-table file") as info:
        load_state(tmp_path / "q.npz")
    assert isinstance(info.value, FileNotFoundError)


def test_truncated_file_is_damaged_and_the_error_names_the_backup(tmp_path):
    path = tmp_path / "q.npz"
    save_state(path, policy_state(1))
    save_state(path, policy_state(2))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(QTableDamagedError) as info:
        load_state(path)
    message = str(info.value)
    assert str(path) in message and "damaged" in message
    assert f"previous version is kept in {backup_path(path)}" in message


def test_flipped_byte_in_the_data_is_detected(tmp_path):
    path = tmp_path / "q.npz"
    save_state(path, policy_state())
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(QTableDamagedError, match="No backup exists"):
        load_state(path)


def _saved_members(tmp_path):
    """A saved table file and its archive members, to be altered and written back."""
    path = tmp_path / "q.npz"
    save_state(path, policy_state())
    with np.load(path) as archive:
        return path, {name: archive[name] for name in archive.files}


def test_checksum_catches_a_consistent_archive_with_altered_values(tmp_path):
    path, members = _saved_members(tmp_path)
    members["agents/goal/q"] = members["agents/goal/q"] + 1.0
    np.savez(path, **members)  # valid zip, valid CRCs, header unchanged
    with pytest.raises(QTableDamagedError, match="checksum mismatch"):
        load_state(path)


def test_other_version_is_a_schema_error(tmp_path):
    path, members = _saved_members(tmp_path)
    header = json.loads(str(members[HEADER_MEMBER][()]))
    header["version"] = 99
    members[HEADER_MEMBER] = np.array(json.dumps(header))
    np.savez(path, **members)
    with pytest.raises(QTableSchemaError, match="expected humaq-qtables version 1, got version 99"):
        load_state(path)


def test_foreign_npz_is_reported_as_such(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, a=np.zeros(3))
    with pytest.raises(QTableDamagedError, match="expected a '__header__' member, found"):
        load_state(path)


def test_saving_into_a_missing_directory_is_a_clear_error(tmp_path):
    with pytest.raises(QTableError, match=r"directory .*nowhere does not exist"):
        save_state(tmp_path / "nowhere" / "q.npz", policy_state())


def test_non_storable_values_are_rejected_before_writing(tmp_path):
    with pytest.raises(ValueError, match=r"meta\.when: cannot store a object"):
        save_state(tmp_path / "q.npz", policy_state(), {"when": object()})
    assert not any(tmp_path.iterdir())


def test_stale_temp_files_of_a_killed_writer_are_cleaned(tmp_path):
    path = tmp_path / "q.npz"
    (tmp_path / ".q.npz.abc123.tmp").write_bytes(b"partial")
    save_state(path, policy_state())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.npz"]


WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from companion.humaq.qtables import save_state
    path = sys.argv[1]
    for i in range(1, 100000):
        q = np.full((1024, 8), float(i))
        save_state(path, {"agents": {"goal": {"q": q}}, "i": i}, {"i": i})
        if i == 1:
            print("saved", flush=True)
    """
)


def test_sigkill_mid_save_leaves_the_old_or_the_new_version(tmp_path):
    path = tmp_path / "q.npz"
    rng = np.random.default_rng(0)
    for _ in range(6):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True
        )
        try:
            assert proc.stdout.readline() == "saved\n"
            # let it get somewhere into a later save, then kill without warning
            time.sleep(rng.uniform(0.0, 0.15))
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            proc.stdout.close()
        state, meta = load_state(path)  # never damaged, never a mix
        assert state["i"] == meta["i"]
        assert np.all(state["agents"]["goal"]["q"] == float(state["i"]))


def test_table_changes_count_increases_and_decreases_per_agent():
    initial = policy_state()
    final = {
        **initial,
        "agents": {n: {k: v.copy() for k, v in e.items()} for n, e in initial["agents"].items()},
    }
    final["agents"]["goal"]["q"][0, :3] += 5.0
    final["agents"]["goal"]["q"][1, 0] -= 5.0
    final["agents"]["goal"]["visits"][0, :3] += 1
    changes = table_changes(initial, final)
    assert (changes["goal"].increased, changes["goal"].decreased) == (3, 1)
    assert changes["goal"].total_changed == 4 and changes["goal"].visited == 3
    assert changes["obstacle"].total_changed == 0
    assert changes["goal"].unchanged == 1024 * 8 - 4
