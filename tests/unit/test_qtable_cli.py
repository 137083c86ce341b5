"""`humaq qtable show`: the Fig. 12-style table, summary, filters and clean errors."""

import json
import subprocess
import sys

import numpy as np

from companion.cli import qtable as qtable_cli
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from companion.humaq.qtables import save_state
from companion.humaq.states import goal_state

PAPER = {"preset": "paper"}  # these tests check the paper's rules, not the default learner's


def write_tables(tmp_path, arbiter="priority"):
    """An initial file and a final one where goal state (2,3,1,0) learned 'rotate 90 deg'."""
    p = HuMAQ(load_humaq_config({**PAPER, "arbiter": {"name": arbiter}}), np.random.default_rng(0))
    initial = tmp_path / "initial.npz"
    save_state(initial, p.state_dict(), {"seed": 0})
    state = p.state_dict()
    x = goal_state(2, 3, 1, 0)
    state["agents"]["goal"]["q"][x, 2] = 42.5
    state["agents"]["goal"]["q"][x, 5] = -17.25
    state["agents"]["goal"]["visits"][x, [2, 5]] = [3, 1]
    state["runs_completed"], state["updates_total"] = 1, 4
    final = tmp_path / "final.npz"
    save_state(final, state, {"seed": 0, "run": 0})
    return initial, final, x


def test_show_prints_decoded_states_actions_and_values(tmp_path, capsys):
    _, final, x = write_tables(tmp_path)
    assert qtable_cli.main(["show", str(final), "--agent", "goal", "--top", "1"]) == 0
    out = capsys.readouterr().out
    assert "arbiter priority" in out and "runs completed 1, updates 4" in out
    assert "Goal-seeking agent" in out and "Obstacle-avoidance" not in out
    row = next(line for line in out.splitlines() if line.strip().startswith(str(x)))
    assert "b=2 3 1 rep=0" in row and "42.50*" in row and "-17.25" in row
    assert "1 states visited, 2 entries updated, 4 updates" in out
    assert "(1 of 1024 states shown" in out
    header = next(line for line in out.splitlines() if "percepts" in line)
    assert "0deg" in header and "315deg" in header


def test_show_against_the_initial_table_counts_changes(tmp_path, capsys):
    initial, final, _ = write_tables(tmp_path)
    assert qtable_cli.main(["show", str(final), "--against", str(initial)]) == 0
    out = capsys.readouterr().out
    assert "value increased 1, decreased 1, total change 2" in out
    assert "Hunger agent" in out and "battery fine" in out


def test_show_joint_action_tables(tmp_path, capsys):
    _, final, _ = write_tables(tmp_path, arbiter="sum_q")
    assert qtable_cli.main(["show", str(final), "--agent", "obstacle", "--top", "2"]) == 0
    out = capsys.readouterr().out
    assert "250 states x 41 actions" in out and "deg/speed" in out


def test_bad_files_give_a_one_line_error_and_exit_2(tmp_path, capsys):
    assert qtable_cli.main(["show", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz: no Q-table file" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(range(256)) * 3)  # numpy would call this pickled data
    assert qtable_cli.main(["show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("humaq qtable: error:") and "Traceback" not in err
    assert "not a Q-table file: expected a NumPy .npz archive" in err and "768 bytes" in err
    assert "pickle" not in err and "delete" not in err


def test_a_damaged_archive_is_reported_without_advice_to_delete_it(tmp_path, capsys):
    _, final, _ = write_tables(tmp_path)
    data = bytearray(final.read_bytes())
    at = data.index(b"42.5" if b"42.5" in data else b"\x00\x00\x00\x00\x00@E@")
    data[at] ^= 0xFF  # a flipped bit inside the zip: numpy reads it, the checksum does not match
    final.write_bytes(bytes(data))
    code = qtable_cli.main(["show", str(final)])
    err = capsys.readouterr().err
    assert code == 2 and "final.npz" in err
    assert "delete" not in err and "Give a file the companion wrote" in err


def test_show_json_gives_the_summary_and_rows(tmp_path, capsys):
    initial, final, x = write_tables(tmp_path)
    args = ["show", str(final), "--agent", "goal", "--top", "1", "--against", str(initial)]
    assert qtable_cli.main([*args, "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["arbiter"] == "priority" and data["updates_total"] == 4
    goal = data["agents"]["goal"]
    assert list(data["agents"]) == ["goal"] and goal["states"] == 1024
    row = goal["rows"][0]
    assert row["state"] == x and row["percepts"] == "b=2 3 1 rep=0" and row["greedy"] == 2
    assert row["q"][2] == 42.5 and row["visits"] == 4
    assert goal["against"]["increased"] == 1 and goal["against"]["decreased"] == 1


def test_show_runs_as_a_subprocess_through_the_humaq_entry_point(tmp_path):
    _, final, _ = write_tables(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "mission", "qtable", "show", str(final), "--top", "3"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "b=2 3 1 rep=0" in proc.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "mission", "qtable", "show", str(tmp_path / "nope.npz")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "nope.npz" in bad.stderr


def test_show_default_preset_tables_with_clearance_classes(tmp_path, capsys):
    """The default learner's goal table has a clearance class per paper state (what
    `humaq demo` writes): each row says its class as well as b1 b2 b3 rep."""
    p = HuMAQ(load_humaq_config({}), np.random.default_rng(0))
    state = p.state_dict()
    q = state["agents"]["goal"]["q"]
    x = goal_state(2, 3, 1, 0) + 2 * 1024  # clearance class 2
    assert q.shape[0] > x
    q[x, 1] = 99.0
    state["agents"]["goal"]["visits"][x, 1] = 5
    final = tmp_path / "default.npz"
    save_state(final, state, {"seed": 0})
    assert qtable_cli.main(["show", str(final), "--agent", "goal", "--top", "1"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.strip().startswith(str(x)))
    assert "b=2 3 1 rep=0 c=2" in row and "99.00*" in row
    assert f"(1 of {q.shape[0]} states shown" in out and "c = the clearance class" in out
