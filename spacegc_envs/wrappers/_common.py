"""Helpers shared by the uncertainty wrappers: validation, per-episode generators, redraw clocks,
and the actuator-fault bookkeeping that lets several wrappers share one environment's actuator.

Nothing here is public API; the wrappers document the behaviour these helpers implement.
"""

from __future__ import annotations

import math
import weakref
import zlib
from typing import Any

import gymnasium as gym
import numpy as np


class SplitStepWrapper(gym.Wrapper):
    """A wrapper whose step is ``step_after(*env.step(step_before(action)))``.

    Written this way, a wrapper also works on the lanes of the batched vector env
    (:class:`spacegc_envs.envs.batched_vector_env.BatchedVectorEnv`, ``lane_wrappers=``), which
    runs every lane's ``step_before`` chain, integrates all lanes together, then runs their
    ``step_after`` chains. ``step_before`` may act on the environment (actuator faults) and
    returns the action passed on; ``step_after`` returns the step's result passed up.
    """

    def step(self, action):
        return self.step_after(*self.env.step(self.step_before(action)))

    def step_before(self, action):
        return action

    def step_after(self, observation, reward, terminated, truncated, info):
        return observation, reward, terminated, truncated, info


# Relative slack when comparing a step's start time with a redraw time: the environment's clock is
# a float sum of action intervals, so 28 steps of 1 day may end a hair before 28 days.
TIME_SLACK = 1e-9


def check_non_negative(name: str, value: Any) -> float:
    """``value`` as a float, or a ValueError naming ``name`` and the bad value."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number >= 0, got {value!r}") from None
    if not (math.isfinite(number) and number >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def check_period(name: str, value: Any) -> float:
    """A redraw period: positive, or ``math.inf`` / ``None`` for "once per episode"."""
    if value is None:
        return math.inf
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number (or None), got {value!r}") from None
    if not (number > 0.0):  # also False for NaN
        raise ValueError(f"{name} must be a positive number (or None), got {value!r}")
    return number


def check_probability(name: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}") from None
    if not (0.0 <= number <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return number


def scenario_of(env: gym.Env):
    """The :class:`~spacegc_envs.scenarios.Scenario` of a (wrapped) SpaceGC environment."""
    scenario = getattr(env.unwrapped, "scenario", None)
    if scenario is None:
        raise TypeError(
            f"{type(env.unwrapped).__name__} is not a SpaceGC environment (it has no scenario)"
        )
    return scenario


def episode_generator(wrapper: gym.Wrapper, seed: int | None) -> np.random.Generator:
    """The wrapper's own generator for one episode.

    With an explicit ``seed`` it depends only on (seed, wrapper class), so each kind of error has
    the same realisation whatever other wrappers are stacked and whatever the policy does (the
    Monte Carlo evaluation relies on this). Without a seed it is spawned from the environment's
    ``np_random`` (one draw), which ``reset(seed=...)`` seeded: a sequence of episodes after one
    seeded reset is reproducible too.
    """
    tag = zlib.crc32(type(wrapper).__name__.encode())
    if seed is not None:
        return np.random.default_rng(np.random.SeedSequence([int(seed), tag]))
    entropy = int(wrapper.np_random.integers(0, 2**63 - 1))
    return np.random.default_rng(np.random.SeedSequence([entropy, tag]))


class RedrawClock:
    """Redraw times k * period_s (k = 1, 2, ...) checked on step boundaries.

    A redraw is due at the first step that *starts* at or after the next redraw time; when a step
    jumps over several redraw times, one redraw happens and the clock moves past all of them (the
    grid stays anchored at multiples of the period, so it never drifts).
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._next_s = period_s

    def restart(self) -> None:
        self._next_s = self.period_s

    def due(self, time_s: float) -> bool:
        if math.isinf(self.period_s):
            return False
        slack = TIME_SLACK * self.period_s
        if time_s < self._next_s - slack:
            return False
        self._next_s = (math.floor((time_s + slack) / self.period_s) + 1) * self.period_s
        return True


# Several wrappers may act on one actuator (an outage and an execution error together): each keeps
# its own contribution here, and the environment gets their combination (the engine is on only if
# no wrapper has it off; the execution errors add up).
_FAULTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def set_actuator_fault(
    wrapper: gym.Wrapper,
    *,
    engine_on: bool = True,
    thrust_error: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
) -> None:
    base = wrapper.env.unwrapped
    if not hasattr(base, "set_actuator_error"):
        raise TypeError(
            f"{type(base).__name__} has no set_actuator_error(); the thrust wrappers need a "
            "SpaceGC environment"
        )
    contributions = _FAULTS.setdefault(base, weakref.WeakKeyDictionary())
    contributions[wrapper] = (bool(engine_on), np.asarray(thrust_error, dtype=float))
    engine = all(on for on, _ in contributions.values())
    error = np.sum([e for _, e in contributions.values()], axis=0)
    base.set_actuator_error(engine_on=engine, thrust_error=tuple(float(c) for c in error))


def clear_actuator_faults(env: gym.Env) -> None:
    """Forget every wrapper's actuator contribution on ``env`` (for a new wrapper stack on it)."""
    base = env.unwrapped
    _FAULTS.pop(base, None)
    if hasattr(base, "set_actuator_error"):
        base.set_actuator_error(engine_on=True, thrust_error=(0.0, 0.0, 0.0))
