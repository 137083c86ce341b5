"""`humaq companion`: one HuMAQ run against a vehicle (real rover, ArduPilot SITL, or ours).

Everything the run needs is checked before it takes control: the link URL, the configuration,
the Q-table file (readable and writable) and the run directory; then the vehicle's preflight.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from companion.cli import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_NO_VEHICLE,
    EXIT_OK,
    add_vehicle_arguments,
    command_parser,
)
from companion.cli.console import add_output_arguments, format_detail, format_update, setup_logging
from companion.config import CompanionConfig, ConfigError, load_config
from companion.controller import (
    CONNECT_FAILED,
    GOAL,
    HUNGER,
    INTERRUPTED,
    PREFLIGHT,
    UPDATE_LIMIT,
    RunSummary,
    run_mission,
)
from companion.humaq.config import HumaqConfigError, load_humaq_config, preset_names
from companion.humaq.learner import HuMAQ, PolicyStateError
from companion.humaq.qtables import QTableError
from companion.humaq.types import Observation, UpdateRecord
from companion.link import (
    Identity,
    Link,
    LinkError,
    Signing,
    check_url,
    load_signing_key,
    open_link,
)
from companion.record import RunPathError, check_run_dir, check_table_path

log = logging.getLogger(__name__)

# a run's end reason -> the exit code (any other end is abnormal: EXIT_FAILED)
EXIT_OF_END = {GOAL: EXIT_OK, UPDATE_LIMIT: EXIT_OK, HUNGER: EXIT_OK, INTERRUPTED: EXIT_INTERRUPTED,
               PREFLIGHT: EXIT_NO_VEHICLE, CONNECT_FAILED: EXIT_NO_VEHICLE}  # fmt: skip


def identity_of(cfg: CompanionConfig) -> Identity:
    i = cfg.identity
    return Identity(i.sysid, i.compid, i.autopilot_sysid, i.autopilot_compid)


def link_opener(cfg: CompanionConfig, url: str) -> Callable[[], Link]:
    """A function that (re)opens the configured link; used at start and after link loss.
    A malformed URL or signing key is a LinkError here, before anything is opened."""
    check_url(url)
    s = cfg.link.signing
    key = load_signing_key(s.key_file or None, s.key_env or None)
    signing = None if key is None else Signing(key, s.reject_unsigned, s.link_id)
    identity, timeout_s = identity_of(cfg), cfg.link.connect_timeout_s
    return lambda: open_link(url, identity, signing=signing, connect_timeout_s=timeout_s)


def _say(line: str) -> None:
    """Flushed at once: under systemd stdout is a pipe to the journal."""
    print(line, flush=True)


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """SIGINT/SIGTERM set a flag the controller checks, so the run ends cleanly."""
    stop: list[int] = []
    old = {s: signal.signal(s, lambda signum, _frame: stop.append(signum))
           for s in (signal.SIGINT, signal.SIGTERM)}  # fmt: skip
    try:
        yield lambda: bool(stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def default_run_dir(root: str | Path = "runs") -> Path:
    return Path(root) / time.strftime("%Y%m%d-%H%M%S", time.gmtime())


def run_once(
    cfg: CompanionConfig,
    url: str,
    qtables: Path | None,
    run_dir: Path,
    *,
    json_out: bool,
    verbose: bool = False,
    record_extra: dict[str, Any] | None = None,
) -> int:
    """Build the link and the HuMAQ policy, run, print the summary; shared with `humaq demo`
    (which adds run.json entries the companion cannot know: `record_extra`, the mission)."""

    def fail(code: int, message: object) -> int:
        print(f"humaq companion: {message}", file=sys.stderr)
        return code

    try:
        policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(cfg.run.seed))
        opener = link_opener(cfg, url)
        if qtables is not None:
            check_table_path(qtables)  # writable now, or the run's learning would be lost
        check_run_dir(run_dir)
    except HumaqConfigError as exc:  # the [humaq] table of the user's config file
        return fail(EXIT_BAD_INPUT, f"{cfg.source}: {exc}")
    except (LinkError, RunPathError) as exc:
        return fail(EXIT_BAD_INPUT, exc)
    try:
        link = opener()
    except LinkError as exc:
        return fail(EXIT_NO_VEHICLE, exc)

    def on_update(rec: UpdateRecord, obs: Observation) -> None:
        _say(format_update(rec, obs))
        if verbose:
            _say(format_detail(rec, obs))

    try:
        with stop_on_signals() as stop:
            summary = run_mission(link, cfg, policy, run_dir, qtables_path=qtables,
                                  on_update=on_update, stop_requested=stop, link_factory=opener,
                                  connect_url=url, record_extra=record_extra)  # fmt: skip
    except (QTableError, PolicyStateError) as exc:
        return fail(EXIT_BAD_INPUT, f"Q-table file: {exc}")
    except RunPathError as exc:
        return fail(EXIT_BAD_INPUT, exc)
    finally:
        link.close()
    code = exit_code(summary)
    _say(
        f"run ended: {summary.end_reason}{' (' + summary.detail + ')' if summary.detail else ''}; "
        f"goal {'reached' if summary.reached_goal else 'not reached'} after {summary.updates} "
        f"updates, {summary.sim_time_s:.1f} s vehicle time, {summary.wall_time_s:.1f} s wall; "
        f"run record: {summary.run_dir}"
    )
    if code != EXIT_OK and summary.detail:
        log.error("%s: %s", summary.end_reason, summary.detail)
    if json_out:
        print(json.dumps(summary.to_json()), flush=True)
    return code


def exit_code(summary: RunSummary) -> int:
    return EXIT_OF_END.get(summary.end_reason, EXIT_FAILED)


def add_preset_argument(p: argparse.ArgumentParser) -> None:
    """`--preset NAME`: the same switch as `preset = NAME` in the config's [humaq] table."""
    p.add_argument(
        "--preset",
        choices=preset_names(),
        help="HuMAQ preset laid under the config's [humaq] table: 'default' (the tuned "
        "learner) or 'paper' (the paper's method); default: the config's humaq.preset",
    )


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        "humaq companion",
        "One HuMAQ run: sweep, learn, steer an ArduPilot Rover in GUIDED.",
        __doc__.split("\n\n", 1)[1],
    )
    add_vehicle_arguments(p)
    p.add_argument("--qtables", metavar="FILE", default="qtables.npz", help="Q-table file "
                   "carried between runs")  # fmt: skip
    p.add_argument("--run-dir", metavar="DIR", help="run record (default: runs/<UTC time>)")
    p.add_argument("--max-updates", type=int, metavar="N", help="end after N updates")
    p.add_argument("--seed", type=int, metavar="N", help="seed of all randomness")
    p.add_argument("--goal-threshold", type=float, metavar="X", help="light reading = goal")
    add_preset_argument(p)
    add_output_arguments(p)
    p.add_argument("--json", action="store_true", help="last stdout line: JSON summary")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    given = {
        ("run", "max_updates"): args.max_updates,
        ("run", "seed"): args.seed,
        ("goal", "light_threshold"): args.goal_threshold,
        ("humaq", "preset"): args.preset,
    }
    overrides: dict[str, Any] = {}
    for (table, key), value in given.items():
        if value is not None:
            overrides.setdefault(table, {})[key] = value
    try:
        cfg = load_config(args.config, overrides)
    except ConfigError as exc:
        print(f"humaq companion: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir()
    qtables = Path(args.qtables) if args.qtables else None
    return run_once(cfg, args.connect or cfg.link.url, qtables, run_dir, json_out=args.json,
                    verbose=args.verbose)  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
