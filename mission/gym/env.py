"""HumaqRover-v0: a Gymnasium environment whose every step is one companion update over MAVLink.

One episode is one run of the companion's own control loop (`mission.gym.bridge`): connect,
preflight, GUIDED + arm, sweep; then each `step(action)` carries the action out as the
companion carries out an update (turn to the sector's absolute heading, drive one step, stop,
sweep) and returns what the next sweep shows. The vehicle is the in-process simulator on its
virtual clock (fast, deterministic, ground truth in `info`) or whatever a pymavlink connection
string reaches: `humaq sitl`, ArduPilot Rover SITL, a real rover.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from companion.cli.run import link_opener
from companion.config import CompanionConfig, with_overrides
from companion.controller import HUNGER, INTERRUPTED, UPDATE_LIMIT, RunSummary
from companion.humaq.config import HumaqConfig, load_humaq_config
from companion.humaq.states import Percepts
from companion.humaq.types import Observation
from companion.link import LinkError
from mission.gym.bridge import CompanionRun, Decide, Ended, Learned, Looked
from mission.gym.config import GymConfig, default_table, load_gym_config
from mission.gym.spaces import ActionSet, SensorBounds, state_of, state_space
from mission.runner import TIME_LIMIT, companion_config_for, virtual_vehicle
from sitl.missions import Mission, load_mission
from sitl.virtual import VirtualSitl

SEED_LIMIT = 2**32  # simulator seeds drawn from np_random for unseeded resets
RENDER_MODES = ["ansi", "rgb_array"]
UNREACHABLE_MARGIN_COUNTS = 1.0  # see _companion_config
TRUTH_KEYS = ("truth_goal_reached", "lamp_distance_m", "contacts", "x_m", "y_m")


class RoverEnvError(RuntimeError):
    """The vehicle could not be brought up for an episode, or the env was used out of order."""


class HumaqRoverEnv(gymnasium.Env[Any, np.int64]):
    """A ground rover seeking a lamp, steered by the HuMAQ companion's loop over MAVLink.

    Observation (`observation="dict"`, default): {"sensors": Box(18), "state":
    MultiDiscrete([1024, 250, 2])}; `"box"`: the sensors alone. Sensors: the eight light
    readings of the last sweep (counts), the range per sector (cm, the sensor's maximum when
    nothing is seen), the filtered battery voltage (0 while unknown) and the heading (deg).
    Action: Discrete, sector x speed level, then stand still (then shut down, if enabled).
    Reward: `reward=` (mission/gym/defaults.toml); `info["rewards"]` has all of them.
    Terminated at the goal (ground truth in process) or on a flat battery; truncated at the
    mission's update or time limit, or when the companion's run ends otherwise (link lost,
    a pilot took over: `info["end_reason"]`).
    """

    # render_fps: the defaults' [render] fps; an instance's own settings replace it
    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": RENDER_MODES,
        "render_fps": default_table()["render"]["fps"],
    }

    def __init__(
        self,
        mission: str | Path | None = None,
        link: str | None = None,
        reward: str | None = None,
        observation: str | None = None,
        goal: str | None = None,
        shutdown_action: bool | None = None,
        render_mode: str | None = None,
        seed: int | None = None,
        config: str | Path | None = None,
        humaq: dict[str, Any] | None = None,
        companion: dict[str, Any] | None = None,
        sim: dict[str, Any] | None = None,
    ) -> None:
        """Keyword arguments override the [env] table of the settings (None: not given);
        `config` is a TOML file over mission/gym/defaults.toml; `humaq`, `companion`, `sim`
        are override tables for the core's, the companion's and the simulator's loaders.
        `seed` is the seed of the first `reset()` that is given none, so `gymnasium.make`
        can fix a run of episodes once (Gymnasium's own way, `reset(seed=...)`, also works)."""
        self.settings: GymConfig = load_gym_config(
            config, mission=None if mission is None else str(mission), link=link, reward=reward,
            observation=observation, goal=goal, shutdown_action=shutdown_action, humaq=humaq,
            companion=companion, sim=sim,
        )  # fmt: skip
        if render_mode not in (None, *RENDER_MODES):
            raise ValueError(
                f"render_mode expected one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise ValueError(f"seed expected a non-negative integer or None, got {seed!r}")
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.settings.render.fps}
        self.mission: Mission = load_mission(self.settings.env.mission)
        self.humaq_config: HumaqConfig = load_humaq_config(self.settings.humaq or None)
        probe = self._companion_config(seed=0)  # checks the [companion] overrides now
        self.actions = ActionSet(len(probe.motion.speed_rpm), self.settings.env.shutdown_action)
        self.action_space = spaces.Discrete(self.actions.n)
        self.bounds = SensorBounds.of(probe)
        sensors = self.bounds.box()
        self.observation_space: spaces.Space[Any] = (
            spaces.Dict({"sensors": sensors, "state": state_space(self.humaq_config)})
            if self.settings.env.observation == "dict"
            else sensors
        )
        self._first_seed = seed
        self._run: CompanionRun | None = None
        self._sim: VirtualSitl | None = None
        self._obs: Observation | None = None
        self._percepts: Percepts | None = None
        self._done = True
        self._updates = 0
        self._t0 = 0.0
        self._last_action: int | None = None
        self._last_reward = 0.0
        self.trajectory: list[tuple[float, float]] = []  # ground truth (x, y) per sweep
        self.last_summary: RunSummary | None = None  # of the last episode's companion run

    # -- Gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """A new companion run. In process: a fresh simulated world whose seed is `seed`
        (drawn from `np_random` when None, so a seeded first reset fixes every later one).
        Over a connection string the vehicle stays where it is: a new run starts there."""
        if seed is None:
            seed = self._first_seed
        self._first_seed = None  # used once: later resets continue from np_random
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset options: none are supported, got {sorted(options)}")
        self._end_run()
        sim_seed = seed if seed is not None else int(self.np_random.integers(SEED_LIMIT))
        self._run = self._start_run(sim_seed)
        events = self._run.start()
        decide = next((e for e in events if isinstance(e, Decide)), None)
        if decide is None:
            summary, self._run = self._run.summary, None
            why = f"{summary.end_reason} ({summary.detail})" if summary else "no decision ()"
            raise RoverEnvError(
                f"the companion's run on {self.settings.env.link!r} ended before its first "
                f"decision: {why}"
            )
        self._obs, self._percepts = decide.obs, decide.percepts
        self._done, self._updates, self._t0 = False, 0, decide.obs.sweep.time_s
        self._last_action, self._last_reward = None, 0.0
        self.trajectory = []
        info = self._info(decide.obs, goal_reached=False, update_closed=False)
        # the sweeps before the first decision, which a policy may compare the first with
        info["looked"] = [e.obs for e in events if isinstance(e, Looked)]
        return self._observation(decide.obs, decide.percepts), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._run is None or self._done:
            raise RoverEnvError("step() after the episode ended (or before reset()): call reset()")
        act = int(action)
        events = self._run.act(self.actions.choice(act))
        self._updates += 1
        learned = next((e for e in events if isinstance(e, Learned)), None)
        ended = next((e for e in events if isinstance(e, Ended)), None)
        if learned is not None:
            self._obs, self._percepts = learned.next_obs, learned.percepts
        assert self._obs is not None and self._percepts is not None  # set by reset()
        reached = learned is not None and learned.reached_goal
        # the run's Hunger end: the agent's shutdown action, or the battery's critical floor
        shutdown = ended is not None and ended.summary.end_reason == HUNGER
        terminated = reached or shutdown
        truncated = not terminated and (ended is not None or self._at_limit(self._obs))
        info = self._info(self._obs, goal_reached=reached, update_closed=learned is not None)
        # all 0 when the run ended inside the update (time limit, link lost): nothing closed it
        rewards = dict.fromkeys(("goal", "obstacle", "hunger", "weighted"), 0.0)
        if learned is not None:
            rewards = {k: float(v) for k, v in learned.record.info["raw_rewards"].items()}
            rewards["weighted"] = float(learned.record.rewards["total"])
        rewards["sparse"] = float(self.settings.reward.goal_reached if reached else 0.0)
        info["rewards"] = rewards
        if terminated or truncated:
            self._done = True
            summary = self._end_run()
            chosen = act > self.actions.stand_still
            info["end_reason"] = self._end_reason(reached, shutdown, chosen, summary)
            # the paper's time to goal: vehicle time from taking control to the end of the run
            info["sim_time_s"] = float(summary.sim_time_s) if summary is not None else None
        reward = rewards[self.settings.env.reward]
        self._last_action, self._last_reward = act, reward
        return self._observation(self._obs, self._percepts), reward, terminated, truncated, info

    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode= to make()")
            return None
        if self._obs is None:
            raise RoverEnvError("render() before reset(): nothing to show yet")
        from mission.gym.render import text_frame, top_view

        if self.render_mode == "ansi":
            return text_frame(self._obs, self._updates, self._last_action, self._last_reward,
                              self.actions, self.trajectory_distance())  # fmt: skip
        r = self.settings.render
        return top_view(self.mission if self._sim is not None else None, self.trajectory,
                        self._obs, self.bounds.range_max_cm, (r.width_px, r.height_px))  # fmt: skip

    def close(self) -> None:
        """End the companion's run (the vehicle left in HOLD) and release the link."""
        self._end_run()
        super().close()

    # -- runs -------------------------------------------------------------------------------

    def _companion_config(self, seed: int) -> CompanionConfig:
        """What campaigns give the companion for this mission (goal threshold, update limit,
        seed), then the env's own: no light-threshold stop when the goal is ground truth."""
        extra = {"companion": self.settings.companion} if self.settings.companion else {}
        cfg = companion_config_for(self.mission, 0, seed, extra)
        if self.settings.goal_by_truth:
            # above the light sensor's largest valid reading: the loop never stops on light
            never = cfg.sensors.light.max_value + UNREACHABLE_MARGIN_COUNTS
            cfg = with_overrides(cfg, {"goal": {"light_threshold": never}})
        return cfg

    def _start_run(self, seed: int) -> CompanionRun:
        config = self._companion_config(seed)
        if self.settings.in_process:
            # the campaigns' own world: same simulator settings, time limit and clocks
            limit = self.mission.limits.max_time_s
            world = virtual_vehicle(self.mission, seed, self.settings.sim, limit)
            self._sim = sim = world.sim
            by_truth = (lambda: sim.truth().goal_reached) if self.settings.goal_by_truth else None
            return CompanionRun(world.link, config, self.humaq_config, goal_reached=by_truth,
                                **world.run_kwargs)  # fmt: skip
        self._sim, url = None, self.settings.env.link
        opener = link_opener(config, url)
        try:
            link = opener()
        except LinkError as exc:
            raise RoverEnvError(f"cannot open link {url!r}: {exc}") from exc
        return CompanionRun(link, config, self.humaq_config, link_factory=opener, connect_url=url)

    def _end_run(self) -> RunSummary | None:
        run, self._run = self._run, None
        if run is None:
            return None
        self.last_summary = run.abort()
        return self.last_summary

    def _at_limit(self, obs: Observation) -> bool:
        # in process the companion's stop_requested ends the run at the time limit itself
        limits = self.mission.limits
        return self._updates >= limits.max_updates or (
            obs.sweep.time_s - self._t0 >= limits.max_time_s
        )

    def _end_reason(
        self, reached: bool, shutdown: bool, chosen: bool, summary: RunSummary | None
    ) -> str:
        if reached:
            return "goal"
        if shutdown:
            return "shutdown" if chosen else "battery_flat"
        if summary is None:
            return UPDATE_LIMIT
        past_time = self._sim is not None and self._sim.time_s >= self.mission.limits.max_time_s
        if summary.end_reason == INTERRUPTED and past_time:
            return TIME_LIMIT  # the stop the env asked for at the mission's time limit
        return summary.end_reason

    # -- what a step returns ----------------------------------------------------------------

    def _observation(self, obs: Observation, percepts: Percepts) -> Any:
        sensors = self.bounds.sensors(obs)
        if self.settings.env.observation == "box":
            return sensors
        return {"sensors": sensors, "state": state_of(percepts)}

    def _info(self, obs: Observation, goal_reached: bool, update_closed: bool) -> dict[str, Any]:
        """The step's info; in process also the ground truth (and the track grows by it)."""
        info: dict[str, Any] = {
            "observation": obs,  # the companion's own data: what campaign methods decide on
            "goal_reached": bool(goal_reached),
            # False when the run ended mid-update (time limit, link lost): nothing to learn
            "update_closed": update_closed,
            "updates": self._updates,
            "vehicle_time_s": float(obs.sweep.time_s),
            "battery_low": bool(obs.battery_low),
            "battery_critical": bool(obs.battery_critical),
            **dict.fromkeys(TRUTH_KEYS),  # no ground truth over a real link
        }
        if self._sim is not None:
            truth = self._sim.truth()
            info.update(
                truth_goal_reached=bool(truth.goal_reached),  # how campaigns judge a run
                lamp_distance_m=float(truth.lamp_distance_m),
                contacts=int(truth.contacts),
                x_m=float(truth.x),
                y_m=float(truth.y),
            )
            self.trajectory.append((info["x_m"], info["y_m"]))
        return info

    @property
    def sim_clock_s(self) -> float | None:
        """The in-process simulator's clock (s since boot, bring-up included); None over a
        real link."""
        return None if self._sim is None else float(self._sim.time_s)

    def trajectory_distance(self) -> float | None:
        """Ground-truth distance to the lamp now (None over a real link)."""
        return None if self._sim is None else float(self._sim.truth().lamp_distance_m)
