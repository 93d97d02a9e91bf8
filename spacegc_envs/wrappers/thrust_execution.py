"""Thrust-execution (EX) errors: a random error vector added to the commanded thrust direction."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from spacegc_envs.wrappers._common import (
    RedrawClock,
    SplitStepWrapper,
    check_non_negative,
    check_period,
    episode_generator,
    set_actuator_fault,
)


def sample_thrust_error(
    rng: np.random.Generator, thrust_error_fraction: float, distribution: str = "shell"
) -> np.ndarray:
    """One relative thrust error vector (3,): a uniform direction and a random magnitude.

    ``"shell"`` (default): magnitude uniform in [0, thrust_error_fraction]; ``"ball"``: the vector
    uniform in the ball of that radius (magnitude thrust_error_fraction * U^(1/3)).
    """
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    u = rng.random()
    magnitude = thrust_error_fraction * (u ** (1.0 / 3.0) if distribution == "ball" else u)
    return magnitude * direction


class ThrustExecutionError(SplitStepWrapper):
    """Thrust-execution errors: applied thrust ``alpha T_max (u + e)``, ``e`` redrawn every period.

    ``e`` is a relative error vector with a direction uniform over the sphere and a magnitude of
    at most ``thrust_error_fraction`` (0.10 = the paper's "10 %"), so the applied thrust differs from
    the command by up to that fraction in magnitude and by up to asin(fraction) in direction; the
    mass flow follows the commanded throttle. The paper says "uniform spherical errors of magnitude
    +-dT %": we read it as a uniform direction with a magnitude uniform in [0, dT]
    (``distribution="shell"``, the default); ``distribution="ball"`` draws ``e`` uniform in the ball
    of radius dT instead (magnitudes concentrate near dT: median 0.79 dT).

    ``e`` is drawn at reset and redrawn at the first step starting at or after each multiple of
    ``period_s`` (``None``: once per episode). It acts through ``set_actuator_error``, so it applies
    in every control mode (zero-order hold and integrated are tested). The step ``info`` gets
    ``thrust_execution_error`` (the ``e`` of that step).
    """

    DISTRIBUTIONS: ClassVar[tuple[str, ...]] = ("shell", "ball")

    def __init__(
        self,
        env: gym.Env,
        thrust_error_fraction: float,
        period_s: float | None,
        distribution: str = "shell",
    ) -> None:
        super().__init__(env)
        self.thrust_error_fraction = check_non_negative(
            "thrust_error_fraction", thrust_error_fraction
        )
        if self.thrust_error_fraction >= 1.0:
            raise ValueError(
                f"thrust_error_fraction must be below 1 (an error smaller than the thrust), "
                f"got {thrust_error_fraction!r}"
            )
        if distribution not in self.DISTRIBUTIONS:
            raise ValueError(
                f"distribution {distribution!r} is unknown; use one of {self.DISTRIBUTIONS}"
            )
        self.distribution = distribution
        self.period_s = check_period("period_s", period_s)
        self._clock = RedrawClock(self.period_s)
        self._rng = None
        self._error = np.zeros(3)
        self._step_error = np.zeros(3)  # the error applied during the current step
        self._time_s = 0.0

    def _draw(self) -> None:
        self._error = sample_thrust_error(self._rng, self.thrust_error_fraction, self.distribution)
        set_actuator_fault(self, thrust_error=self._error)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._rng = episode_generator(self, seed)
        self._time_s = float(info.get("time_of_flight_s", 0.0))
        self._clock.restart()
        self._draw()
        return observation, info

    def step_before(self, action):
        if self._rng is None:
            raise RuntimeError("step() called before reset()")
        if self._clock.due(self._time_s):
            self._draw()
        else:
            # Re-applied each step: another wrapper may have changed the actuator meanwhile.
            set_actuator_fault(self, thrust_error=self._error)
        self._step_error = self._error.copy()
        return action

    def step_after(self, observation, reward, terminated, truncated, info):
        self._time_s = float(info["time_of_flight_s"])
        info = dict(info)
        info["thrust_execution_error"] = self._step_error
        return observation, reward, terminated, truncated, info
