"""Missed thrust: random engine outages (the paper's ZOH case, p_ZOH and Delta p_ZOH)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym

from spacegc_envs.wrappers._common import (
    TIME_SLACK,
    SplitStepWrapper,
    check_non_negative,
    check_probability,
    episode_generator,
    set_actuator_fault,
)


class MissedThrust(SplitStepWrapper):
    """Thrust outages: at each action step an outage starts with ``probability_per_step``.

    An outage that starts at a step beginning at time t switches the engine off (no thrust, no
    mass flow) for every step that starts before ``t + outage_duration_s``; the engine is back at
    the first step starting at or after that time (so with a 1-day step and 7 days, 7 steps are
    lost). A draw is made at every step, outage or not, so the realisation is a fixed sequence per
    seed; a new outage during one extends it to 7 days after its own start.

    It acts through ``set_actuator_error`` at step boundaries, so it applies in every control
    mode (zero-order hold and integrated are tested). The step ``info``
    gets ``missed_thrust`` (bool: the engine was off during that step).
    """

    def __init__(self, env: gym.Env, probability_per_step: float, outage_duration_s: float) -> None:
        super().__init__(env)
        self.probability_per_step = check_probability("probability_per_step", probability_per_step)
        self.outage_duration_s = check_non_negative("outage_duration_s", outage_duration_s)
        self._rng = None
        self._time_s = 0.0
        self._outage_end_s = -math.inf
        self._engine_on = True  # during the current step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._rng = episode_generator(self, seed)
        self._time_s = float(info.get("time_of_flight_s", 0.0))
        self._outage_end_s = -math.inf
        set_actuator_fault(self, engine_on=True)
        return observation, info

    def step_before(self, action):
        if self._rng is None:
            raise RuntimeError("step() called before reset()")
        t = self._time_s
        if self._rng.random() < self.probability_per_step:
            self._outage_end_s = max(self._outage_end_s, t + self.outage_duration_s)
        slack = TIME_SLACK * max(self.outage_duration_s, 1.0)
        self._engine_on = not (t < self._outage_end_s - slack)
        set_actuator_fault(self, engine_on=self._engine_on)
        return action

    def step_after(self, observation, reward, terminated, truncated, info):
        self._time_s = float(info["time_of_flight_s"])
        info = dict(info)
        info["missed_thrust"] = not self._engine_on
        return observation, reward, terminated, truncated, info
