"""Campaign throughput: simulated seconds per wall second, in process, 1 and 2 workers.

Issue 4's target is >= 500 simulated s per wall s per worker, and 2 workers >= 1.7x one.
Printed side by side (nothing asserted: machines are noisy; medians of --repeat runs):

1. One run (`mission.runner.run_once`, HuMAQ, the campaign's settings): sim-s per wall-s.
2. The same run split by plain perf_counter timers: the simulator's step() and receive(),
   the companion's byte parsing (Link._feed), and the rest of the companion; per message.
3. The codec alone, per message: mavwire's frame decode (beside pymavlink's decode) and
   mavwire's frame encode (beside pymavlink's pack).
4. K worker processes (multiprocessing), each doing whole runs, a pool of 1 and a pool of K in
   turn for --repeat rounds: total and per-worker rates, and K workers over 1 (medians).
5. With --python PATH, repeatable (another install of the project: the compiled build in its
   own venv, or a venv made with another CPython): the same run under each, in alternating
   subprocesses, each install described (CPython version, shared or linked-in libpython,
   plain or compiled). The CPython build matters as much as ours: the compiled build ran
   1.15-1.45x as fast on Debian's python3.11 (libpython linked into the executable) as on a
   shared-libpython build without PGO (pyenv's, this project's machine), 2026-12-21.

The first line says which build runs: plain Python, or the compiled one (setup.py,
HUMAQ_COMPILE=1), whose native methods the timers of 2. cannot wrap (that part is skipped).

    .venv/bin/python bench/bench_throughput.py [--mission indoor] [--repeat 3] [--workers 2]
        [--python /path/to/other/venv/bin/python ...]

    # the compiled build beside this tree's plain Python:
    python3 -m venv /tmp/humaq-compiled && HUMAQ_COMPILE=1 /tmp/humaq-compiled/bin/pip install .
    .venv/bin/python bench/bench_throughput.py --python /tmp/humaq-compiled/bin/python
    # its workers (run the bench with that interpreter):
    /tmp/humaq-compiled/bin/python bench/bench_throughput.py
"""

from __future__ import annotations

import argparse
import importlib.machinery
import multiprocessing
import platform
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import companion.link as clink
import sitl.simulator as ssim
from mission.campaign import load_settings
from mission.methods import build_policy
from mission.runner import run_once


def one_run(mission: str, seed: int) -> tuple[float, float, int]:
    """(simulated s, wall s, updates) of one in-process HuMAQ run."""
    settings = load_settings()
    policy = build_policy("humaq", settings["methods"]["humaq"], seed)
    with tempfile.TemporaryDirectory() as tmp:
        r = run_once(
            mission=mission, method="humaq", policy=policy, run_index=0, sim_seed=seed,
            policy_seed=seed, run_dir=Path(tmp) / "r", settings=settings.get("runner"),
        )  # fmt: skip
    return r.sim_time_s, r.wall_s, r.updates


class _Timers:
    """Wrap methods with perf_counter accumulators (class-level, restored afterwards)."""

    def __init__(self, targets: dict[str, tuple[type, str]]) -> None:
        self.targets = targets
        self.total = dict.fromkeys(targets, 0.0)
        self.calls = dict.fromkeys(targets, 0)
        self._saved: list[tuple[type, str, object]] = []

    def __enter__(self) -> _Timers:
        for key, (cls, name) in self.targets.items():
            f = getattr(cls, name)
            self._saved.append((cls, name, f))

            def timed(*a, _f=f, _k=key, **kw):
                t = time.perf_counter()
                try:
                    return _f(*a, **kw)
                finally:
                    self.total[_k] += time.perf_counter() - t
                    self.calls[_k] += 1

            setattr(cls, name, timed)
        return self

    def __exit__(self, *exc: object) -> None:
        for cls, name, f in self._saved:
            setattr(cls, name, f)


