"""The controller on the in-process simulator: determinism (replay's premise), link loss
with reconnect, SIGINT-style stop, and the user's Q-table file left alone when asked."""

from __future__ import annotations

import json

import numpy as np
import pytest

from companion.config import load_config, with_overrides
from companion.controller import GOAL, INTERRUPTED, LINK_LOST, UPDATE_LIMIT, run_mission
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ
from companion.link import VirtualLink
from sitl.virtual import VirtualSitl

# The controller under test, not the learner: the paper preset's slow untrained rover keeps a
# run going for the updates these tests need (the default learner reaches the lamp in ~6).
BASE = {
    "watchdog": {"stall_timeout_s": 0.0},
    "goal": {"light_threshold": 700.0},
    "humaq": {"preset": "paper"},
}


def config(**tables):
    return with_overrides(load_config(), {**BASE, **tables})


def policy(cfg):
    return HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(cfg.run.seed))


class Capture:
    """Records the companion's own packets (both directions go to the recorder)."""

    def __init__(self) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.parser = mavlink.MAVLink(None)
        self.sent: list[tuple[str, tuple]] = []

    def write_packet(self, data: bytes) -> None:
        msg = self.parser.decode(bytearray(data))
        if msg.get_srcComponent() == 191 and msg.get_type() != "HEARTBEAT":
            fields = tuple(getattr(msg, f) for f in msg.get_fieldnames())
            self.sent.append((msg.get_type(), fields))


def test_same_seed_same_messages_same_run(tmp_path):
    cfg = config(run={"max_updates": 12, "seed": 5})
    runs = []
    for name in ("a", "b"):
        cap = Capture()
        link = VirtualLink(VirtualSitl("indoor", seed=3).connect(), recorder=cap)
        summary = run_mission(link, cfg, policy(cfg), tmp_path / name)
        runs.append((summary, cap.sent, (tmp_path / name / "updates.jsonl").read_text()))
    (s1, sent1, up1), (s2, sent2, up2) = runs
    assert s1.end_reason == s2.end_reason == UPDATE_LIMIT
    assert s1.updates == s2.updates == 12
    assert sent1 == sent2  # every command and setpoint, in order, field for field
    assert up1 == up2
    assert json.loads((tmp_path / "a" / "run.json").read_text())["seed"] == 5


def test_indoor_goal_in_process_and_tables_saved(tmp_path):
    cfg = config(run={"max_updates": 200, "seed": 0})
    qfile = tmp_path / "q.npz"
    sim = VirtualSitl("indoor", seed=0)
    summary = run_mission(VirtualLink(sim.connect()), cfg, policy(cfg), tmp_path / "r",
                          qtables_path=qfile)  # fmt: skip
    assert summary.end_reason == GOAL and summary.reached_goal
    assert sim.truth().lamp_distance_m < 1.0
    assert sim.truth().mode == "HOLD"  # left stopped in HOLD
    assert qfile.exists() and summary.setpoint_timeouts == 0
    assert max(summary.sweep_s[1:]) <= 1.5


def test_link_loss_saves_then_reconnects_and_resumes(tmp_path, caplog):
    cfg = config(run={"max_updates": 8}, link={"reconnect": {"backoff_initial_s": 0.01}})
    sim = VirtualSitl("indoor", seed=1)
    links = []

    def reopen():
        link = VirtualLink(sim.connect())
        links.append(link)
        return link

    first = VirtualLink(sim.connect())
    losses = {"n": 0}

    def on_update(rec, obs):
        if rec.index == 3 and losses["n"] == 0:
            losses["n"] += 1
            first._transport.close()  # the link dies mid-run

    with caplog.at_level("INFO", logger="companion"):
        summary = run_mission(first, cfg, policy(cfg), tmp_path / "r", on_update=on_update,
                              link_factory=reopen)  # fmt: skip
    events = [(r.levelname, r.getMessage()) for r in caplog.records]
    assert ("INFO", "reconnected: resuming") in events, events
    assert any(level == "WARNING" and text.startswith("link lost:") for level, text in events)
    assert summary.end_reason == UPDATE_LIMIT and summary.updates == 8
    assert links, "no reconnect happened"


def test_link_loss_without_reconnect_ends_cleanly(tmp_path):
    cfg = config(run={"max_updates": 50}, link={"reconnect": {"enabled": False}})
    sim = VirtualSitl("indoor", seed=1, faults={"disconnect_after_s": 30.0})
    qfile = tmp_path / "q.npz"
    summary = run_mission(VirtualLink(sim.connect()), cfg, policy(cfg), tmp_path / "r",
                          qtables_path=qfile)  # fmt: skip
    assert summary.end_reason == LINK_LOST
    assert qfile.exists() and (tmp_path / "r" / "qtables_final.npz").exists()


def test_stop_request_ends_in_hold_and_replay_mode_leaves_user_tables_alone(tmp_path):
    cfg = config(run={"max_updates": 0})
    sim = VirtualSitl("indoor", seed=1)
    summary = run_mission(
        VirtualLink(sim.connect()), cfg, policy(cfg), tmp_path / "r",
        stop_requested=lambda: sim.time_s > 40.0,
    )  # fmt: skip
    assert summary.end_reason == INTERRUPTED
    assert sim.truth().mode == "HOLD"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no user Q-table written


def test_damaged_table_file_is_an_error_not_a_fresh_start(tmp_path):
    from companion.humaq.qtables import QTableError

    qfile = tmp_path / "q.npz"
    qfile.write_bytes(b"not a table")
    cfg = config()
    sim = VirtualSitl("indoor", seed=1)
    with pytest.raises(QTableError):
        run_mission(VirtualLink(sim.connect()), cfg, policy(cfg), tmp_path / "r",
                    qtables_path=qfile)  # fmt: skip
    assert qfile.read_bytes() == b"not a table"


def test_without_look_ahead_sweeps_alternate_through_the_run(tmp_path):
    cfg = config(run={"max_updates": 3}, motion={"look_ahead": False})
    cap = Capture()
    link = VirtualLink(VirtualSitl("indoor", seed=2).connect(), recorder=cap)
    run_mission(link, cfg, policy(cfg))
    pwms = [int(f[5]) for t, f in cap.sent if t == "COMMAND_LONG" and f[2] == 183]
    cal = list(cfg.head.pwm_us)
    # the head is parked at sector 0 before taking control, then the look sweep
    # (head.start_sweeps) and 4 sweeps (3 updates), never swinging back idle
    assert cfg.head.start_sweeps == 2
    assert pwms == [cal[0]] + cal + (cal[::-1] + cal) * 2
