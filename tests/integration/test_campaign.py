"""Campaigns end to end: the CLI in a subprocess, worker-count and backend independence."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mission.campaign import CampaignPlan, default_settings, load_campaign_results, run_campaign
from mission.runner import RunResult

ROOT = Path(__file__).resolve().parents[2]


def _settings(max_updates: int) -> dict:
    s = default_settings()
    s["runner"]["companion"] = {"run": {"max_updates": max_updates}}
    return s


def _comparable(results: list[RunResult]) -> list[tuple]:
    return [
        (r.mission, r.method, r.trial, r.set_index, r.sim_seed, r.policy_seed, r.updates,
         r.sim_time_s, r.final_distance_m, r.reached_goal, tuple(sorted(r.q_changes.items())))
        for r in results
    ]  # fmt: skip


def _run_cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "mission", "campaign", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )


@pytest.mark.slow
def test_cli_small_campaign_with_json(tmp_path: Path) -> None:
    config = tmp_path / "short.toml"
    config.write_text("[runner]\nmax_sim_time_s = 120.0\n")
    out = tmp_path / "camp"
    proc = _run_cli("--mission", "indoor", "--sets", "2", "--trials", "2", "--method",
                    "humaq,phototaxis", "--out", str(out), "--config", str(config), "--json",
                    "--quiet")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    # the documented shape (--json help): one entry per mission × method, nothing repeated
    assert set(summary) == {"confidence", "reference", "report", "missions", "paired"}
    assert list(summary["missions"]) == ["indoor"]
    methods = summary["missions"]["indoor"]["methods"]
    assert list(methods) == ["humaq", "phototaxis"]
    for m in methods.values():
        for key in ("trials", "sets", "set_names", "update_limit", "updates_mean",
                    "updates_ci95", "updates_median", "censored_runs", "time_mean_s",
                    "success_rate", "success_ci", "last_over_first"):  # fmt: skip
            assert key in m
        assert (m["sets"], m["trials"], m["set_names"]) == (2, 2, ["A", "B"])
        assert len(m["updates_mean"]) == 2
    assert [(p["method"], p["set"]) for p in summary["paired"]] == [
        ("phototaxis", "A"),
        ("phototaxis", "B"),
    ]
    assert all(p["reference"] == "humaq" and p["n_pairs"] == 2 for p in summary["paired"])
    assert summary["report"] == str(out / "report.md")
    for method in ("humaq", "phototaxis"):
        for trial in range(2):
            for set_name in "AB":
                run = out / "indoor" / method / f"trial-{trial:03d}" / f"set-{set_name}"
                assert (run / "run.json").is_file() and (run / "updates.jsonl").is_file()
    report = (out / "report.md").read_text()
    assert "Table XIII" in report and "phototaxis" in report
    assert "## Paired comparison" in report and (out / "paired.csv").is_file()
    assert (out / "plots" / "fig10_indoor.png").is_file()


def test_cli_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    proc = _run_cli("--mission", "indoor", "--method", "nope", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert "--method: unknown method(s) ['nope']" in proc.stderr
    proc = _run_cli("--mission", "atlantis", "--out", str(tmp_path))
    assert proc.returncode == 2 and "atlantis" in proc.stderr
    proc = _run_cli("--mission", "indoor", "--trials", "0", "--out", str(tmp_path))
    assert proc.returncode == 2 and "--trials: expected an integer >= 1, got 0" in proc.stderr


@pytest.mark.slow
def test_two_workers_give_the_same_results_as_one(tmp_path: Path) -> None:
    common = dict(missions=("indoor",), methods=("humaq", "fresh"), sets=2, trials=2, seed=5,
                  settings=_settings(8))  # fmt: skip
    one = run_campaign(CampaignPlan(out_dir=tmp_path / "w1", workers=1, **common), progress=False)
    two = run_campaign(CampaignPlan(out_dir=tmp_path / "w2", workers=2, **common), progress=False)
    assert _comparable(one) == _comparable(two)
    # same seeds for every method: set A of humaq and fresh is the same run
    a = {(r.method, r.trial): r for r in one if r.set_index == 0}
    for t in range(2):
        assert _comparable([a[("humaq", t)]])[0][2:] == _comparable([a[("fresh", t)]])[0][2:]


@pytest.mark.ray
@pytest.mark.slow
@pytest.mark.timeout(600)  # starting Ray takes long on a loaded machine
def test_ray_backend_equals_local(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    common = dict(missions=("indoor",), methods=("humaq",), sets=2, trials=2, seed=9,
                  settings=_settings(6))  # fmt: skip
    local = run_campaign(CampaignPlan(out_dir=tmp_path / "local", **common), progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_campaign(
            CampaignPlan(out_dir=tmp_path / "ray", backend="ray", **common), progress=False
        )
    finally:
        ray.shutdown()
    assert _comparable(local) == _comparable(remote)


def test_resume_reuses_only_identical_finished_trials(tmp_path: Path) -> None:
    common = dict(missions=("indoor",), methods=("humaq",), sets=2, trials=2, seed=3,
                  out_dir=tmp_path)  # fmt: skip
    first = run_campaign(CampaignPlan(settings=_settings(3), **common), progress=False)
    trial_file = tmp_path / "indoor" / "humaq" / "trial-001" / "trial.json"
    assert trial_file.is_file()
    stamp = trial_file.stat().st_mtime_ns
    again = run_campaign(CampaignPlan(settings=_settings(3), resume=True, **common), progress=False)
    assert again == first and trial_file.stat().st_mtime_ns == stamp  # reused, not rerun
    (tmp_path / "indoor" / "humaq" / "results.jsonl").unlink()  # as if stopped before the end
    assert sorted(load_campaign_results(tmp_path), key=repr) == sorted(first, key=repr)
    changed = run_campaign(
        CampaignPlan(settings=_settings(4), resume=True, **common), progress=False
    )
    assert trial_file.stat().st_mtime_ns != stamp  # a different setting runs the trial again
    assert {r.updates for r in changed} == {4}


def test_preset_reaches_every_core_method_and_humaq_paper_keeps_its_own(tmp_path: Path) -> None:
    from mission.cli.campaign import _parser, _plan

    settings = default_settings()
    args = _parser(settings).parse_args(
        ["--mission", "indoor", "--method", "humaq,humaq_paper,fresh", "--out", str(tmp_path)]
    )
    plain = _plan(args, settings)
    assert plain.method_settings("humaq")["humaq"] == {}
    assert plain.method_settings("humaq_paper")["humaq"] == {"preset": "paper"}
    args.preset = "paper"
    paper = _plan(args, settings)
    for method in ("humaq", "fresh", "humaq_paper"):
        assert paper.method_settings(method)["humaq"]["preset"] == "paper"
    assert settings["core"] == {}  # the defaults are left as they were
    from mission.methods import build_policy

    policy = build_policy("humaq", paper.method_settings("humaq"), 0)
    assert policy.config.preset == "paper"
