"""Campaign figures: throughput per worker, 1 vs 2 workers, and the indoor learning effect.

    .venv/bin/python bench/bench_campaign.py                 # throughput + a small learning run
    .venv/bin/python bench/bench_campaign.py --campaign DIR  # learning figures from a campaign
    .venv/bin/python bench/bench_campaign.py --trials 20     # the full learning target run

Throughput: the same batch of runs (seeded, capped at --updates updates each) once in a pool
of one worker process and once in a pool of two (warmed up, as in a long campaign), side by
side in this one process tree; printed as simulated seconds per wall second per worker and
the speed-up. It is only as good as the machine is idle: the load average is printed too.
Learning: HuMAQ's mean updates at set A and set E and `fresh` at set E, with 95%
t-intervals, against the targets in mission/defaults.toml [targets]. Every number printed
is measured here; nothing is asserted.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from mission.campaign import (
    CampaignPlan,
    default_settings,
    load_campaign_results,
    run_and_keep_trial,
    run_campaign,
)
from mission.metrics import effective_updates, intervals_apart, mean_interval


def _warm(_: int) -> None:
    importlib.import_module("mission.runner")


def throughput(workers: int, runs: int, updates: int, out: Path) -> tuple[float, float, float]:
    """(simulated s, wall s, sim s per wall s per worker) for `runs` one-set trials.

    Both cases run in a pool of `workers` spawned processes that have already imported the
    simulator and companion (a long campaign pays that start-up once per worker, not per run),
    so the figure is the steady state a campaign sees."""
    settings = default_settings()
    settings["runner"]["companion"] = {"run": {"max_updates": updates}}
    plan = CampaignPlan(
        missions=("indoor",),
        methods=("humaq",),
        sets=1,
        trials=runs,
        seed=1,
        out_dir=out,
        workers=workers,
        settings=settings,
    )
    plan.validate()
    specs = plan.specs()
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        list(pool.map(_warm, range(workers)))  # every worker imports the stack first
        t0 = time.perf_counter()
        results = [r for _, trial in pool.map(run_and_keep_trial, specs) for r in trial]
        wall = time.perf_counter() - t0
    sim = sum(r.sim_time_s for r in results)
    return sim, wall, sim / wall / workers


def learning(results: list, settings: dict) -> None:
    """Print set A vs last set for humaq, and fresh at the last set, against the targets
    (unreached runs counted at their update limit, as in the report)."""
    targets = settings["targets"]
    mission = targets["learning_mission"]
    conf = float(settings["campaign"]["confidence"])

    def per_set(method: str) -> list:
        runs = [r for r in results if r.mission == mission and r.method == method]
        if not runs:
            return []
        n = 1 + max(r.set_index for r in runs)
        return [
            mean_interval([effective_updates(r) for r in runs if r.set_index == s], conf)
            for s in range(n)
        ]

    humaq, fresh = per_set("humaq"), per_set(targets["baseline_method"])
    if not humaq:
        print(f"learning: no humaq runs on {mission}")
        return
    a, e = humaq[0], humaq[-1]
    print(
        f"learning ({mission}, {a.n} trials): humaq updates per set "
        + ", ".join(iv.format() for iv in humaq)
    )
    ratio = e.mean / a.mean
    verdict = "MET" if ratio <= targets["last_over_first_max"] else "FALLS SHORT"
    print(f"  last/first = {ratio:.2f} (target ≤ {targets['last_over_first_max']}): {verdict}")
    if fresh:
        f = fresh[-1]
        apart = intervals_apart(e, f) and e.mean < f.mean
        print(
            f"  humaq last set {e.format()} vs {targets['baseline_method']} last set {f.format()}: "
            + ("intervals apart (MET)" if apart else "intervals overlap (FALLS SHORT)")
        )
    if a.n < targets["min_trials"]:
        print(f"  note: {a.n} trials < {targets['min_trials']} asked for by the target")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=4, help="runs per throughput batch (default 4)")
    p.add_argument("--updates", type=int, default=25, help="update cap per throughput run")
    p.add_argument("--campaign", type=Path, help="take the learning figures from this DIR")
    p.add_argument(
        "--trials", type=int, default=6, help="trials of the learning run (no --campaign)"
    )
    p.add_argument("--skip-throughput", action="store_true")
    args = p.parse_args()
    settings = default_settings()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as tmp:
        if not args.skip_throughput:
            rows = []
            for workers in (1, 2):
                sim, wall, per = throughput(
                    workers, args.runs, args.updates, Path(tmp) / f"w{workers}"
                )
                rows.append((workers, sim, wall, per))
            print(
                "workers  sim_s    wall_s   sim_s/wall_s/worker   (target per worker ≥ "
                f"{settings['targets']['sim_s_per_wall_s_per_worker']:.0f})"
            )
            for workers, sim, wall, per in rows:
                print(f"{workers:>7}  {sim:7.1f}  {wall:7.1f}  {per:10.1f}")
            speedup = (rows[1][1] / rows[1][2]) / (rows[0][1] / rows[0][2])
            target = settings["targets"]["two_worker_speedup"]
            print(f"2-worker speed-up: {speedup:.2f}x (target ≥ {target})")
        if args.campaign is not None:
            results = load_campaign_results(args.campaign)
        else:
            plan = CampaignPlan(
                missions=(settings["targets"]["learning_mission"],),
                methods=("humaq", settings["targets"]["baseline_method"]),
                sets=int(settings["campaign"]["sets"]),
                trials=args.trials,
                seed=int(settings["campaign"]["seed"]),
                out_dir=Path(tmp) / "learning",
                workers=2,
                settings=copy.deepcopy(settings),
            )
            results = run_campaign(plan, progress=True)
        learning(results, settings)


if __name__ == "__main__":
    main()
