"""HumaqRover-v0 throughput in process, beside a campaign run of the same mission.

    .venv/bin/python bench/bench_gym.py                      # indoor, 3 rounds
    .venv/bin/python bench/bench_gym.py --steps 2000 --rounds 5 --mission grassland

Per round, in this one process (one core: the env's two threads take turns, never run at
once), side by side:
- env, random agent: seeded random actions through `gymnasium.make` (with its checker and
  order wrappers) until --steps steps, resets included;
- env, HuMAQ agent: `MethodAgent("humaq")` playing the env (goal="light", as campaigns), its
  own decisions and Q-updates included, sets A, B, ... until --steps steps;
- campaign: `mission.runner.run_once` of HuMAQ on the same sim seeds, with its run record
  (tlog, updates.jsonl), as `humaq campaign` runs it.
Printed: steps (updates) per wall second, simulated seconds per wall second (the
simulator's clock at each run's end, bring-up included), and steps per CPU second of this
process (what one core does when it is not shared), medians over rounds. The issue's
target is >= 80 env steps per wall second per core. Nothing is asserted; the load average
is printed because the figures are only as good as the machine is idle.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium

import mission.gym
from mission.gym.agents import MethodAgent, campaign_sim_seed, method_settings, play_episode
from mission.methods import build_policy
from mission.runner import run_once

TARGET_STEPS_PER_S = 80.0  # the figure, per core
Figure = tuple[int, float, float, float]  # (steps, simulated s, wall s, CPU s of this process)


def env_random(mission_name: str, steps: int, seed: int) -> Figure:
    """Random actions until `steps` steps; the simulator's clock summed over episodes."""
    env = gymnasium.make(mission.gym.MAKE_ID, mission=mission_name)
    env.action_space.seed(seed)
    done, sim_s = 0, 0.0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    env.reset(seed=seed)
    while done < steps:
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        done += 1
        if terminated or truncated or done == steps:
            sim_s += env.unwrapped.sim_clock_s
            if done < steps:
                env.reset()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    env.close()
    return done, sim_s, wall, cpu


def env_humaq(mission_name: str, steps: int, seed: int) -> Figure:
    env = gymnasium.make(mission.gym.MAKE_ID, mission=mission_name, goal="light")
    agent = MethodAgent.for_env(env, "humaq", campaign_seed=seed)
    done, sim_s, s = 0, 0.0, 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while done < steps:
        done += play_episode(env, agent, campaign_sim_seed(seed, 0, s), s).updates
        sim_s += env.unwrapped.last_summary.vehicle_time_end_s
        s += 1
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    env.close()
    return done, sim_s, wall, cpu


def campaign(mission_name: str, steps: int, seed: int) -> Figure:
    policy = build_policy("humaq", method_settings("humaq"), seed)
    done, sim_s, s = 0, 0.0, 0
    with tempfile.TemporaryDirectory() as out:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        while done < steps:
            result = run_once(
                mission=mission_name, method="humaq", policy=policy, run_index=s,
                sim_seed=campaign_sim_seed(seed, 0, s), policy_seed=seed,
                run_dir=Path(out) / f"set-{s}",
            )  # fmt: skip
            done += result.updates
            run = json.loads((Path(result.run_dir) / "run.json").read_text())
            sim_s += run["summary"]["vehicle_time_end_s"]
            s += 1
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return done, sim_s, wall, cpu


CASES: dict[str, Callable[[str, int, int], Figure]] = {
    "env, random agent": env_random,
    "env, HuMAQ agent": env_humaq,
    "campaign run_once (HuMAQ)": campaign,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--mission", default="indoor")
    ap.add_argument("--steps", type=int, default=1000, help="steps (updates) per case per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores; "
          f"mission {args.mission}, {args.steps} steps per case, {args.rounds} rounds")  # fmt: skip
    rows: dict[str, list[tuple[float, float, float]]] = {name: [] for name in CASES}
    for r in range(args.rounds):
        for name, case in CASES.items():  # alternating: a slow spell hits every case
            steps, sim_s, wall, cpu = case(args.mission, args.steps, args.seed + r)
            rows[name].append((steps / wall, sim_s / wall, steps / cpu))
            print(f"  round {r + 1} {name:26s} {steps:5d} steps {wall:6.2f} s wall "
                  f"{cpu:6.2f} s CPU: {steps / wall:6.1f} steps/s, "
                  f"{sim_s / wall:6.1f} sim-s/wall-s, {steps / cpu:6.1f} steps/CPU-s")  # fmt: skip
    medians = {name: [statistics.median(f[i] for f in figures) for i in range(3)]
               for name, figures in rows.items()}  # fmt: skip
    print(f"\nmedians over {args.rounds} rounds ({args.mission}):")
    print(f"  {'case':26s} {'steps/s':>9s} {'sim-s/wall-s':>13s} {'steps/CPU-s':>12s}")
    for name, (sps, sim, cps) in medians.items():
        print(f"  {name:26s} {sps:9.1f} {sim:13.1f} {cps:12.1f}")
    wall_sps, _, cpu_sps = medians["env, random agent"]
    for what, value in (("wall second", wall_sps), ("CPU second (one core busy)", cpu_sps)):
        verdict = "met" if value >= TARGET_STEPS_PER_S else "NOT met"
        print(f"target >= {TARGET_STEPS_PER_S:g} env steps per {what}: {verdict} ({value:.1f})")
    print(
        f"load average now {os.getloadavg()[0]:.2f}: above ~1 the wall figures are the "
        "share of a core this process got, the CPU figures what a core does"
    )


if __name__ == "__main__":
    main()
