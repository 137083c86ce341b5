"""The `humaq` entry point: a thin dispatcher over each package's own command module.

Each subcommand lives with the package that owns it and is imported only when used, so
`humaq sitl` never loads the companion (beyond companion.cli, the shared exit codes)
and `humaq companion` never loads the simulator.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from importlib import metadata

from companion.cli import EXIT_BAD_INPUT, EXIT_CODES_HELP, EXIT_OK, HelpFormatter

DISTRIBUTION = "humaq-rover"  # pyproject.toml [project] name: where --version is read

# subcommand -> (module, function, one-line help). Each function takes argv (list[str]) and
# returns a process exit code.
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "sitl": ("sitl.cli", "main", "serve the simulated ArduPilot Rover over MAVLink"),
    "companion": ("companion.cli.run", "main", "one HuMAQ run against a vehicle (real or SITL)"),
    "qtable": ("companion.cli.qtable", "main", "inspect a Q-table file (show)"),
    "demo": ("mission.cli.demo", "main", "the main job: simulator + companion on the default"),
    "mission": ("mission.cli.missions", "main", "list / show embedded missions"),
    "campaign": ("mission.cli.campaign", "main", "gradual-learning campaigns and reports"),
    "replay": ("mission.cli.replay", "main", "mission log replay and verification"),
    "check": ("companion.cli.check", "main", "preflight of a vehicle before a mission"),
}


def command_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A subcommand's parser: the shared exit codes below its help, defaults in it."""
    return argparse.ArgumentParser(prog=prog, description=description, epilog=EXIT_CODES_HELP,
                                   formatter_class=HelpFormatter)  # fmt: skip


def _usage() -> str:
    lines = ["usage: humaq COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, _, help_) in SUBCOMMANDS.items()]
    lines += ["", "Run `humaq COMMAND --help` for a command's options; `humaq --version`."]
    lines += ["", EXIT_CODES_HELP]
    return "\n".join(lines)


def version() -> str:
    """The installed distribution's version (a source tree that was never installed says so)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    """Dispatch; a reader that closes stdout early (`| head`) ends the command quietly."""
    try:
        code = _dispatch(list(sys.argv[1:] if argv is None else argv))
        sys.stdout.flush()
    except BrokenPipeError:
        # nobody reads any more: point stdout at /dev/null so the interpreter's last flush
        # has nowhere to fail, and end as if done (the reader chose to stop)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_OK
    return code


def _dispatch(args: list[str]) -> int:
    if not args or args[0] in {"-h", "--help", "help"}:
        print(_usage())
        return EXIT_OK if args else EXIT_BAD_INPUT
    if args[0] in {"-V", "--version"}:
        print(f"humaq {version()}")
        return EXIT_OK
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"humaq: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return EXIT_BAD_INPUT
    module_name, func_name, _ = SUBCOMMANDS[name]
    func = getattr(importlib.import_module(module_name), func_name)
    try:
        return int(func(rest) or 0)
    except SystemExit as exc:  # argparse: --help (0) and bad arguments (2), flushed by main
        if exc.code is None:
            return EXIT_OK
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
