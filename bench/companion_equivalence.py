"""Bit-for-bit check: the companion in this tree behaves exactly as the one in another tree.

Runs `mission.runner.run_once` (as bench/bench_throughput.py's one_run does) for a few
missions and seeds twice, once in a subprocess on the other tree (PYTHONPATH=BASE, default
/tmp/base, the pristine starting code) and once on this tree, and compares each run
directory: the tlog's packets, updates.jsonl, config.toml, the final (and initial) tables
and run.json, and the runner's result, ignoring only wall-clock fields.

The companion's HEARTBEAT rate, link-loss timer and watchdog run on a wall clock; the runner
ties it to the simulated clock (one wall second per simulated second), which makes those
checks deterministic without switching them off, so both trees send the same heartbeats.
The tlog's 8-byte timestamps are wall time too: the packets and their order are compared,
not the stamps.

    .venv/bin/python bench/companion_equivalence.py [--base /tmp/base] [--case indoor:1 ...]

It also checks the compiled build (setup.py) against this tree's plain Python: --base is then a
copy of the tree built in place (tests/integration/test_compiled_build.py does exactly that).

Exit status 0 when every run is identical, 1 otherwise (the differences are printed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

# (mission, seed) of the runs compared: the bench's indoor run and its neighbours, and the
# mission on which greedy phototaxis is trapped (other paths through the controller)
CASES = (("indoor", 1), ("indoor", 2), ("indoor", 3), ("trap_slit", 1))
DEFAULT_BASE = "/tmp/base"
# run.json entries that hold wall-clock time
WALL_KEYS = ("start_wall_time", "end_wall_time")
WALL_SUMMARY_KEYS = ("wall_time_s", "run_dir")  # run_dir: each side's own temp dir
WALL_RESULT_KEYS = ("wall_s", "run_dir")
TLOG_STAMP_LEN = 8  # bytes of wall-clock timestamp before each packet


def _case_dir(out: Path, mission: str, seed: int) -> Path:
    return out / f"{mission}_{seed}"


def _parse_case(text: str) -> tuple[str, int]:
    mission, _, seed = text.rpartition(":")
    if not mission or not seed.isdigit():
        raise SystemExit(f"--case {text!r}: expected MISSION:SEED, e.g. indoor:1")
    return mission, int(seed)


def run_cases(out: Path, cases: list[tuple[str, int]]) -> None:
    """Worker side: every case's run directory under `out`."""
    import mission.runner as runner
    from mission.campaign import load_settings
    from mission.methods import build_policy

    settings = load_settings()
    for mission, seed in cases:
        policy = build_policy("humaq", settings["methods"]["humaq"], seed)
        case = _case_dir(out, mission, seed)
        result = runner.run_once(
            mission=mission, method="humaq", policy=policy, run_index=0, sim_seed=seed,
            policy_seed=seed, run_dir=case / "r", settings=settings.get("runner"),
        )  # fmt: skip
        (case / "result.json").write_text(json.dumps(result.to_json(), sort_keys=True))


