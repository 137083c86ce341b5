"""The `humaq` entry point: a thin dispatcher over each package's own command module.

Each subcommand lives with the package that owns it and is imported only when used, so
`humaq sitl` never loads the companion and `humaq companion` never loads the simulator.
"""

from __future__ import annotations

import importlib
import sys

# subcommand -> (module, function, one-line help). Each function takes argv (list[str]) and
# returns a process exit code.
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "sitl": ("sitl.cli", "main", "serve the simulated ArduPilot Rover over MAVLink"),
    "companion": ("companion.cli", "main", "one HuMAQ run against a vehicle (real or SITL)"),
    "qtable": ("companion.qtable_cli", "main", "inspect a Q-table file (show)"),
    "demo": ("mission.demo", "main", "the main job: simulator + companion on the default"),
    "mission": ("mission.missions_cli", "main", "list / show embedded missions"),
    "campaign": ("mission.campaign_cli", "main", "gradual-learning campaigns and reports"),
    "replay": ("mission.replay_cli", "main", "mission log replay and verification"),
}


def _usage() -> str:
    lines = ["usage: humaq COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, _, help_) in SUBCOMMANDS.items()]
    lines += ["", "Run `humaq COMMAND --help` for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help", "help"}:
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"humaq: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, func_name, _ = SUBCOMMANDS[name]
    func = getattr(importlib.import_module(module_name), func_name)
    return int(func(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
