"""`humaq demo`: the simulator and the companion on the embedded default mission, over TCP.

Starts `python -m sitl` on a free local port at a speedup, runs one companion run against it
exactly as against a real rover (same CLI path, same TCP link), prints one line per update,
then the summary and where the run record is. The Q-tables live in ./runs/demo/ so a second
demo continues learning where the first stopped. The simulator is always stopped.
"""

from __future__ import annotations

import argparse
import os
import re
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

from companion.cli import command_parser
from companion.cli import run as companion_cli
from companion.cli.console import add_output_arguments, setup_logging
from companion.config import ConfigError, load_config, with_overrides
from companion.humaq.config import DEFAULT_PRESET
from mission.runner import mission_ref
from sitl.missions import MissionError, load_mission

LISTENING = re.compile(r"^humaq-sitl listening (tcp:\S+:\d+) ")
DEFAULT_MISSION = "indoor"
DEFAULT_SPEEDUP = 10.0
DEFAULT_DIR = Path("runs") / "demo"
SITL_START_TIMEOUT_S = 30.0
SITL_STOP_TIMEOUT_S = 10.0


class SitlProcess:
    """`python -m sitl` as a child process; `url` once it listens; `stop()` always works."""

    def __init__(self, mission: str, speedup: float, seed: int) -> None:
        self.args = [
            sys.executable, "-m", "sitl", "--listen", "tcp:127.0.0.1:0", "--mission", mission,
            "--speedup", str(speedup), "--seed", str(seed),
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            self.args,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.url = self._wait_listening()

    def _wait_listening(self) -> str:
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            deadline = time.monotonic() + SITL_START_TIMEOUT_S
            while time.monotonic() < deadline and self.proc.poll() is None:
                if sel.select(timeout=0.5):
                    m = LISTENING.match(self.proc.stdout.readline().strip())
                    if m:
                        return m.group(1)
        ended = self.proc.poll() is not None
        err = self.stop().strip().splitlines()[-1:]
        what = "exited" if ended else f"did not start listening within {SITL_START_TIMEOUT_S} s"
        raise RuntimeError(f"the simulator {what}" + (f": {err[0]}" if err else ""))

    def stop(self) -> str:
        """SIGTERM (then kill) unless it already ended; returns what it wrote to stderr."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.communicate(timeout=SITL_STOP_TIMEOUT_S)[1]
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.communicate()[1]


def build_parser() -> argparse.ArgumentParser:
    p = command_parser("humaq demo", "Simulator + companion on an embedded mission over local TCP.")
    p.add_argument("--mission", default=DEFAULT_MISSION, help="embedded name or TOML file")
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP, help="simulated/wall time")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulator and companion")
    p.add_argument("--config", metavar="FILE", help="companion TOML overlay")
    p.add_argument("--dir", type=Path, default=DEFAULT_DIR, help="Q-tables and run records")
    p.add_argument("--max-updates", type=int, help="override the mission's update limit")
    p.add_argument("--json", action="store_true", help="last stdout line: JSON summary")
    companion_cli.add_preset_argument(p)
    add_output_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    if args.speedup <= 0:
        print(f"humaq demo: --speedup must be > 0, got {args.speedup}", file=sys.stderr)
        return companion_cli.EXIT_BAD_INPUT
    try:
        mission = load_mission(args.mission)
        cfg = load_config(args.config)
        limit = args.max_updates if args.max_updates is not None else mission.limits.max_updates
        cfg = with_overrides(
            cfg,
            {
                "goal": {"light_threshold": mission.goal.light_threshold},
                "run": {"max_updates": limit, "seed": args.seed},
                **({"humaq": {"preset": args.preset}} if args.preset else {}),
            },
        )
    except (MissionError, ConfigError) as exc:
        print(f"humaq demo: {exc}", file=sys.stderr)
        return companion_cli.EXIT_BAD_INPUT
    args.dir.mkdir(parents=True, exist_ok=True)
    # each preset learns its own tables (their shapes may differ): qtables.npz, qtables-paper.npz
    preset = cfg.humaq.get("preset", DEFAULT_PRESET)
    qtables = args.dir / ("qtables.npz" if preset == DEFAULT_PRESET else f"qtables-{preset}.npz")
    run_dir = companion_cli.default_run_dir(args.dir)
    print(
        f"humaq demo: mission {mission.name} at {args.speedup:g}x, Q-tables {qtables} "
        f"({'continuing' if qtables.exists() else 'fresh'})",
        flush=True,
    )
    try:
        sitl = SitlProcess(mission.source if Path(args.mission).exists() else mission.name,
                           args.speedup, args.seed)  # fmt: skip
    except (RuntimeError, OSError) as exc:
        print(f"humaq demo: {exc}", file=sys.stderr)
        return companion_cli.EXIT_NO_VEHICLE
    try:
        print(f"humaq demo: simulator listening on {sitl.url}", flush=True)
        return companion_cli.run_once(
            cfg, sitl.url, qtables, run_dir, json_out=args.json, verbose=args.verbose,
            record_extra={"mission": mission_ref(mission)},
        )  # fmt: skip
    finally:
        sitl.stop()


if __name__ == "__main__":
    sys.exit(main())
