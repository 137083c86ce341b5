"""`humaq mission list|show`: the embedded missions, and a user's file checked field by field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mission.cli.missions import main
from sitl.missions import list_missions

ROOT = Path(__file__).resolve().parents[2]


def test_list_names_every_embedded_mission(capsys) -> None:
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list_missions()
    assert main(["list", "--json"]) == 0
    first = json.loads(capsys.readouterr().out.splitlines()[0])
    assert {"name", "environment", "lamps", "goal", "limits", "start_to_lamp_m"} <= set(first)


def test_show_embedded_mission_text_and_json(capsys) -> None:
    assert main(["show", "indoor"]) == 0
    text = capsys.readouterr().out
    assert "mission      indoor" in text and "goal         light ≥" in text
    assert main(["show", "indoor", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["name"] == "indoor" and data["goal"]["radius_m"] > 0


def test_bad_user_mission_names_the_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "sitl" / "missions" / "indoor.toml").read_text().replace(
        "radius_m = 0.7 ", 'radius_m = "near" '))  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", "mission", "mission", "show", str(bad)],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert str(bad) in proc.stderr and "radius_m" in proc.stderr
