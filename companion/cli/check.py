"""`humaq check --connect URL`: the preflight before a mission, against any vehicle.

Lists every item (link and heartbeat, autopilot and version, parameters, light, rangefinder,
battery, position estimate, GUIDED) with ok / warn / fail, then what it changed on the
vehicle: only its link's stream rates and the head servo it swept (left at sector 0). It
never changes mode, arms or sets a parameter. Exit 0 only when a run would start.
"""

from __future__ import annotations

import argparse
import json
import sys

from companion.check import CheckReport, run_check
from companion.cli import (
    EXIT_BAD_INPUT,
    EXIT_NO_VEHICLE,
    EXIT_OK,
    add_vehicle_arguments,
    command_parser,
)
from companion.cli.run import link_opener
from companion.config import ConfigError, load_config
from companion.link import LinkError

_MARK = {"ok": " ok ", "warn": "warn", "fail": "FAIL", "skipped": "----"}


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        "humaq check",
        "Preflight of a vehicle before a mission; changes nothing but its own stream rates "
        "and the head servo position.",
        __doc__.split("\n\n", 1)[1],
    )
    add_vehicle_arguments(p)
    p.add_argument("--json", action="store_true", help="last stdout line: the report as JSON")
    return p


def report_lines(report: CheckReport) -> list[str]:
    lines = [f"[{_MARK[i.status]}] {i.name}: {i.detail}" for i in report.items]
    if report.changed:
        lines.append("changed on the vehicle (nothing else was):")
        lines += [f"  - {c}" for c in report.changed]
    else:
        lines.append("changed on the vehicle: nothing")
    verdict = "a run would start" if report.ready else "a run would NOT start: fix the FAIL items"
    lines.append(f"verdict: {verdict}")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = load_config(args.config)
        url = args.connect or cfg.link.url
        opener = link_opener(cfg, url)
    except (ConfigError, LinkError) as exc:
        print(f"humaq check: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        link = opener()
    except LinkError as exc:
        report = CheckReport.unreachable(str(exc))
    else:
        try:
            report = run_check(link, cfg)
        finally:
            link.close()
    for line in report_lines(report):
        print(line)
    if args.json:
        print(json.dumps(report.to_json()), flush=True)
    return EXIT_OK if report.ready else EXIT_NO_VEHICLE


if __name__ == "__main__":
    sys.exit(main())
