"""Print the reliability figures by running the reliability suite's own scenarios.

    .venv/bin/python bench/reliability_figures.py [--runs N] [--kills N] [--fuzz-frames N]
                                                 [--run-kills N] [--json FILE]

Every number printed is counted by the scenario functions in tests/reliability/ (the same
code the tests assert on), on this machine, now: link faults against the simulator over TCP,
SIGKILLs during table saves and real runs, loop stalls, the socket fuzzer, bad files,
intruders, signing and pilot take-overs. Nothing is typed in. Defaults take ~4-6 minutes on
two cores; `--runs 1 --kills 50 --fuzz-frames 100000` is the quick set.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.reliability import bad_files, fuzz, scenarios, security


def _line(text: str = "") -> None:
    print(text, flush=True)


def link_faults(root: Path, runs: int) -> dict[str, Any]:
    _line("Link faults: companion (subprocess) against the simulator over TCP, 6 updates a run")
    _line(f"  {'fault':36} {'runs':>4} {'ended safe':>10} {'as configured':>13}  end reasons")
    out: dict[str, Any] = {}
    for fault in scenarios.LINK_FAULTS:
        results = [
            scenarios.run_link_fault(fault, root / f"fault-{len(out)}-{i}", seed=1 + i)
            for i in range(runs)
        ]
        safe = sum(r.safe for r in results)
        expected = sum(r.expected_end for r in results)
        reasons = sorted({str(r.end_reason) for r in results})
        _line(f"  {fault:36} {runs:>4} {safe:>10} {expected:>13}  {', '.join(reasons)}")
        for r in results:
            for p in r.problems:
                _line(f"      ! {p}")
        out[fault] = {"runs": runs, "ended_safe": safe, "ended_as_configured": expected,
                      "end_reasons": reasons,
                      "bad_frames_counted": sum(r.bad_frames for r in results)}  # fmt: skip
    total = sum(v["runs"] for v in out.values())
    _line(f"  total: {total} runs, {sum(v['ended_safe'] for v in out.values())} ended safe "
          "(no hang, no crash, tables load, never moving on a stale setpoint, at rest at "
          "the end)")  # fmt: skip
    return out


def crash_safety(root: Path, kills: int, run_kills: int) -> dict[str, Any]:
    _line("Crash safety: SIGKILL at random moments")
    saves = scenarios.kill_table_saves(root / "saves", kills=kills)
    _line(f"  during Q-table saves: {saves.kills} kills, {saves.tables_lost} tables lost, "
          f"{saves.mixed} mixed versions, {saves.backup_bad} bad backups "
          f"({saves.mid_write} kills landed inside a write)")  # fmt: skip
    runs = scenarios.kill_companion_runs(root / "runs", kills=run_kills)
    _line(f"  during real companion runs: {runs.kills} kills, {runs.tables_lost} tables lost, "
          f"{runs.records_damaged} run records damaged; next run from the same table "
          f"{'completed' if runs.final_run_ok else 'FAILED'}")  # fmt: skip
    code, err = scenarios.damaged_table_error(root / "damaged")
    names = "names the file and its backup" if ".bak" in err else "does NOT name the backup"
    _line(f"  damaged table: exit code {code}, the error {names}")
    for p in saves.problems + runs.problems:
        _line(f"      ! {p}")
    return {"saves": dataclasses.asdict(saves), "runs": dataclasses.asdict(runs),
            "damaged_table_exit_code": code}  # fmt: skip


def watchdog(root: Path) -> dict[str, Any]:
    _line(f"Watchdog: the control loop stalls {scenarios.STALL_WALL_S:g} s "
          f"(limit {scenarios.STALL_LIMIT_S:g} s)")  # fmt: skip
    out = {}
    for kind in scenarios.STALLS:
        r = scenarios.watchdog_stall(kind, root / f"stall-{len(out)}")
        _line(f"  {kind}: end {r.end_reason}; companion heartbeats the simulator saw "
              f"before/after {r.heartbeats_before}/{r.heartbeats_after}, setpoints after "
              f"{r.setpoints_after}; GUIDED timeout fired {r.autopilot_stopped}, rover at rest "
              f"{r.at_rest_after}{' (was moving)' if r.moving_at_stall else ''}")  # fmt: skip
        for p in r.problems:
            _line(f"      ! {p}")
        out[kind] = dataclasses.asdict(r)
    return out


def fuzzing(frames: int) -> dict[str, Any]:
    r = fuzz.run_fuzz(frames)
    kinds = ", ".join(f"{k} {v}" for k, v in r.kinds.items())
    c = r.counters
    _line("Fuzz: fake autopilot on a TCP socket -> Link -> Sensors -> Vehicle -> Head -> HuMAQ")
    _line(f"  frames fuzzed {r.frames_fuzzed} ({kinds}) among {r.valid_frames} valid, "
          f"{r.wall_s:.1f} s")  # fmt: skip
    _line(f"  crashes {r.crashes}, hangs {int(r.hung)}, invalid values reaching a Q-update "
          f"{len(r.invalid_values)}; {r.updates} Q-updates, {r.sweeps} sweeps, "
          f"{r.sweep_errors} sweeps ended by a clear sensor/command error")  # fmt: skip
    _line(f"  counted: bad frames {c['bad_frames']}, other systems {c['foreign_ignored']}, "
          f"unknown ids {c['unknown_ignored']}, implausible telemetry "
          f"{c['telemetry_rejected']}, light values {c['light_rejected']}, other "
          f"NAMED_VALUE_FLOAT names {c['light_other_names']}, battery values "
          f"{c['battery_rejected']}")  # fmt: skip
    for p in r.invalid_values[:10]:
        _line(f"      ! {p}")
    return dataclasses.asdict(r)


def files(root: Path) -> dict[str, Any]:
    results = bad_files.bad_files(root / "files")
    ok = sum(r.ok for r in results)
    kinds = sorted({r.kind for r in results})
    _line(f"Bad files: {len(results)} cases ({', '.join(kinds)}); {ok} errors name the file, "
          "the field and what was expected")  # fmt: skip
    for r in results:
        if not r.ok:
            _line(f"      ! {r.kind} / {r.case}: {r.message.strip()}")
    return {"cases": len(results), "complete_errors": ok}


def nobody_gets_in(root: Path) -> dict[str, Any]:
    _line("Nobody gets in")
    i = security.intruders(root / "intruders")
    _line(f"  other systems' packets on the link: {i.injected} injected, {i.ignored} ignored "
          f"and counted; run ended {i.end_reason} after {i.updates} updates")  # fmt: skip
    s = security.signing(root / "signing")
    _line(f"  signing: right key run {'completed' if s.right_key_ok else 'FAILED'} with "
          f"{s.spoofed_injected} spoofed autopilot packets ({s.spoofed_rejected} refused "
          f"in all); wrong key exit {s.wrong_key_returncode}, no key exit "
          f"{s.unsigned_returncode}; packets the simulator accepted from wrong keys "
          f"{s.commands_from_wrong_keys} ({s.sim_rejected} refused); wrong-key GCS changed "
          f"the mode: {s.gcs_wrong_key_changed_mode}")  # fmt: skip
    pilots = {}
    for case in security.PILOT_CASES:
        p = security.pilot_takes_over(case, root / f"pilot-{len(pilots)}")
        late = "" if p.retook_guided else f", setpoints after one heartbeat {p.late_setpoints}"
        _line(f"  {case}: ended {p.end_reason}{late}, took GUIDED back: {p.retook_guided}")
        pilots[case] = dataclasses.asdict(p)
    for p in i.problems + s.problems + [x for v in pilots.values() for x in v["problems"]]:
        _line(f"      ! {p}")
    return {"intruders": dataclasses.asdict(i), "signing": dataclasses.asdict(s),
            "pilot": pilots}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="runs per link fault (default 3)")
    ap.add_argument("--kills", type=int, default=60, help="SIGKILLs during table saves")
    ap.add_argument("--run-kills", type=int, default=5, help="SIGKILLs of real runs")
    ap.add_argument("--fuzz-frames", type=int, default=100_000)
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="humaq-reliability-") as tmp:
        root = Path(tmp)
        figures = {
            "link_faults": link_faults(root, args.runs),
            "crash_safety": crash_safety(root, args.kills, args.run_kills),
            "watchdog": watchdog(root),
            "fuzz": fuzzing(args.fuzz_frames),
            "bad_files": files(root),
            "nobody_gets_in": nobody_gets_in(root),
        }
    _line(f"({time.monotonic() - start:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
