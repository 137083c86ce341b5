"""The README's gym examples, run as a user runs them (subprocesses, real files)."""

from __future__ import annotations

import csv
import importlib.util
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from mission.gym.examples import ExampleConfigError, load_example_config

REPO = Path(__file__).resolve().parents[2]
RUN_TIMEOUT_S = 300
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SMALL = """
[compare]
trials = 1
episodes = 2
methods = ["humaq", "phototaxis"]
sets = 2
[sb3]
timesteps = 64
episodes = 1
"""


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", module, *args], cwd=REPO, capture_output=True, text=True,
        timeout=RUN_TIMEOUT_S,
    )  # fmt: skip


def _run_small(module: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """The example with SMALL's settings, writing to tmp_path/out; it must succeed."""
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    proc = _run(module, "--out", str(tmp_path / "out"), "--config", str(config))
    assert proc.returncode == 0, proc.stderr
    return proc


def test_compare_example_trains_the_q_learner_beside_humaqs_sets(tmp_path):
    proc = _run_small("mission.gym.examples.compare", tmp_path)
    with (tmp_path / "out" / "updates.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert Counter(r["agent"] for r in rows) == {"tabular Q": 2, "humaq": 2, "phototaxis": 2}
    assert all(int(r["updates"]) >= 1 for r in rows)
    assert (tmp_path / "out" / "updates.png").read_bytes()[:8] == PNG_MAGIC
    assert "mean updates per episode (indoor)" in proc.stdout


@pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is not None,
    reason="stable-baselines3 is installed: the skip path cannot be exercised",
)
def test_sb3_example_without_the_extra_says_how_to_get_it_and_exits_0(tmp_path):
    proc = _run("mission.gym.examples.sb3", "--out", str(tmp_path / "out"))
    assert proc.returncode == 0
    assert "stable-baselines3 is not installed" in proc.stderr
    assert "humaq-rover[rl]" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None,
    reason="needs the [rl] extra (stable-baselines3)",
)
def test_sb3_example_trains_and_plots_when_the_extra_is_installed(tmp_path):
    _run_small("mission.gym.examples.sb3", tmp_path)
    assert (tmp_path / "out" / "updates.png").read_bytes()[:8] == PNG_MAGIC


def test_example_settings_reject_unknown_keys(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[q_learning]\nlambda = 0.5\n")
    with pytest.raises(
        ExampleConfigError, match=r"q_learning\.lambda: unknown key \(known: alpha, gamma, "
    ):
        load_example_config(bad)
    assert load_example_config()["compare"]["mission"] == "indoor"
