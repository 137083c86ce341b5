"""What every `humaq` command shares: one exit-code convention and help that shows defaults.

The convention is EXIT_CODES_HELP below (printed by `humaq --help`, every command's --help
and the README). A closed stdout (`humaq ... | head`) ends a command quietly (mission.cli).
"""

from __future__ import annotations

import argparse

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_NO_VEHICLE = 3
EXIT_INTERRUPTED = 130

EXIT_CODES_HELP = """\
exit codes (every humaq command):
  0    done: the run completed, the check passed, the output was printed
  1    it ran and the outcome is a failure: a run ended abnormally (loss of control,
       link lost, watchdog), replay --verify found mismatches
  2    bad input: arguments, configuration, mission, Q-table or log files
  3    no usable vehicle: cannot connect, or the preflight / `humaq check` found it
       not ready (the message says what to fix)
  130  interrupted (SIGINT/SIGTERM)"""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs as written, and every option's default in its help (options
    without one, and flags, say nothing: '(default: None)' tells the reader nothing)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        says_nothing = any(action.default is x for x in (None, False, argparse.SUPPRESS))
        if says_nothing or not action.option_strings or "%(default)" in (action.help or ""):
            return action.help
        return f"{action.help or ''} (default: %(default)s)"


def command_parser(prog: str, description: str, notes: str = "") -> argparse.ArgumentParser:
    """A command's parser: `notes` (the module docstring's body) and the exit codes below
    the options."""
    return argparse.ArgumentParser(
        prog=prog,
        description=description,
        epilog=f"{notes}\n{EXIT_CODES_HELP}" if notes else EXIT_CODES_HELP,
        formatter_class=HelpFormatter,
    )


def add_vehicle_arguments(p: argparse.ArgumentParser) -> None:
    """`--connect URL` and `--config FILE`: which vehicle, and the companion's settings."""
    p.add_argument(
        "--connect",
        metavar="URL",
        help="tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or a serial DEVICE,BAUD "
        "(e.g. /dev/ttyAMA0,921600) (default: [link] url of the config, tcp:127.0.0.1:5760)",
    )
    p.add_argument("--config", metavar="FILE", help="TOML overlaying companion/defaults.toml")