def breakdown(mission: str, seed: int) -> None:
    targets = {
        "sim step": (ssim.Simulator, "step"),
        "sim receive": (ssim.Simulator, "receive"),
        "companion parse": (clink.Link, "_feed"),
    }
    with _Timers(targets) as t:
        sim_s, wall, _ = one_run(mission, seed)
    rest = wall - sum(t.total.values())
    print(f"== breakdown of one run ({sim_s:.0f} sim s, {wall:.2f} wall s with timers)")
    ticks = t.calls["sim step"]
    for key, total in t.total.items():
        per_call = total / max(1, t.calls[key]) * 1e6
        print(f"   {key:16s} {total:6.2f} s  {total / sim_s * 1e3:6.2f} ms per sim s"
              f"  ({per_call:6.1f} us per call, {t.calls[key]} calls)")  # fmt: skip
    print(f"   {'companion rest':16s} {rest:6.2f} s  {rest / sim_s * 1e3:6.2f} ms per sim s")
    print(f"   ticks per sim s: {ticks / sim_s:.0f}; budget at 500x: 2.00 ms per sim s in all")


def codec() -> None:
    import mavwire  # here: --python may name an install of a tree without it

    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [
        enc.attitude_encode(1234, 0.0, 0.0, 0.3, 0.0, 0.0, 0.1),
        enc.named_value_float_encode(1234, b"LIGHT", 512.0),
        enc.distance_sensor_encode(5, 3, 255, 100, 1, 0, 0, 0),
    ]
    n = 20000
    print("== codec per message (us): mavwire decode | pymavlink decode | mavwire encode")
    for msg in msgs:
        frame = bytes(msg.pack(enc))
        times = []
        for fn in (
            lambda f=frame: mavwire.decode(f),
            lambda f=frame: enc.decode(bytearray(f)),
            lambda m=msg: mavwire.encode(m, 1, 1, 1),
        ):
            t = time.perf_counter()
            for _ in range(n):
                fn()
            times.append((time.perf_counter() - t) / n * 1e6)
        print(f"   {msg.get_type():18s} {times[0]:6.2f} | {times[1]:6.2f} | {times[2]:6.2f}")


def compiled() -> bool:
    """Whether this process runs the compiled build (setup.py): it compiles the simulator and
    the companion's link together, so one module tells."""
    return (ssim.__file__ or "").endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))


def _libpython_loaded() -> bool:
    """Whether this process runs its interpreter from a shared libpython. Debian's python3.11
    says Py_ENABLE_SHARED (it ships the library too) but links the interpreter in, so the
    mapped files tell, where Linux shows them."""
    maps = Path("/proc/self/maps")
    if maps.exists():
        return "/libpython" in maps.read_text()
    return bool(sysconfig.get_config_var("Py_ENABLE_SHARED"))


def interpreter() -> str:
    """What this CPython is: the figures above depend on its build as much as on the CPU."""
    shared = "shared libpython" if _libpython_loaded() else "libpython linked in"
    build = "compiled build (mypyc)" if compiled() else "plain Python"
    return f"CPython {platform.python_version()} ({sys.executable}; {shared}); {build}"


def _rate_in(python: str, mission: str, seed: int) -> tuple[float, str]:
    """sim-s per wall-s of one run (after a warm-up run) in a fresh `python` process, and
    that process's `interpreter()`."""
    done = subprocess.run(
        [python, __file__, "--mission", mission, "--seed", str(seed), "--one-rate"],
        capture_output=True, text=True,
    )  # fmt: skip
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(
            f"--python {python}: expected an interpreter with this project installed "
            f"(pip install -e ., or pip install . for the compiled build), but the run "
            f"failed: {last}"
        )
    described, rate = done.stdout.strip().rsplit("\n", 1)
    return float(rate), described.strip()


def interpreters(others: list[str], mission: str, seed: int, rounds: int) -> None:
    """This interpreter and `others`, one subprocess run each in turn (load drifts alike)."""
    pythons = [sys.executable, *others]
    rates: dict[str, list[float]] = {python: [] for python in pythons}
    described: dict[str, str] = {}
    for _ in range(rounds):
        for python in pythons:
            rate, described[python] = _rate_in(python, mission, seed)
            rates[python].append(rate)
    base = statistics.median(rates[sys.executable])
    print(f"== installs, alternating subprocesses (medians of {rounds}; target 500):")
    for python in pythons:
        med = statistics.median(rates[python])
        label = "this one" if python == sys.executable else python
        print(f"   {med:5.0f} sim-s per wall-s ({med / base:.2f}x this one; min "
              f"{min(rates[python]):.0f}, max {max(rates[python]):.0f})  {label}: "
              f"{described[python]}")  # fmt: skip


