"""`humaq replay` on real recorded runs: in-process (VirtualSitl + VirtualLink) and over TCP
against the simulator subprocess with the companion CLI as a second subprocess."""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import load_config, with_overrides
from companion.controller import run_mission
from companion.humaq import HuMAQ, load_humaq_config, save_state
from companion.link import VirtualLink
from mission.replay import ReplayError, replay_path
from mission.replay.tlog import TIMESTAMP_LEN, read_tlog
from sitl.missions import load_mission
from sitl.virtual import VirtualSitl

REPO = Path(__file__).resolve().parents[2]
MISSION = "indoor"
UPDATES = 5
SEED = 7


# the paper preset: its untrained rover explores by softmax and is far from the lamp for all
# the updates, so other tables and seeds decide differently (what-if)
PAPER = {"preset": "paper"}


def record_in_process(
    run_dir: Path, *, seed: int = SEED, updates: int = UPDATES, head: dict | None = None,
    name: str = MISSION, humaq: dict = PAPER,
) -> Path:  # fmt: skip
    """One companion run against the in-process simulator, recorded like `humaq companion`."""
    mission = load_mission(name)
    cfg = with_overrides(
        load_config(),
        {"run": {"seed": seed, "max_updates": updates},
         "goal": {"light_threshold": mission.goal.light_threshold},
         "head": head or {}, "humaq": humaq},
    )  # fmt: skip
    policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(cfg.run.seed))
    sitl = VirtualSitl(mission, seed=seed)
    link = VirtualLink(sitl.connect())
    try:
        summary = run_mission(link, cfg, policy, run_dir)
    finally:
        link.close()
    assert summary.updates == updates, summary
    return run_dir


@pytest.fixture(scope="module")
def virtual_run(tmp_path_factory) -> Path:
    return record_in_process(tmp_path_factory.mktemp("virtual") / "run")


@pytest.fixture(scope="module")
def tcp_run(tmp_path_factory) -> Path:
    """The companion CLI over TCP against `python -m sitl`, both real subprocesses."""
    from tests.conftest import start_sitl

    base = tmp_path_factory.mktemp("tcp")
    server = start_sitl(mission=MISSION, speedup=10.0, seed=SEED)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "companion", "--connect", server.url,
             "--run-dir", str(base / "run"), "--qtables", str(base / "q.npz"),
             "--max-updates", "3", "--seed", str(SEED), "--goal-threshold",
             str(load_mission(MISSION).goal.light_threshold), "--json"],
            cwd=REPO, capture_output=True, text=True, timeout=180,
        )  # fmt: skip
    finally:
        server.stop()
    assert proc.returncode == 0, proc.stderr
    return base / "run"


def _digest(run_dir: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(run_dir.iterdir())}


def test_verify_in_process_run_reproduces_everything(virtual_run):
    before = _digest(virtual_run)
    result = replay_path(virtual_run, verify=True)
    assert result.mismatches == []
    assert result.tables_identical is True
    assert result.updates == UPDATES
    assert result.commands_compared > UPDATES * 8  # at least the servo commands of each sweep
    recorded = [
        json.loads(line) for line in (virtual_run / "updates.jsonl").read_text().splitlines()
    ]
    assert [s.decision.sector for s in result.steps] == [r["decision"]["sector"] for r in recorded]
    assert [list(s.obs.sweep.light) for s in result.steps] == [
        r["sweep"]["light"] for r in recorded
    ]
    assert (
        result.summary.end_reason
        == json.loads((virtual_run / "run.json").read_text())["end_reason"]
    )
    assert _digest(virtual_run) == before  # nothing in the run directory was touched


@pytest.mark.slow
def test_verify_tcp_run_from_the_companion_cli(tcp_run):
    result = replay_path(tcp_run, verify=True)
    assert result.mismatches == []
    assert result.tables_identical is True
    assert result.updates == 3
    assert result.skipped_bytes == 0


