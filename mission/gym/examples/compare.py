"""A tabular Q-learner trained on HumaqRover-v0, beside HuMAQ's sets on the same episodes.

    python -m mission.gym.examples.compare --out out/gym [--config FILE] [--trials N]

Per trial, the Q-learner trains for `episodes` episodes and each campaign method (HuMAQ,
fresh, phototaxis by default) plays `sets` episodes as its sets A, B, ..., all on the worlds a
campaign gives that trial. Writes DIR/updates.csv and DIR/updates.png (updates per episode,
mean over trials) and prints the table. Settings: mission/gym/examples/compare.toml.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import mission.gym
from mission.campaign import default_settings
from mission.gym.agents import (
    Agent,
    EpisodeResult,
    MethodAgent,
    campaign_sim_seed,
    play_episode,
)
from mission.gym.examples import example_parser, load_example_config

Q_LEARNER = "tabular Q"


class TabularQ(Agent):
    """Watkins Q-learning over the HuMAQ goal-seeking state and every action of the env."""

    def __init__(self, env: gymnasium.Env[Any, Any], settings: dict[str, Any], seed: int) -> None:
        n_states = int(env.observation_space["state"].nvec[0])
        self.q = np.full((n_states, int(env.action_space.n)), float(settings["initial_q"]))
        self.alpha, self.gamma = float(settings["alpha"]), float(settings["gamma"])
        self.epsilon = float(settings["epsilon"])
        self.rng = np.random.default_rng(seed)

    def act(self, observation: Any, info: dict[str, Any]) -> int:
        self.state = int(observation["state"][0])
        if self.rng.random() < self.epsilon:
            self.action = int(self.rng.integers(self.q.shape[1]))
        else:
            self.action = int(np.argmax(self.q[self.state]))
        return self.action

    def observe(
        self, reward: float, observation: Any, terminated: bool, truncated: bool,
        info: dict[str, Any],
    ) -> None:  # fmt: skip
        future = 0.0 if terminated else self.gamma * self.q[int(observation["state"][0])].max()
        q = self.q[self.state, self.action]
        self.q[self.state, self.action] = q + self.alpha * (reward + future - q)


def make_env(settings: dict[str, Any], **extra: Any) -> gymnasium.Env[Any, Any]:
    """The env every agent meets: the example's [env] keywords and the campaign's [core]."""
    kw = {"mission": settings["compare"]["mission"], **settings["env"], **extra}
    return gymnasium.make(mission.gym.MAKE_ID, humaq=default_settings()["core"], **kw)


def play(env: gymnasium.Env[Any, Any], agent: Agent, trial: int, episodes: int,
         campaign_seed: int) -> list[EpisodeResult]:  # fmt: skip
    """`episodes` episodes of `agent`, episode s on the world of the campaign's (trial, s)."""
    return [
        play_episode(env, agent, campaign_sim_seed(campaign_seed, trial, s), s)
        for s in range(episodes)
    ]


def run(settings: dict[str, Any], log: Any = sys.stdout) -> dict[str, list[list[EpisodeResult]]]:
    """agent name -> per trial, its episodes' results."""
    c = settings["compare"]
    results: dict[str, list[list[EpisodeResult]]] = {Q_LEARNER: []}
    results.update({m: [] for m in c["methods"]})
    env = make_env(settings)
    try:
        for t in range(int(c["trials"])):
            learner = TabularQ(env, settings["q_learning"], seed=t)
            results[Q_LEARNER].append(play(env, learner, t, int(c["episodes"]), c["campaign_seed"]))
            for method in c["methods"]:
                agent = MethodAgent.for_env(env, method, campaign_seed=c["campaign_seed"], trial=t)
                results[method].append(play(env, agent, t, int(c["sets"]), c["campaign_seed"]))
            print(f"trial {t}: " + "; ".join(
                f"{name} {[r.updates for r in runs[-1]]}" for name, runs in results.items()
            ), file=log, flush=True)  # fmt: skip
    finally:
        env.close()
    return results


def write_csv(results: dict[str, list[list[EpisodeResult]]], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["agent", "trial", "episode", "updates", "reached_goal", "sim_time_s"])
        for name, trials in results.items():
            for t, runs in enumerate(trials):
                for s, r in enumerate(runs, start=1):
                    w.writerow([name, t, s, r.updates, int(r.reached_goal), r.sim_time_s])


def mean_updates(trials: list[list[EpisodeResult]]) -> np.ndarray:
    return np.array([[r.updates for r in runs] for runs in trials], dtype=float).mean(axis=0)


def plot(results: dict[str, list[list[EpisodeResult]]], path: Path, title: str) -> None:
    """Updates per episode (mean over trials): the learner's curve and each method's sets."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for name, trials in results.items():
        y = mean_updates(trials)
        label = name if name == Q_LEARNER else f"{name} (sets A-{chr(ord('A') + len(y) - 1)})"
        style = "-" if name == Q_LEARNER else "o-"
        ax.plot(np.arange(1, len(y) + 1), y, style, label=label)
    ax.set_xlabel("episode (set)")
    ax.set_ylabel(f"updates per episode (mean of {len(next(iter(results.values())))} trials)")
    ax.set_title(title)
    ax.legend()
    fig.savefig(path, dpi=100, bbox_inches="tight")


def write_outputs(results: dict[str, list[list[EpisodeResult]]], out: Path, mission: str) -> None:
    """updates.csv and updates.png in `out`, and each agent's mean updates per episode."""
    write_csv(results, out / "updates.csv")
    plot(results, out / "updates.png", f"HumaqRover-v0, {mission}")
    for name, trials in results.items():
        print(f"  {name:12s} " + " ".join(f"{u:6.1f}" for u in mean_updates(trials)))
    print(f"wrote {out / 'updates.csv'} and {out / 'updates.png'}")


def main(argv: list[str] | None = None) -> int:
    ap = example_parser(__doc__)
    ap.add_argument("--trials", type=int, help="override [compare] trials")
    ap.add_argument("--episodes", type=int, help="override [compare] episodes")
    args = ap.parse_args(argv)
    settings = load_example_config(args.config)
    for key in ("trials", "episodes"):
        if getattr(args, key) is not None:
            settings["compare"][key] = getattr(args, key)
    args.out.mkdir(parents=True, exist_ok=True)
    results = run(settings)
    mission_name = settings["compare"]["mission"]
    print(f"\nmean updates per episode ({mission_name}):")
    write_outputs(results, args.out, mission_name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
