"""`humaq sitl` / `python -m sitl`: serve the simulated ArduPilot Rover over TCP.

Prints exactly one line on stdout once it accepts connections (docs/interfaces.md §2), then
serves until SIGINT or SIGTERM, and exits 0.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import Any

from sitl.config import ConfigError, load_config, parse_assignment, parse_scalar
from sitl.missions import MissionError, list_missions, load_mission
from sitl.server import SitlServer
from sitl.simulator import Simulator

DEFAULT_MISSION = "indoor"
DEFAULT_LISTEN = "tcp:127.0.0.1:5760"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each option's default in its help, except where there is none to show (None, flags).
    (companion.cli has the same for the other commands; sitl never imports it.)"""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="humaq sitl",
        description="Serve a simulated ArduPilot Rover (4.6/4.7 behaviour) over MAVLink/TCP.",
        epilog="exit codes (the humaq convention): 0 stopped by SIGINT/SIGTERM, 2 bad input "
        "(arguments, mission, configuration)",
        formatter_class=_HelpFormatter,
    )
    ap.add_argument("--mission", default=DEFAULT_MISSION, help="embedded mission name or file")
    ap.add_argument("--listen", default=DEFAULT_LISTEN, help="tcp:HOST:PORT (PORT 0 = any free)")
    ap.add_argument("--speedup", type=float, default=1.0, help="simulated s per wall s")
    ap.add_argument("--seed", type=int, default=0, help="world noise and link-fault seed")
    ap.add_argument("--config", type=Path, help="TOML file over sitl/defaults.toml")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one configuration key, e.g. rover.frame=ackermann (repeatable)",
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="autopilot parameter at boot, e.g. SERVO9_FUNCTION=1 (repeatable)",
    )
    ap.add_argument("--ekf-warmup", type=float, metavar="S", help="position estimate delay (s)")
    ap.add_argument("--frame", choices=("skid", "ackermann"), help="drive train")
    ap.add_argument("--prearm-fail", metavar="TEXT", help='arming fails with "PreArm: TEXT"')
    f = ap.add_argument_group("link fault injection (every link, simulated time)")
    f.add_argument("--fault-drop", type=float, metavar="P", help="drop probability, both ways")
    f.add_argument("--fault-drop-out", type=float, metavar="P", help="drop sim -> client")
    f.add_argument("--fault-drop-in", type=float, metavar="P", help="drop client -> sim")
    f.add_argument("--fault-corrupt", type=float, metavar="P", help="corrupt probability, both")
    f.add_argument("--fault-delay", type=float, metavar="S", help="added latency, both ways")
    f.add_argument("--fault-disconnect-after", type=float, metavar="S", help="close each link")
    f.add_argument(
        "--fault-outage", metavar="START:DURATION", help="drop everything in this window (s)"
    )
    s = ap.add_argument_group("MAVLink2 signing")
    s.add_argument("--signing-key-file", type=Path, help="32-byte key: raw, or 64 hex digits")
    s.add_argument("--signing-key", metavar="HEX", help="32-byte key as 64 hex digits")
    ap.add_argument("--list-missions", action="store_true", help="print mission names and exit")
    ap.add_argument(
        "--json",
        action="store_true",
        help="after the listening line, one JSON line: url, mission, speedup, seed (and the "
        "mission names with --list-missions)",
    )
    return ap


def _parse_listen(text: str) -> tuple[str, int]:
    proto, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if proto != "tcp" or not host or not port.isdigit():
        raise ConfigError(f"--listen: expected tcp:HOST:PORT, got {text!r}")
    return host, int(port)


def _read_key(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"--signing-key-file {path}: cannot read ({exc.strerror})") from exc
    text = raw.strip()
    if len(raw) == 32:
        return raw.hex()
    if len(text) == 64:
        return text.decode("ascii", errors="replace")
    raise ConfigError(
        f"--signing-key-file {path}: expected 32 raw bytes or 64 hex digits, got {len(raw)} bytes"
    )


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    over: dict[str, Any] = {}

    def put(section: str, key: str, value: Any) -> None:
        over.setdefault(section, {})[key] = value

    for item in args.set:
        dotted, value = parse_assignment(item, "--set")
        section, _, key = dotted.partition(".")
        if not key:
            raise ConfigError(f"--set: expected SECTION.KEY=VALUE, got {item!r}")
        put(section, key, parse_scalar(value))
    if args.ekf_warmup is not None:
        put("sim", "ekf_warmup_s", args.ekf_warmup)
    if args.frame:
        put("rover", "frame", args.frame)
    if args.prearm_fail:
        put("arming", "prearm_failure", args.prearm_fail)
    pairs = {
        "drop_out": args.fault_drop if args.fault_drop_out is None else args.fault_drop_out,
        "drop_in": args.fault_drop if args.fault_drop_in is None else args.fault_drop_in,
        "corrupt_out": args.fault_corrupt,
        "corrupt_in": args.fault_corrupt,
        "delay_s": args.fault_delay,
        "disconnect_after_s": args.fault_disconnect_after,
    }
    for key, value in pairs.items():
        if value is not None:
            put("faults", key, value)
    if args.fault_outage:
        start, sep, duration = args.fault_outage.partition(":")
        try:
            put("faults", "outage_start_s", float(start))
            put("faults", "outage_s", float(duration))
        except ValueError:
            sep = ""
        if not sep:
            raise ConfigError(f"--fault-outage: expected START:DURATION, got {args.fault_outage!r}")
    key = _read_key(args.signing_key_file) if args.signing_key_file else args.signing_key
    if key:
        put("signing", "key_hex", key)
        put("signing", "require", True)
    return over


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.list_missions:
        names = list_missions()
        print("\n".join(names))
        if args.json:
            print(json.dumps({"missions": names}), flush=True)
        return 0
    try:
        host, port = _parse_listen(args.listen)
        cfg = load_config(args.config, _overrides(args))
        params = {}
        for item in args.param:
            name, value = parse_assignment(item, "--param")
            number = parse_scalar(value)
            if isinstance(number, bool) or not isinstance(number, int | float):
                raise ConfigError(f"--param {name}: expected a number, got {value!r}")
            params[name] = float(number)
        mission = load_mission(args.mission)
        sim = Simulator(mission, seed=args.seed, config=cfg, params=params)
        server = SitlServer(sim, host, port, args.speedup)
    except (ConfigError, MissionError, ValueError) as exc:
        print(f"humaq sitl: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"humaq sitl: cannot listen on {args.listen}: {exc.strerror}", file=sys.stderr)
        return 2

    def _stop(signum: int, _frame: Any) -> None:
        server.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    bound_host, bound_port = server.address
    print(
        f"humaq-sitl listening tcp:{bound_host}:{bound_port} mission={mission.name} "
        f"speedup={args.speedup:g} seed={args.seed}",
        flush=True,
    )
    if args.json:  # the listening line stays first (docs/interfaces.md §2)
        url = f"tcp:{bound_host}:{bound_port}"
        info = {"url": url, "mission": mission.name, "speedup": args.speedup, "seed": args.seed}
        print(json.dumps(info), flush=True)
    try:
        server.serve_forever()
    finally:
        server.close()
    st = server.stats
    print(
        f"humaq-sitl stopped at sim t={sim.time_s:.2f} s; clients {st.accepted}, "
        f"worst lag {st.lag_max_s:.3f} s, {st.dropped_s:.3f} s dropped after stalls, "
        f"signing rejects {sim.signing_rejected}",
        file=sys.stderr,
    )
    return 0