def _rewrite_light(src: Path, dst: Path, t_from: float, t_to: float, delta: float) -> int:
    """Copy a tlog, adding `delta` to every LIGHT reading with vehicle time in (t_from, t_to]."""
    records, _ = read_tlog(src)
    data = src.read_bytes()
    out, changed = [], 0
    for i, rec in enumerate(records):
        end = records[i + 1].offset if i + 1 < len(records) else len(data)
        chunk = data[rec.offset : end]
        msg = rec.message
        if msg.get_type() == "NAMED_VALUE_FLOAT" and t_from < msg.time_boot_ms / 1000 <= t_to:
            enc = mavlink.MAVLink(None, srcSystem=rec.source[0], srcComponent=rec.source[1])
            enc.seq = msg.get_seq()
            new = mavlink.MAVLink_named_value_float_message(
                msg.time_boot_ms, b"LIGHT", min(1023.0, msg.value + delta)
            )
            chunk = struct.pack(">Q", rec.timestamp_us) + new.pack(enc)
            changed += 1
        out.append(chunk)
    dst.write_bytes(b"".join(out))
    return changed


def test_altered_log_reports_mismatches_with_the_update_number(virtual_run, tmp_path):
    altered = tmp_path / "altered"
    altered.mkdir()
    for p in virtual_run.iterdir():
        (altered / p.name).write_bytes(p.read_bytes())
    recorded = [
        json.loads(line) for line in (virtual_run / "updates.jsonl").read_text().splitlines()
    ]
    k = 3  # alter what the head saw during the sweep that opened update 3
    changed = _rewrite_light(
        virtual_run / "mavlink.tlog", altered / "mavlink.tlog",
        recorded[k - 2]["next_sweep"]["time_s"] - 1e-3 if k > 1 else 0.0,
        recorded[k - 1]["sweep"]["time_s"], 250.0,
    )  # fmt: skip
    assert changed > 0
    result = replay_path(altered, verify=True)
    assert result.mismatches, "an altered light reading must change what replay derives"
    assert min(m.update for m in result.mismatches) == k
    light = [m for m in result.mismatches if m.where == "sweep.light"]
    assert light and light[0].update == k
    assert light[0].recorded == recorded[k - 1]["sweep"]["light"]
    assert light[0].replayed != light[0].recorded
    assert result.tables_identical is False


def test_a_record_from_before_the_look_sweep_replays_with_none(tmp_path):
    """A config.toml written before head.start_sweeps existed ran one sweep before its first
    decision: replay rebuilds it so, and stays exact."""
    run = record_in_process(tmp_path / "run", head={"start_sweeps": 1})
    config = run / "config.toml"
    lines = config.read_text().splitlines(keepends=True)
    config.write_text("".join(line for line in lines if not line.startswith("start_sweeps")))
    result = replay_path(run, verify=True)
    assert result.mismatches == [] and result.tables_identical is True
    # the same config.toml beside the bare tlog is read as the record it is
    bare = replay_path(run / "mavlink.tlog", verify=True, config=config,
                       qtables=run / "qtables_initial.npz")  # fmt: skip
    assert bare.mismatches == [] and bare.commands_compared == result.commands_compared
    # a partial settings file beside a bare tlog gets today's defaults, the look sweep too
    partial = tmp_path / "partial.toml"
    partial.write_text(f"[run]\nseed = {SEED}\n")
    from mission.replay.inputs import resolve_inputs

    assert resolve_inputs(run / "mavlink.tlog", config_path=partial).config.head.start_sweeps == 2
    # the same record claiming today's default look sweep no longer matches its log
    config.write_text("".join(line.replace("= 1", "= 2") if line.startswith("start_sweeps")
                              else line for line in lines))  # fmt: skip
    assert replay_path(run, verify=True).mismatches


def test_a_default_night_run_replays_and_its_own_tables_change_nothing(tmp_path):
    """The default learner at night turns to the glimmer at its first decision, which it
    sees only against the look sweep: verify and a what-if with the run's own tables and
    settings both go through that sweep, so neither finds a difference."""
    run = record_in_process(tmp_path / "run", name="concrete_night", humaq={})
    first = json.loads((run / "updates.jsonl").read_text().splitlines()[0])
    assert first["decision"]["info"]["percepts"]["glimmer"] is not None
    result = replay_path(run, verify=True, qtables=run / "qtables_initial.npz")
    assert result.mismatches == [] and result.tables_identical is True
    assert len(result.looked) == 1 and result.what_if == []


def test_what_if_other_tables_and_same_tables(virtual_run, tmp_path):
    same = replay_path(virtual_run, qtables=virtual_run / "qtables_initial.npz")
    assert same.what_if == []  # the recorded tables and seed decide exactly as recorded
    assert same.what_if_updates == UPDATES
    cfg = load_config(virtual_run / "config.toml")
    other = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(12345))
    save_state(tmp_path / "other.npz", other.state_dict(), {"seed": 12345})
    result = replay_path(virtual_run, qtables=tmp_path / "other.npz")
    assert result.what_if, "a different random table must decide differently somewhere"
    diff = result.what_if[0]
    assert 1 <= diff.update <= UPDATES and diff.recorded != diff.alternative
    assert set(diff.recorded) == {"shutdown", "sector", "speed_level"}


