"""Campaign throughput: simulated seconds per wall second of one in-process run, 1 and K workers.

Printed side by side, nothing asserted (machines are noisy; medians of --repeat rounds):

1. One run (`mission.runner.run_once`, HuMAQ, the campaign's settings): sim-s per wall-s.
2. With --tree DIR (repeatable): the same run from another checkout of the project (today's
   tree beside a changed one), in alternating subprocesses of this interpreter with
   PYTHONPATH=DIR, so a change in the machine's load falls on every tree alike.
3. K worker processes, each doing whole runs, a pool of 1 and a pool of K in turn: total and
   per-worker rates, and K workers over 1.

    .venv/bin/python bench/bench_throughput.py [--mission indoor] [--repeat 3] [--workers 2]
        [--tree /work/base ...]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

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


def _rate_in(tree: str | None, mission: str, seed: int) -> float:
    """sim-s per wall-s (median of three runs after a warm-up run) in a fresh process
    importing the project from `tree` (None: this interpreter's install)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = tree
    done = subprocess.run(
        [sys.executable, __file__, "--mission", mission, "--seed", str(seed), "--one-rate"],
        capture_output=True, text=True, env=env,
    )  # fmt: skip
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"--tree {tree}: expected a checkout of this project, but: {last}")
    return float(done.stdout.strip().rsplit("\n", 1)[-1])


def trees(others: list[str], mission: str, seed: int, rounds: int) -> None:
    """This install and `others`, one subprocess run each in turn."""
    contenders: list[str | None] = [None, *others]
    rates: dict[str | None, list[float]] = {t: [] for t in contenders}
    for _ in range(rounds):
        for tree in contenders:
            rates[tree].append(_rate_in(tree, mission, seed))
    base = statistics.median(rates[None])
    print(f"== trees, alternating subprocesses (medians of {rounds}):")
    for tree in contenders:
        med = statistics.median(rates[tree])
        print(f"   {med:5.0f} sim-s per wall-s ({med / base:.2f}x this install; min "
              f"{min(rates[tree]):.0f}, max {max(rates[tree]):.0f})  "
              f"{tree or 'this install'}")  # fmt: skip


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
    p.add_argument("--workers", type=int, default=2, help="0 skips the worker pools")
    p.add_argument("--runs-per-worker", type=int, default=3)
    p.add_argument(
        "--tree", action="append", default=[],
        help="another checkout of the project to run beside this one; repeatable",
    )  # fmt: skip
    p.add_argument("--one-rate", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one_rate:  # a subprocess of trees(): a warm-up run, then the median of three
        one_run(args.mission, args.seed)
        runs = [one_run(args.mission, args.seed) for _ in range(3)]
        print(statistics.median(sim_s / wall for sim_s, wall, _ in runs))
        return
    print(f"== CPython {platform.python_version()} ({sys.executable}); "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    targets = load_settings()["targets"]  # mission/defaults.toml [targets]
    rates = []
    for _ in range(args.repeat):
        sim_s, wall, updates = one_run(args.mission, args.seed)
        rates.append(sim_s / wall)
    med = statistics.median(rates)
    target = targets["sim_s_per_wall_s_per_worker"]
    print(f"== one in-process run ({args.mission}, seed {args.seed}, {updates} updates, "
          f"{sim_s:.0f} sim s): median {med:.0f} sim-s per wall-s over {args.repeat} "
          f"(min {min(rates):.0f}, max {max(rates):.0f}); target {target:g}")  # fmt: skip
    if args.tree:
        trees(args.tree, args.mission, args.seed, args.repeat)
    if args.workers > 0:
        one_total, k_total, k_each, ratio = workers(
            args.mission, args.seed, args.workers, args.runs_per_worker, args.repeat
        )
        print(f"== worker processes, 1 and {args.workers} in turn ({args.runs_per_worker} runs "
              f"of seed {args.seed} per worker, medians of {args.repeat}): 1 worker "
              f"{one_total:.0f} sim-s/wall-s; {args.workers} workers {k_total:.0f} in total, "
              f"{k_each:.0f} per worker while running; {args.workers} workers / 1: "
              f"{ratio:.2f}x (target {targets['two_worker_speedup']}x)")  # fmt: skip


if __name__ == "__main__":
    main()
