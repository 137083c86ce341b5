"""HumaqRover-v0: Gymnasium's interface to the HuMAQ rover, over MAVLink.

    import gymnasium
    env = gymnasium.make("mission.gym:HumaqRover-v0", mission="indoor")

Importing this package registers the id (that is what the "mission.gym:" prefix of
`gymnasium.make` does). `mission.gym.agents` runs HuMAQ and the campaign's other methods as
agents on the same environment; `mission.gym.examples` trains standard agents beside them.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from mission.gym.config import GymConfig, GymConfigError, load_gym_config
from mission.gym.env import HumaqRoverEnv, RoverEnvError

ENV_ID = "HumaqRover-v0"
MAKE_ID = f"mission.gym:{ENV_ID}"

if ENV_ID not in registry:
    # no max_episode_steps: each mission has its own update and time limits, and the env
    # truncates at them itself (info["end_reason"] says which)
    register(id=ENV_ID, entry_point="mission.gym.env:HumaqRoverEnv", nondeterministic=False)

__all__ = [
    "ENV_ID",
    "MAKE_ID",
    "GymConfig",
    "GymConfigError",
    "HumaqRoverEnv",
    "RoverEnvError",
    "load_gym_config",
]