def _worker(args: tuple[str, int]) -> tuple[float, float, int]:
    return one_run(*args)


def _timed_map(pool: Any, jobs: list[tuple[str, int]]) -> tuple[float, float]:
    """(total sim-s per wall-s, per-worker sim-s per wall-s) of `jobs` on `pool`."""
    t = time.perf_counter()
    results = pool.map(_worker, jobs, chunksize=1)
    wall = time.perf_counter() - t
    sim = sum(r[0] for r in results)
    busy = sum(r[1] for r in results)
    return sim / wall, sim / busy


def workers(
    mission: str, seed: int, k: int, runs_per_worker: int, rounds: int
) -> tuple[float, float, float, float]:
    """Medians over `rounds` of (1-worker total, k-worker total, k-worker per-worker,
    k-worker total / 1-worker total of the same round) in sim-s per wall-s. The two pools
    take turns, so a change in the machine's load falls on both alike; every job is the
    same run (same seed: equal lengths, so the pool is never waiting on one long run)."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as one, ctx.Pool(k) as many:
        one.map(_worker, [(mission, seed)])  # warm up imports in every worker
        many.map(_worker, [(mission, seed)] * k)
        singles, totals, each, ratios = [], [], [], []
        for _ in range(rounds):
            single, _ = _timed_map(one, [(mission, seed)] * runs_per_worker)
            total, per = _timed_map(many, [(mission, seed)] * (k * runs_per_worker))
            singles.append(single)
            totals.append(total)
            each.append(per)
            ratios.append(total / single)
    med = statistics.median
    return med(singles), med(totals), med(each), med(ratios)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mission", default="indoor")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs-per-worker", type=int, default=3)
    p.add_argument(
        "--python", action="append", default=[],
        help="another install's interpreter to compare (e.g. the compiled build); repeatable",
    )  # fmt: skip
    p.add_argument("--one-rate", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one_rate:  # a subprocess of interpreters(): which build it is, a warm-up run,
        one_run(args.mission, args.seed)  # then the measured one
        sim_s, wall, _ = one_run(args.mission, args.seed)
        print(interpreter())
        print(sim_s / wall)
        return
    print(f"== {interpreter()}")
    rates = []
    for _ in range(args.repeat):
        sim_s, wall, updates = one_run(args.mission, args.seed)
        rates.append(sim_s / wall)
    med = statistics.median(rates)
    print(f"== one in-process run ({args.mission}, seed {args.seed}, {updates} updates, "
          f"{sim_s:.0f} sim s): median {med:.0f} sim-s per wall-s over {args.repeat} "
          f"(min {min(rates):.0f}, max {max(rates):.0f}); target 500")  # fmt: skip
    if args.python:
        interpreters(args.python, args.mission, args.seed, args.repeat)
    if compiled():
        print("== breakdown: skipped (native methods of the compiled build bypass the timers)")
    else:
        breakdown(args.mission, args.seed)
    codec()
    if args.workers > 0:
        one_total, k_total, k_each, ratio = workers(
            args.mission, args.seed, args.workers, args.runs_per_worker, args.repeat
        )
        print(f"== worker processes, 1 and {args.workers} in turn ({args.runs_per_worker} runs "
              f"of seed {args.seed} per worker, medians of {args.repeat}): 1 worker "
              f"{one_total:.0f} sim-s/wall-s; {args.workers} workers {k_total:.0f} in total, "
              f"{k_each:.0f} per worker while running; {args.workers} workers / 1: "
              f"{ratio:.2f}x (target 1.7x)")  # fmt: skip


if __name__ == "__main__":
    main()