def tlog_packets(path: Path) -> list[bytes]:
    """The tlog's packets in order (pymavlink's reader), checked to cover the whole file."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), robust_parsing=False)
    packets = []
    try:
        while (msg := log.recv_msg()) is not None:
            packets.append(bytes(msg.get_msgbuf()))
    finally:
        log.close()
    covered = sum(len(p) + TLOG_STAMP_LEN for p in packets)
    size = path.stat().st_size
    if covered != size:
        raise ValueError(f"{path}: packets cover {covered} of {size} bytes")
    return packets


def _tables(path: Path) -> dict[str, Any]:
    """The arrays and the meta of a Q-table file (the header's save time left out)."""
    import numpy as np

    with np.load(path) as data:
        out: dict[str, Any] = {k: data[k].tolist() for k in data.files if k != "__header__"}
        header = json.loads(str(data["__header__"])) if "__header__" in data.files else {}
    header.pop("saved_at_unix", None)
    header.pop("sha256", None)  # digests the header, save time included
    out["__header__"] = header
    return out


def _run_json(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    for key in WALL_KEYS:
        data.pop(key, None)
    for key in WALL_SUMMARY_KEYS:
        (data.get("summary") or {}).pop(key, None)
    return data


def _result(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    for key in WALL_RESULT_KEYS:
        data.pop(key, None)
    return data


def _differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where two JSON values differ, as dotted paths (so a report can say whose it is)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(f"{path}{key} (only in {'new' if key in b else 'old'})")
            else:
                out.extend(_differences(a[key], b[key], f"{path}{key}."))
        return out
    return [] if a == b else [path.rstrip(".") or "(top)"]


def compare_case(old: Path, new: Path) -> list[str]:
    """What differs between two case directories (empty: identical)."""
    diffs = []
    o, n = old / "r", new / "r"
    for name in ("updates.jsonl", "config.toml"):
        if (o / name).read_bytes() != (n / name).read_bytes():
            diffs.append(f"{name} differs")
    po, pn = tlog_packets(o / "mavlink.tlog"), tlog_packets(n / "mavlink.tlog")
    if po != pn:
        pairs = enumerate(zip(po, pn, strict=False))
        first = next((i for i, (a, b) in pairs if a != b), min(len(po), len(pn)))
        diffs.append(f"mavlink.tlog: {len(po)} vs {len(pn)} packets, first difference at {first}")
    for name in ("qtables_initial.npz", "qtables_final.npz"):
        if _tables(o / name) != _tables(n / name):
            diffs.append(f"{name} differs")
    paths = _differences(_run_json(o / "run.json"), _run_json(n / "run.json"))
    if paths:
        diffs.append("run.json differs (wall-clock fields ignored) at " + ", ".join(paths[:5]))
    if _result(old / "result.json") != _result(new / "result.json"):
        diffs.append("run_once result differs (wall_s ignored)")
    return diffs


def _run_tree(pythonpath: str, out: Path, cases: list[tuple[str, int]]) -> None:
    env = {**os.environ, "PYTHONPATH": pythonpath}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(out)]
    cmd += [f"--case={m}:{s}" for m, s in cases]
    subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), check=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", default=DEFAULT_BASE, help="the other tree (its PYTHONPATH)")
    p.add_argument("--new", help="the tree under test (default: the one holding this script)")
    p.add_argument(
        "--keep-base", metavar="DIR", help="keep the other tree's runs in DIR and reuse them"
    )
    p.add_argument(
        "--case",
        action="append",
        metavar="MISSION:SEED",
        help="compare only these runs (repeatable; default: all of CASES)",
    )
    p.add_argument("--worker", metavar="OUT", help=argparse.SUPPRESS)
    args = p.parse_args()
    cases = [_parse_case(c) for c in args.case] if args.case else list(CASES)
    if args.worker:
        run_cases(Path(args.worker), cases)
        return 0
    here = args.new or str(Path(__file__).resolve().parents[1])
    with tempfile.TemporaryDirectory() as tmp:
        new = Path(tmp) / "new"
        old = Path(args.keep_base) if args.keep_base else Path(tmp) / "old"
        if not (old / "done").exists():
            _run_tree(args.base, old, cases)
            (old / "done").write_text(args.base)
        _run_tree(here, new, cases)
        failed = 0
        for mission, seed in cases:
            diffs = compare_case(_case_dir(old, mission, seed), _case_dir(new, mission, seed))
            packets = len(tlog_packets(_case_dir(new, mission, seed) / "r" / "mavlink.tlog"))
            verdict = "identical" if not diffs else "DIFFERENT: " + "; ".join(diffs)
            print(f"{mission} seed {seed} ({packets} tlog packets): {verdict}")
            failed += bool(diffs)
    print("all runs identical" if not failed else f"{failed} of {len(cases)} runs differ")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
