"""The time of flight appended to the observation: the input a clock network reads last."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.wrappers._common import scenario_of


class TimeOfFlightObservation(gym.Wrapper):
    """Append the time of flight, non-dimensional (``info["time_of_flight_s"]`` over the
    scenario's time unit), to every observation.

    The observation becomes what a clock network (``GCNet(time_input=True)``,
    :mod:`spacegc_envs.gcnet`) takes, so a policy or an RL library's actor on observations sees the
    clock of a fixed-time problem. The observation space gets one more component, in
    [0, time limit]. Orbit-determination errors perturb the observed position and velocity only,
    so the two wrappers stack in either order; the clock itself is exact.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"TimeOfFlightObservation needs a flat Box observation, got {space}")
        scenario = scenario_of(env)
        self._time_unit_s = scenario.units.time_s
        limit = scenario.time_of_flight_limit_s / self._time_unit_s
        self.observation_space = gym.spaces.Box(
            low=np.append(space.low, 0.0).astype(space.dtype),
            high=np.append(space.high, limit).astype(space.dtype),
            dtype=space.dtype,
        )

    def _with_clock(self, observation, info):
        clock = info["time_of_flight_s"] / self._time_unit_s
        return np.append(observation, clock).astype(self.observation_space.dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        return self._with_clock(observation, info), info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self._with_clock(observation, info), reward, terminated, truncated, info
