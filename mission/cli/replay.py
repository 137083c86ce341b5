"""`humaq replay RUN_DIR|TLOG`: what happened in a recorded run, and why.

Re-runs the companion's controller and HuMAQ core on the recorded messages and prints each
update (sweep, states, decision, rewards), how the run ended and what the log held. With
--qtables/--config on a run directory it evaluates other tables or settings on the recorded
sweeps (what-if); on a bare tlog they are the recorded run's own inputs.

Nothing is written except the plots: the run directory and tables are only read.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from companion.cli import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, command_parser
from companion.cli.console import format_detail, format_update
from mission.replay import ReplayError, ReplayResult, replay_path
from mission.replay.settings import ReplaySettingsError, load_settings
from mission.replay.telemetry import summary_lines

if TYPE_CHECKING:
    from sitl.missions import Mission

EXIT_MISMATCH = EXIT_FAILED  # --verify found mismatches


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        "humaq replay",
        "Mission log replay and verification of a recorded HuMAQ run.",
        __doc__.split("\n\n", 2)[2],
    )
    p.add_argument("source", metavar="RUN_DIR|TLOG", help="a run directory or a tlog file")
    p.add_argument(
        "--qtables",
        type=Path,
        metavar="FILE",
        help="what-if tables (run directory) or the run's initial tables (bare tlog)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="what-if settings laid over the recorded ones (run directory) or the run's "
        "configuration (bare tlog)",
    )
    p.add_argument(
        "--verify",
        action="store_true",
        help="check replayed commands against the log and final tables against qtables_final.npz",
    )
    p.add_argument("--plot", type=Path, metavar="DIR", help="write trajectory/sweeps/Q plots")
    p.add_argument(
        "--mission",
        metavar="NAME|FILE",
        help="mission whose lamp and obstacles the trajectory shows (default: run.json's)",
    )
    p.add_argument(
        "--settings", type=Path, metavar="FILE", help="TOML over mission/replay/defaults.toml"
    )
    p.add_argument(
        "--after",
        type=Path,
        metavar="RUN_DIR",
        action="append",
        default=[],
        help="a run this one followed with the same policy (campaign sets A-E; repeat in "
        "order): replayed first so its exploration generator carries on",
    )
    p.add_argument("--json", action="store_true", help="last stdout line: a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no per-update lines")
    p.add_argument(
        "-v", "--verbose", action="store_true", help="per update also the sweep and decision"
    )
    return p


def report_lines(
    result: ReplayResult, *, per_update: bool, verbose: bool, max_mismatches: int
) -> list[str]:
    """The readable report."""
    lines = [f"replay of {result.source} ({result.mode})"]
    lines += [f"  {line}" for line in summary_lines(result.telemetry)]
    if result.damage:
        lines.append(f"  damaged log: {result.skipped_bytes} bytes skipped")
        lines += [f"    at offset {d.offset}: {d.length} bytes ({d.reason})" for d in result.damage]
    if per_update:
        for step in result.steps:
            lines.append(f"  {format_update(step.record, step.obs)}")
            if verbose:
                lines.append(f"  {format_detail(step.record, step.obs)}")
    if result.summary is not None:
        s = result.summary
        lines.append(
            f"  replayed: {result.updates} updates, ended {s.end_reason}"
            + (f" ({s.detail})" if s.detail else "")
            + f"; recorded end: {result.recorded_end_reason or 'unknown'}"
        )
    if result.mode == "verify":
        verdict = "OK" if not result.mismatches else f"{len(result.mismatches)} MISMATCHES"
        tables = {True: "identical", False: "DIFFER", None: "not checked"}[result.tables_identical]
        lines.append(
            f"  verify: {verdict}; {result.commands_compared} commands compared, "
            f"final tables {tables}"
        )
        lines += [f"    {m}" for m in result.mismatches[:max_mismatches]]
        if len(result.mismatches) > max_mismatches:
            lines.append(f"    ... {len(result.mismatches) - max_mismatches} more (see --json)")
    if result.what_if is not None:
        lines.append(
            f"  what-if: {len(result.what_if)} of {result.what_if_updates} decisions would differ"
        )
        for d in result.what_if[:max_mismatches]:
            lines.append(
                f"    update {d.update}: recorded {d.recorded} -> alternative {d.alternative}"
            )
    lines += [f"  note: {n}" for n in result.notes]
    lines.append(
        f"  {result.messages} messages in {result.elapsed_s:.2f} s "
        f"({result.messages_per_s:.0f} msg/s)"
    )
    return lines


def _mission(name: str | None, source: Path) -> Mission | None:
    """The mission to draw: --mission, else the one run.json names, else none."""
    from sitl.missions import load_mission

    chosen = name or _run_json(source).get("mission")
    return load_mission(chosen) if chosen else None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        settings = load_settings(args.settings)
        rng_state = None
        for earlier in args.after:
            before = replay_path(earlier, settings=settings, rng_state=rng_state)
            if before.rng_state_end is None:
                raise ReplayError(
                    f"{earlier}: cannot be re-run, so it cannot precede {args.source}"
                )
            rng_state = before.rng_state_end
        result = replay_path(
            args.source,
            verify=args.verify,
            qtables=args.qtables,
            config=args.config,
            settings=settings,
            rng_state=rng_state,
        )
        if args.plot is not None:
            from mission.replay.plots import write_plots
            from sitl.missions import MissionError

            try:
                mission = _mission(args.mission, Path(args.source))
            except MissionError as exc:
                raise ReplayError(str(exc)) from None
            written = write_plots(result, args.plot, settings.plots, mission)
            result.notes.append("plots: " + ", ".join(str(p) for p in written))
    except (ReplayError, ReplaySettingsError) as exc:
        print(f"humaq replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for line in report_lines(
        result,
        per_update=not args.quiet,
        verbose=args.verbose,
        max_mismatches=settings.verify.report_max_mismatches,
    ):
        print(line)
    if args.json:
        print(json.dumps(result.to_json()), flush=True)
    return EXIT_MISMATCH if args.verify and result.mismatches else EXIT_OK


def _run_json(source: Path) -> dict[str, Any]:
    try:
        return json.loads((source / "run.json").read_text())
    except (OSError, json.JSONDecodeError):  # a bare tlog, or no readable run.json
        return {}


if __name__ == "__main__":
    sys.exit(main())
