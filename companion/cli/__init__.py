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
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or not action.option_strings
            or default is None
            or default is False
            or default is argparse.SUPPRESS
        ):
            return action.help
        return f"{text} (default: %(default)s)"