def test_what_if_other_settings(virtual_run, tmp_path):
    alt = tmp_path / "alt.toml"
    alt.write_text('[humaq.exploration]\nstrategy = "softmax"\n')
    result = replay_path(virtual_run, config=alt)
    assert result.what_if is not None and result.what_if_updates == UPDATES


def test_truncated_run_log_replays_up_to_the_damage(virtual_run, tmp_path):
    cut = tmp_path / "cut"
    cut.mkdir()
    for p in virtual_run.iterdir():
        (cut / p.name).write_bytes(p.read_bytes())
    data = (virtual_run / "mavlink.tlog").read_bytes()
    records, _ = read_tlog(virtual_run / "mavlink.tlog")
    at = records[len(records) // 2].offset + TIMESTAMP_LEN + 5
    (cut / "mavlink.tlog").write_bytes(data[:at])
    result = replay_path(cut, verify=True)
    assert result.skipped_bytes == TIMESTAMP_LEN + 5
    assert result.damage[0].offset == records[len(records) // 2].offset
    assert result.summary.end_reason == "link_lost"
    assert 0 < result.updates < UPDATES
    # every command both sides have agrees; only the count differs at the cut (the log lost
    # the commands sent after the cut, replay lost the updates after it)
    assert not [m for m in result.mismatches if m.kind == "command"]
    updates = [m for m in result.mismatches if m.kind == "update"]
    assert [m.where for m in updates] == ["number of updates"]


def test_bare_tlog_gives_telemetry_and_sweeps(virtual_run, tmp_path):
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes((virtual_run / "mavlink.tlog").read_bytes())
    result = replay_path(tlog)
    assert result.mode == "telemetry" and result.updates == 0
    assert len(result.telemetry.sweeps) >= UPDATES
    assert result.telemetry.positions and result.telemetry.light
    assert result.telemetry.modes[-1][1] == "HOLD"
    with_config = replay_path(tlog, config=virtual_run / "config.toml",
                              qtables=virtual_run / "qtables_initial.npz")  # fmt: skip
    assert with_config.mode == "replay" and with_config.updates == UPDATES


def test_bad_inputs_are_clear_errors(tmp_path):
    with pytest.raises(ReplayError, match="no such run directory or tlog"):
        replay_path(tmp_path / "nowhere")
    with pytest.raises(ReplayError, match="not a run directory"):
        replay_path(tmp_path)
    (tmp_path / "notes.txt").write_text("not telemetry\n" * 50)
    with pytest.raises(ReplayError, match="not a tlog"):
        replay_path(tmp_path / "notes.txt")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mission", "replay", *args],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_cli_json_verify_and_plots(virtual_run, tmp_path):
    proc = _cli(str(virtual_run), "--verify", "--json", "--plot", str(tmp_path / "plots"),
                "--mission", MISSION)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("messages", "updates", "mismatches", "skipped_bytes", "messages_per_s"):
        assert key in summary
    assert summary["mismatches"] == 0 and summary["updates"] == UPDATES
    assert summary["messages"] > 1000 and summary["messages_per_s"] > 0
    assert "verify: OK" in proc.stdout
    for name in ("trajectory.png", "sweeps.png", "q_changes.png"):
        png = tmp_path / "plots" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_bad_input_is_one_line_without_traceback(tmp_path):
    proc = _cli(str(tmp_path / "missing-run"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "no such run directory or tlog" in proc.stderr
    (tmp_path / "x.tlog").write_bytes(b"\x00" * 100)
    proc = _cli(str(tmp_path / "x.tlog"))
    assert proc.returncode == 2 and "not a tlog" in proc.stderr and "Traceback" not in proc.stderr


def test_campaign_set_b_replays_after_set_a(tmp_path):
    """A campaign carries one policy (and its generator) from set A into set B: set B is
    reproduced once set A's replay hands its generator state on (`--after`)."""
    mission = load_mission(MISSION)
    cfg = with_overrides(
        load_config(),
        {"run": {"seed": SEED, "max_updates": 3},
         "goal": {"light_threshold": mission.goal.light_threshold},
         "humaq": {"preset": "paper"}},  # softmax: every decision depends on the generator
    )  # fmt: skip
    policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(SEED))
    for name in ("A", "B"):
        link = VirtualLink(VirtualSitl(mission, seed=SEED).connect())
        try:
            run_mission(link, cfg, policy, tmp_path / name)
        finally:
            link.close()
    set_a = replay_path(tmp_path / "A", verify=True)
    assert set_a.mismatches == []
    # a record from before run.json held the policy's generator state
    run_json = tmp_path / "B" / "run.json"
    old_style = json.loads(run_json.read_text())
    del old_style["policy"]
    run_json.write_text(json.dumps(old_style))
    alone = replay_path(tmp_path / "B", verify=True)
    assert alone.mismatches  # set A's exploration moved the generator on
    chained = replay_path(tmp_path / "B", verify=True, rng_state=set_a.rng_state_end)
    assert chained.mismatches == [] and chained.tables_identical is True
    proc = _cli(str(tmp_path / "B"), "--after", str(tmp_path / "A"), "--verify", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["mismatches"] == 0


# -- what the run record says about campaign runs: policy, mission, stop point ------------


def _campaign_sets(tmp_path: Path, sets: int, runner: dict | None = None) -> list:
    """Sets A.. of one campaign trial in this process: one policy carried from set to set
    through mission.runner.run_once, as mission.campaign.run_trial does."""
    from mission.campaign import default_settings
    from mission.methods import build_policy
    from mission.runner import run_once

    settings = default_settings()
    policy = build_policy("humaq", settings["methods"]["humaq"], SEED)
    runner = {**settings["runner"], "companion": {"run": {"max_updates": 3}}, **(runner or {})}
    return [
        run_once(
            mission=MISSION,
            method="humaq",
            policy=policy,
            run_index=s,
            sim_seed=SEED + s,
            policy_seed=SEED,
            run_dir=tmp_path / f"set-{'ABCDE'[s]}",
            settings=runner,
        )
        for s in range(sets)
    ]


def test_campaign_set_b_replays_on_its_own(tmp_path):
    """run.json holds the carried policy's configuration and generator state at the start of
    the set: set B is reproduced without replaying set A first."""
    set_a, set_b = _campaign_sets(tmp_path, 2)
    recorded = json.loads(Path(set_b.run_dir, "run.json").read_text())["policy"]
    assert recorded["kind"] == "humaq" and recorded["humaq"]["arbiter"]["name"] == "priority"
    first = json.loads(Path(set_a.run_dir, "run.json").read_text())["policy"]
    assert recorded["rng_state"] != first["rng_state"]  # set A's exploration moved it on
    result = replay_path(set_b.run_dir, verify=True)
    assert result.mismatches == [] and result.tables_identical is True
    assert result.updates == set_b.updates >= 1
    assert result.commands_compared > 0
    proc = _cli(set_b.run_dir, "--verify", "--json", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["mismatches"] == 0


def test_campaign_run_names_its_mission_for_the_plots(tmp_path):
    """`humaq replay --plot` draws the lamp and obstacles of the mission run.json names."""
    from mission.cli.replay import _mission

    (run,) = _campaign_sets(tmp_path, 1)
    run_dir = Path(run.run_dir)
    assert json.loads((run_dir / "run.json").read_text())["mission"] == MISSION
    assert _mission(None, run_dir) == load_mission(MISSION)
    proc = _cli(str(run_dir), "--quiet", "--plot", str(tmp_path / "named"))
    assert proc.returncode == 0, proc.stderr
    run_json = json.loads((run_dir / "run.json").read_text())
    del run_json["mission"]
    (run_dir / "run.json").write_text(json.dumps(run_json))
    proc = _cli(str(run_dir), "--quiet", "--plot", str(tmp_path / "unnamed"))
    assert proc.returncode == 0, proc.stderr
    drawn = (tmp_path / "named" / "trajectory.png").read_bytes()
    assert drawn[:8] == b"\x89PNG\r\n\x1a\n"
    assert drawn != (tmp_path / "unnamed" / "trajectory.png").read_bytes()


def test_time_limited_run_replays_to_its_stop(tmp_path):
    """A run the campaign's time limit stopped records where (stop_after_messages); replay
    stops at the same point and reproduces every command."""
    (run,) = _campaign_sets(
        tmp_path, 1, {"max_sim_time_s": 15.0, "companion": {"run": {"max_updates": 0}}}
    )
    assert run.end_reason == "time_limit", run
    summary = json.loads(Path(run.run_dir, "run.json").read_text())["summary"]
    assert summary["end_reason"] == "interrupted"
    assert isinstance(summary["stop_after_messages"], int) and summary["stop_after_messages"] > 0
    result = replay_path(run.run_dir, verify=True)
    assert result.summary.end_reason == "interrupted"
    assert result.mismatches == [] and result.tables_identical is True
    assert result.updates == run.updates
    assert not any("does not say when" in note for note in result.notes)


def test_reconnected_run_replays_across_the_link_loss(tmp_path):
    """The link dies mid-run and the companion reconnects: run.json's link_losses say where,
    and replay ends and reopens its link at the same points."""
    mission = load_mission(MISSION)
    cfg = with_overrides(
        load_config(),
        {"run": {"seed": SEED, "max_updates": 6},
         "head": {"start_sweeps": 1},  # so that this seed's run lasts past its link loss
         "goal": {"light_threshold": mission.goal.light_threshold},
         "watchdog": {"stall_timeout_s": 0.0},
         "link": {"reconnect": {"backoff_initial_s": 0.01}}},
    )  # fmt: skip
    policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(SEED))
    sim = VirtualSitl(mission, seed=SEED)
    links = [VirtualLink(sim.connect())]

    def reopen() -> VirtualLink:
        links.append(VirtualLink(sim.connect()))
        return links[-1]

    def on_update(rec, obs) -> None:
        if rec.index == 3 and len(links) == 1:
            links[0]._transport.close()  # the link dies mid-run

    try:
        summary = run_mission(links[0], cfg, policy, tmp_path / "run", on_update=on_update,
                              link_factory=reopen)  # fmt: skip
    finally:
        for link in links:
            link.close()
    assert summary.updates == 6 and len(links) == 2
    losses = json.loads((tmp_path / "run" / "run.json").read_text())["link_losses"]
    assert len(losses) == 1 and losses[0]["after_messages"] > 0
    result = replay_path(tmp_path / "run", verify=True)
    assert result.mismatches == [] and result.tables_identical is True
    assert result.updates == 6


def test_baseline_run_gives_telemetry_and_says_why(tmp_path):
    """A campaign baseline is not HuMAQ: run.json names it and replay, which rebuilds only
    HuMAQ, gives the telemetry and head sweeps instead of failing on its tables."""
    from mission.campaign import default_settings
    from mission.methods import build_policy
    from mission.runner import run_once

    settings = default_settings()
    run = run_once(
        mission=MISSION, method="phototaxis",
        policy=build_policy("phototaxis", settings["methods"]["phototaxis"], SEED),
        run_index=0, sim_seed=SEED, policy_seed=SEED, run_dir=tmp_path / "run",
        settings={**settings["runner"], "companion": {"run": {"max_updates": 2}}},
    )  # fmt: skip
    assert json.loads(Path(run.run_dir, "run.json").read_text())["policy"] == {"kind": "Phototaxis"}
    result = replay_path(run.run_dir, verify=True)
    assert result.mode == "telemetry" and result.updates == 0
    assert len(result.telemetry.sweeps) >= run.updates
    assert any("policy is Phototaxis" in note for note in result.notes), result.notes


def test_verify_on_a_bare_tlog_says_what_it_needs(virtual_run, tmp_path):
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes((virtual_run / "mavlink.tlog").read_bytes())
    with pytest.raises(ReplayError, match=r"--verify needs the run's configuration"):
        replay_path(tlog, verify=True)
    proc = _cli(str(tlog), "--verify")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "give the run directory" in proc.stderr and "--config FILE" in proc.stderr
    with_config = replay_path(tlog, verify=True, config=virtual_run / "config.toml",
                              qtables=virtual_run / "qtables_initial.npz")  # fmt: skip
    assert with_config.mode == "verify" and with_config.commands_compared > 0


def test_a_damaged_what_if_table_is_an_error_that_never_says_delete(virtual_run, tmp_path):
    damaged = tmp_path / "other.npz"
    damaged.write_bytes((virtual_run / "qtables_final.npz").read_bytes()[:300])  # truncated
    proc = _cli(str(virtual_run), "--qtables", str(damaged))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "other.npz: damaged or not a Q-table file" in proc.stderr and "300 bytes" in proc.stderr
    assert "delete" not in proc.stderr and "pickle" not in proc.stderr
