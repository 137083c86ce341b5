"""One exit-code convention, quiet on a closed pipe, --version, defaults in help, and the
run's own files checked before the vehicle is touched. Real subprocesses throughout."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_S = 120


def humaq(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mission", *args],
        cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S,
    )  # fmt: skip


def test_version_and_exit_codes_in_the_top_level_help():
    proc = humaq("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("humaq ")
    usage = humaq("--help")
    assert usage.returncode == 0
    for code in ("0 ", "1 ", "2 ", "3 ", "130"):
        assert f"\n  {code}" in usage.stdout
    assert "check" in usage.stdout


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (("companion", "--help"), "(default: qtables.npz)"),
        (("replay", "--help"), "exit codes"),
        (("demo", "--help"), "(default: indoor)"),
        (("sitl", "--help"), "(default: tcp:127.0.0.1:5760)"),
        (("qtable", "show", "--help"), "(default: 20)"),
        (("check", "--help"), "exit codes"),
    ],
)
def test_help_shows_defaults_and_the_convention(args, shown):
    proc = humaq(*args)
    assert proc.returncode == 0, proc.stderr
    text = " ".join(proc.stdout.split())  # argparse wraps lines anywhere
    assert shown in text
    assert "(default: None)" not in text


@pytest.mark.parametrize("args", [("--help",), ("companion", "--help"), ("mission", "list")])
def test_a_closed_stdout_ends_quietly(args):
    """The reader goes away before the command writes (`humaq --help | head -0`)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission", *args],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    proc.stdout.close()  # before the interpreter has even started: every write finds EPIPE
    try:
        err = proc.stderr.read()
        code = proc.wait(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert code == 0
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_a_malformed_url_is_bad_input_not_a_missing_vehicle(tmp_path):
    proc = humaq("companion", "--connect", "bogus:xyz", "--run-dir", str(tmp_path / "r"))
    assert proc.returncode == 2
    assert "link URL 'bogus:xyz'" in proc.stderr and "expected tcp:HOST:PORT" in proc.stderr


def _refused_before_connecting(peer, qtables: Path, run_dir: Path) -> subprocess.CompletedProcess:
    """`humaq companion` ends with exit 2 and opens nothing, so nothing can be armed: the
    peer never sees a client."""
    proc = humaq("companion", "--connect", peer.url, "--qtables", str(qtables),
                 "--run-dir", str(run_dir))  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    with pytest.raises(RuntimeError, match="no client connected"):
        peer.wait_client(timeout_s=0.5)
    return proc


def test_an_unwritable_table_path_is_found_before_connecting(tcp_peer, tmp_path):
    qtables = tmp_path / "nodir" / "sub" / "q.npz"
    proc = _refused_before_connecting(tcp_peer(), qtables, tmp_path / "run")
    assert "nodir" in proc.stderr and "does not exist" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_a_run_directory_that_cannot_be_made_is_found_before_connecting(tcp_peer, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the run directory's parent should be\n")
    proc = _refused_before_connecting(tcp_peer(), tmp_path / "q.npz", blocker / "run")
    assert "run directory" in proc.stderr and "cannot create or write it" in proc.stderr


def test_a_damaged_carried_table_is_bad_input_with_the_way_back(tcp_peer, tmp_path):
    peer = tcp_peer()
    table = tmp_path / "q.npz"
    table.write_bytes(bytes(range(256)) * 2)
    proc = humaq("companion", "--connect", peer.url, "--qtables", str(table),
                 "--run-dir", str(tmp_path / "run"))  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "q.npz: damaged or not a Q-table file" in proc.stderr and "pickle" not in proc.stderr
    assert "move" in proc.stderr and "fresh seeded table" in proc.stderr


def test_sitl_json_follows_the_listening_line(sitl_server):
    server = sitl_server(extra_args=["--json"])
    info = json.loads(server.proc.stdout.readline())
    assert info == {"url": server.url, "mission": "indoor", "speedup": 10.0, "seed": 1}
    names = json.loads(humaq("sitl", "--list-missions", "--json").stdout.strip().splitlines()[-1])
    assert "indoor" in names["missions"]
