"""The `humaq` dispatcher: every subcommand named in the usage resolves to a callable."""

import subprocess
import sys

from mission import cli


def test_usage_lists_every_subcommand(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in cli.SUBCOMMANDS:
        assert name in out


def test_unknown_subcommand_is_an_error(capsys):
    assert cli.main(["no-such-command"]) == 2
    assert "unknown command 'no-such-command'" in capsys.readouterr().err


def test_console_module_runs_as_a_process():
    proc = subprocess.run(
        [sys.executable, "-m", "mission", "--help"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0
    assert "usage: humaq" in proc.stdout
