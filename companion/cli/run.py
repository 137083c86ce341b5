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
    EXIT_CODES_HELP,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_NO_VEHICLE,
    EXIT_OK,
    HelpFormatter,
)
from companion.cli.console import add_output_arguments, format_detail, format_update, setup_logging
from companion.config import CompanionConfig, ConfigError, load_config, with_overrides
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

DEFAULT_QTABLES = "qtables.npz"
DEFAULT_RUNS = "runs"


def identity_of(cfg: CompanionConfig) -> Identity:
    i = cfg.identity
    return Identity(i.sysid, i.compid, i.autopilot_sysid, i.autopilot_compid)


def signing_of(cfg: CompanionConfig) -> Signing | None:
    s = cfg.link.signing
    key = load_signing_key(s.key_file or None, s.key_env or None)
    return None if key is None else Signing(key, s.reject_unsigned, s.link_id)


def link_opener(cfg: CompanionConfig, url: str) -> Callable[[], Link]:
    """A function that (re)opens the configured link; used at start and after link loss.
    A malformed URL or signing key is a LinkError here, before anything is opened."""
    check_url(url)
    identity, signing = identity_of(cfg), signing_of(cfg)
    return lambda: open_link(
        url, identity, signing=signing, connect_timeout_s=cfg.link.connect_timeout_s
    )


def _say(line: str) -> None:
    """A line of the run's output, flushed at once: under systemd stdout is a pipe to the
    journal, and an update line should be there when it happens."""
    print(line, flush=True)


def exit_code(summary: RunSummary) -> int:
    if summary.end_reason in (GOAL, UPDATE_LIMIT, HUNGER):
        return EXIT_OK
    if summary.end_reason == INTERRUPTED:
        return EXIT_INTERRUPTED
    if summary.end_reason in (PREFLIGHT, CONNECT_FAILED):
        return EXIT_NO_VEHICLE
    return EXIT_FAILED


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """SIGINT/SIGTERM set a flag the controller checks, so the run ends cleanly."""
    flag = {"stop": False}

    def handler(signum: int, _frame: Any) -> None:
        flag["stop"] = True

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: flag["stop"]
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def default_run_dir(root: str | Path = DEFAULT_RUNS) -> Path:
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
    try:
        policy = HuMAQ(load_humaq_config(cfg.humaq), np.random.default_rng(cfg.run.seed))
        opener = link_opener(cfg, url)
        if qtables is not None:
            check_table_path(qtables)  # writable now, or the run's learning would be lost
        check_run_dir(run_dir)
    except HumaqConfigError as exc:  # the [humaq] table of the user's config file
        print(f"humaq companion: {cfg.source}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (LinkError, RunPathError) as exc:
        print(f"humaq companion: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        link = opener()
    except LinkError as exc:
        print(f"humaq companion: {exc}", file=sys.stderr)
        return EXIT_NO_VEHICLE

    def on_update(rec: UpdateRecord, obs: Observation) -> None:
        _say(format_update(rec, obs))
        if verbose:
            _say(format_detail(rec, obs))

    try:
        with stop_on_signals() as stop:
            summary = run_mission(
                link,
                cfg,
                policy,
                run_dir,
                qtables_path=qtables,
                on_update=on_update,
                stop_requested=stop,
                link_factory=opener,
                connect_url=url,
                record_extra=record_extra,
            )
    except (QTableError, PolicyStateError) as exc:
        print(f"humaq companion: Q-table file: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunPathError as exc:
        print(f"humaq companion: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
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


def add_preset_argument(p: argparse.ArgumentParser) -> None:
    """`--preset NAME`: the same switch as `preset = NAME` in the config's [humaq] table."""
    p.add_argument(
        "--preset",
        choices=preset_names(),
        help="HuMAQ preset laid under the config's [humaq] table: 'default' (the tuned "
        "learner) or 'paper' (the paper's method); default: the config's humaq.preset",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="humaq companion",
        description="One HuMAQ run: sweep, learn, steer an ArduPilot Rover in GUIDED.",
        epilog=__doc__.split("\n\n", 1)[1] + "\n" + EXIT_CODES_HELP,
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or a serial DEVICE,BAUD "
        "(e.g. /dev/ttyAMA0,921600) (default: [link] url of the config, tcp:127.0.0.1:5760)",
    )
    p.add_argument("--config", metavar="FILE", help="TOML overlaying companion/defaults.toml")
    p.add_argument(
        "--qtables",
        metavar="FILE",
        default=DEFAULT_QTABLES,
        help="Q-table file carried between runs",
    )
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
    overrides: dict[str, Any] = {}
    if args.max_updates is not None:
        overrides.setdefault("run", {})["max_updates"] = args.max_updates
    if args.seed is not None:
        overrides.setdefault("run", {})["seed"] = args.seed
    if args.goal_threshold is not None:
        overrides["goal"] = {"light_threshold": args.goal_threshold}
    if args.preset is not None:
        overrides["humaq"] = {"preset": args.preset}
    try:
        cfg = load_config(args.config)
        if overrides:
            cfg = with_overrides(cfg, overrides)
    except ConfigError as exc:
        print(f"humaq companion: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    url = args.connect or cfg.link.url
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir()
    qtables = Path(args.qtables) if args.qtables else None
    return run_once(cfg, url, qtables, run_dir, json_out=args.json, verbose=args.verbose)


if __name__ == "__main__":
    sys.exit(main())
