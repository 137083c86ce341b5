"""Stable-Baselines3 DQN or PPO on HumaqRover-v0, beside HuMAQ's sets on the same episodes.

    pip install 'humaq-rover[rl]'     # stable-baselines3, which brings PyTorch
    python -m mission.gym.examples.sb3 --out out/gym-sb3 [--algorithm ppo] [--timesteps N]

Trains on the "box" observation (the sensor numbers), then plays `episodes` episodes of
trial 0's campaign worlds greedily, beside HuMAQ's sets A, B, ... on the same worlds; writes
DIR/updates.csv and DIR/updates.png. Without stable-baselines3 installed it says so and exits
0 (nothing to run, nothing failed). Settings: [sb3] of mission/gym/examples/compare.toml.
"""

from __future__ import annotations

import importlib.util
import sys
from typing import Any

import numpy as np

from mission.gym.agents import Agent, MethodAgent
from mission.gym.examples import example_parser, load_example_config
from mission.gym.examples.compare import make_env, play, write_outputs

ALGORITHMS = ("dqn", "ppo")
MISSING = (
    "skipped: stable-baselines3 is not installed. It is the optional [rl] extra "
    "(pip install 'humaq-rover[rl]'; it brings PyTorch). The tabular example needs nothing "
    "more: python -m mission.gym.examples.compare --out out/gym"
)


class SB3Agent(Agent):
    """A trained Stable-Baselines3 model as an `Agent` (greedy; it does not learn here)."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def act(self, observation: Any, info: dict[str, Any]) -> int:
        action, _ = self.model.predict(observation, deterministic=True)
        return int(np.asarray(action).item())


def main(argv: list[str] | None = None) -> int:
    ap = example_parser(__doc__)
    ap.add_argument("--algorithm", choices=ALGORITHMS, help="override [sb3] algorithm")
    ap.add_argument("--timesteps", type=int, help="override [sb3] timesteps")
    args = ap.parse_args(argv)
    if importlib.util.find_spec("stable_baselines3") is None:
        print(MISSING, file=sys.stderr)
        return 0
    import stable_baselines3

    settings = load_example_config(args.config)
    sb3 = settings["sb3"]
    algorithm = args.algorithm or sb3["algorithm"]
    if algorithm not in ALGORITHMS:
        print(f"[sb3] algorithm: expected one of {list(ALGORITHMS)}, got {algorithm!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    timesteps = int(args.timesteps or sb3["timesteps"])
    c = settings["compare"]
    env = make_env(settings, observation="box")
    try:
        model_class = getattr(stable_baselines3, algorithm.upper())
        model = model_class("MlpPolicy", env, seed=int(c["campaign_seed"]), verbose=0)
        print(f"training {algorithm.upper()} for {timesteps} steps on {c['mission']} ...",
              flush=True)  # fmt: skip
        model.learn(total_timesteps=timesteps)
        episodes = int(sb3["episodes"])
        results = {f"SB3 {algorithm.upper()}": [play(env, SB3Agent(model), 0, episodes,
                                                     c["campaign_seed"])]}  # fmt: skip
    finally:
        env.close()
    dict_env = make_env(settings)
    try:
        agent = MethodAgent.for_env(dict_env, "humaq", campaign_seed=c["campaign_seed"])
        results["humaq"] = [play(dict_env, agent, 0, int(c["sets"]), c["campaign_seed"])]
    finally:
        dict_env.close()
    args.out.mkdir(parents=True, exist_ok=True)
    write_outputs(results, args.out, c["mission"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
