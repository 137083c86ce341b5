"""`humaq mission list|show NAME|FILE`: the embedded missions, and checking a user's file.

Missions are parsed by the simulator's own loader (`sitl.missions`), so `show` on a user file
is also its validation: a wrong field gets the loader's error naming the file and the field.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from typing import Any

from msgspec import to_builtins

from mission.cli import command_parser
from sitl.missions import Mission, MissionError, list_missions, load_mission


def _lamp_distance(m: Mission) -> float:
    return min(math.hypot(lamp.x - m.start.x, lamp.y - m.start.y) for lamp in m.lamps)


def _summary_line(m: Mission) -> str:
    return (
        f"{m.name:<20} {m.environment.name:<20} lamp {_lamp_distance(m):4.1f} m, "
        f"{len(m.obstacles)} obstacles, goal ≤ {m.goal.radius_m} m — {m.description}"
    )


def _as_dict(m: Mission) -> dict[str, Any]:
    return {
        "name": m.name,
        "description": m.description,
        "source": m.source,
        "environment": to_builtins(m.environment),
        "arena": asdict(m.arena),
        "lamps": [asdict(lamp) for lamp in m.lamps],
        "obstacles": [{"kind": type(o).__name__.lower(), **asdict(o)} for o in m.obstacles],
        "start": to_builtins(m.start),
        "goal": to_builtins(m.goal),
        "limits": to_builtins(m.limits),
        "start_to_lamp_m": round(_lamp_distance(m), 3),
    }


def _show_text(m: Mission) -> str:
    env = m.environment
    lines = [f"mission      {m.name}   ({m.source})"]
    lines += [f"             {m.description}"] if m.description else []
    lines += [
        f"environment  {env.name}: traction {env.traction}, heading noise "
        f"{env.heading_noise_dps} deg/√s, ambient {env.ambient_counts} counts, light noise "
        f"{env.light_noise_counts}, range noise {env.range_noise_cm} cm",
        f"arena        x {m.arena.x_min}..{m.arena.x_max} m, y {m.arena.y_min}..{m.arena.y_max} m",
        f"start        ({m.start.x}, {m.start.y}) heading {m.start.heading_deg} deg",
    ]
    lines += [f"lamp         ({la.x}, {la.y}) intensity {la.intensity}" for la in m.lamps]
    for o in m.obstacles:
        fields = ", ".join(f"{k}={v}" for k, v in asdict(o).items())
        lines.append(f"obstacle     {type(o).__name__.lower()} {fields}")
    lines += [
        f"goal         light ≥ {m.goal.light_threshold} counts (companion), within "
        f"{m.goal.radius_m} m of the lamp (ground truth); start is {_lamp_distance(m):.2f} m away",
        f"limits       {m.limits.max_updates} updates, {m.limits.max_time_s} s",
    ]
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = command_parser("humaq mission", "List the embedded missions or show / check one.")
    sub = parser.add_subparsers(dest="action", required=True)
    ls = sub.add_parser("list", help="the embedded missions, one line each")
    ls.add_argument("--json", action="store_true", help="one JSON object per line")
    show = sub.add_parser("show", help="one mission in full (an embedded name or a TOML file)")
    show.add_argument("mission", help="embedded mission name or path to a mission TOML file")
    show.add_argument("--json", action="store_true", help="print the parsed mission as JSON")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `humaq mission`; returns the exit code (2 for a bad mission)."""
    args = _parser().parse_args(argv)
    try:
        if args.action == "list":
            for name in list_missions():
                m = load_mission(name)
                print(json.dumps(_as_dict(m)) if args.json else _summary_line(m))
            return 0
        m = load_mission(args.mission)
    except MissionError as exc:
        print(f"humaq mission: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(_as_dict(m), indent=2) if args.json else _show_text(m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
