"""Orbit-determination (OD) errors: what the policy observes is off, the true state is not."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.wrappers._common import (
    RedrawClock,
    SplitStepWrapper,
    check_non_negative,
    check_period,
    episode_generator,
    scenario_of,
)


class OrbitDeterminationError(SplitStepWrapper):
    """Add uniform position and velocity errors to the observation, held for ``period_s``.

    Each position and velocity component gets an error uniform in ``[-position_error_m, +]`` and
    ``[-velocity_error_m_s, +]`` (scenario frame, converted to the observation's non-dimensional
    units); the mass is observed exactly. The error is drawn at reset and redrawn for the first
    observation whose time is at or after each multiple of ``period_s`` (observations come at step
    boundaries, so a period that is not a multiple of the action interval redraws at the first step
    boundary after it). The environment's true state is untouched: ``info["true_observation"]``
    carries it, and ``info["orbit_determination_error"]`` the error in SI.

    It applies where the policy acts on the observation at step boundaries (zero-order-hold and
    impulsive modes), not in integrated mode: there the network inside the dynamics reads the true
    state, which this wrapper cannot reach.
    """

    def __init__(
        self,
        env: gym.Env,
        position_error_m: float,
        velocity_error_m_s: float,
        period_s: float | None,
    ) -> None:
        super().__init__(env)
        self.position_error_m = check_non_negative("position_error_m", position_error_m)
        self.velocity_error_m_s = check_non_negative("velocity_error_m_s", velocity_error_m_s)
        self.period_s = check_period("period_s", period_s)
        units = scenario_of(env).units
        self._scale = np.array([units.length_m] * 3 + [units.velocity_m_s] * 3)
        self._clock = RedrawClock(self.period_s)
        self._rng = None
        self._error_si = np.zeros(6)

    def _draw(self) -> None:
        self._error_si = np.concatenate(
            [
                self._rng.uniform(-self.position_error_m, self.position_error_m, 3),
                self._rng.uniform(-self.velocity_error_m_s, self.velocity_error_m_s, 3),
            ]
        )

    def _corrupt(self, observation, info):
        true = np.asarray(observation)
        seen = true.astype(np.float64)
        seen[:6] += self._error_si / self._scale
        info = dict(info)
        info["true_observation"] = true
        info["orbit_determination_error"] = self._error_si.copy()
        return seen.astype(true.dtype), info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._rng = episode_generator(self, seed)
        self._clock.restart()
        self._draw()
        return self._corrupt(observation, info)

    def step_before(self, action):
        if self._rng is None:
            raise RuntimeError("step() called before reset()")
        return action

    def step_after(self, observation, reward, terminated, truncated, info):
        if self._clock.due(float(info["time_of_flight_s"])):
            self._draw()
        observation, info = self._corrupt(observation, info)
        return observation, reward, terminated, truncated, info
