"""`humaq demo` end to end: simulator subprocess + companion over TCP, tables kept between demos."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

UPDATE_LINE = re.compile(r"#\d+ t=\d+\.\ds hdg \d+° ")  # the short per-update line


def demo(tmp: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mission", "demo", "--dir", str(tmp), "--speedup", "20",
         "--max-updates", "3", "--json", *extra],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip


def test_demo_runs_and_a_second_demo_continues_learning(tmp_path):
    first = demo(tmp_path)
    assert first.returncode == 0, first.stderr
    lines = first.stdout.strip().splitlines()
    summary = json.loads(lines[-1])
    assert summary["end_reason"] in ("update_limit", "goal")
    assert summary["updates"] >= 1
    assert "(fresh)" in lines[0]
    assert sum(1 for line in lines if UPDATE_LINE.match(line)) == summary["updates"]  # one each
    assert any(line.startswith("run ended:") and "run record:" in line for line in lines)
    assert Path(summary["run_dir"], "mavlink.tlog").stat().st_size > 0
    run_json = json.loads(Path(summary["run_dir"], "run.json").read_text())
    assert run_json["mission"] == "indoor"  # replay --plot draws it without --mission
    assert run_json["policy"]["kind"] == "humaq"
    assert (tmp_path / "qtables.npz").exists()

    assert run_json["policy"]["humaq"]["preset"] == "default"

    second = demo(tmp_path)
    assert second.returncode == 0, second.stderr
    assert "(continuing)" in second.stdout.splitlines()[0]

    # the paper's method, chosen on the command line, learns its own tables beside the default
    paper = demo(tmp_path, "--preset", "paper")
    assert paper.returncode == 0, paper.stderr
    assert "qtables-paper.npz (fresh)" in paper.stdout.splitlines()[0]
    summary = json.loads(paper.stdout.strip().splitlines()[-1])
    run_json = json.loads(Path(summary["run_dir"], "run.json").read_text())
    assert run_json["policy"]["humaq"]["preset"] == "paper"
    assert run_json["policy"]["humaq"]["rewards"]["light_gain"] == "moved_direction"
    assert (tmp_path / "qtables-paper.npz").exists()


def test_an_unknown_preset_is_refused_by_the_command_line(tmp_path):
    proc = demo(tmp_path, "--preset", "nope")
    assert proc.returncode == 2 and "--preset" in proc.stderr and "paper" in proc.stderr


def test_demo_unknown_mission_is_a_one_line_error(tmp_path):
    proc = demo(tmp_path, "--mission", "no_such_mission")
    assert proc.returncode == 2
    assert proc.stderr.startswith("humaq demo:") and proc.stderr.count("\n") == 1
