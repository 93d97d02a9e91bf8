"""Reward redistribution (the paper's Section "Reward Redistribution"), causal and N + D forms.

The paper's schematic: propagate N + D steps, keep the first N (chosen after the fact, e.g. at the
closest approach to the target), discard the D others, and give kept step i the reward
``r_o dt_i / t_N`` and step N, in addition, ``r_x``, where r_o and r_x are the objective and
terminal rewards of the truncated trajectory (as if it had ended after step N). With discount 1 the
return from the step that starts at time t is then ``r_x + r_o (t_N - t) / t_N``: ``r_x + r_o`` from
the first step, tending to ``r_x`` at the last state, whatever the number and lengths of the steps
that cut the same trajectory (tested).

Index convention (the schematic's own indices are loose): step i of an episode is the transition
from the observation at time ``t_(i-1)`` to the one at ``t_i`` (``t_0 = 0``), of duration
``dt_i = t_i - t_(i-1)``; the schematic's "return r_x" at step N is the value of the final state.

Two forms:

* :class:`CausalRewardRedistribution`: the form whose rewards are known as they accrue, for
  on-line learners. For the time objective r_o = -t_N / t_f, so ``r_o dt_i / t_N = -dt_i / t_f``:
  it is causal, with the normaliser t_f a parameter (``time_scale_s``). For the mass objective the
  paper's split needs the whole episode, so the causal form is the per-step delta-v
  ``Isp g0 log(m_i / m_(i-1))``, which sums to the same r_o.
* :func:`redistribute_rewards` / :func:`redistribute_episode`: the N + D form over a recorded
  episode, a pure function. :class:`RedistributionRecorder` records what it needs in each step's
  ``info``; :mod:`spacegc_envs.integrations.sb3_n_plus_d` and :mod:`spacegc_envs.integrations.torchrl_n_plus_d`
  apply it inside stable-baselines3's rollout collection and to TorchRL batches.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.rewards import fuel_optimal_terminal_reward, scenario_time_optimal_terminal_reward
from spacegc_envs.targets import make_target
from spacegc_envs.wrappers._common import SplitStepWrapper, scenario_of

# Keys that RedistributionRecorder puts in every step's info (scalars), in this order.
RECORD_KEYS = (
    "step_duration_s",
    "objective_reward",
    "terminal_reward_if_stopped",
    "distance_to_target_m",
)


class CausalRewardRedistribution(SplitStepWrapper):
    """The causal step-wise redistribution, with its normaliser as a parameter.

    Time objective: step i gives ``-dt_i / time_scale_s`` (default the scenario's
    ``objective_time_scale_s``, the paper's t_f), plus r_x in the last step. Mass objective: step i
    gives its delta-v share ``Isp g0 log(m_i / m_(i-1))``, plus r_x in the last step, both divided
    by ``delta_v_scale_m_s`` (default 1: rewards in m/s, as the environment emits them). The
    episode sum is the paper's r_o + r_x (with its normaliser). Giving the normaliser of the
    other objective is an error. Works in any control mode (it reads only rewards and ``info``).
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        time_scale_s: float | None = None,
        delta_v_scale_m_s: float | None = None,
    ) -> None:
        super().__init__(env)
        scenario = scenario_of(env)
        self.objective = scenario.objective
        if self.objective == "time" and delta_v_scale_m_s is not None:
            raise ValueError(
                f"delta_v_scale_m_s={delta_v_scale_m_s!r} given for the time objective of "
                f"{scenario.name!r}; use time_scale_s"
            )
        if self.objective == "mass" and time_scale_s is not None:
            raise ValueError(
                f"time_scale_s={time_scale_s!r} given for the mass objective of "
                f"{scenario.name!r}; use delta_v_scale_m_s"
            )
        scale = time_scale_s if self.objective == "time" else delta_v_scale_m_s
        default = scenario.objective_time_scale_s if self.objective == "time" else 1.0
        scale = default if scale is None else scale
        if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
            name = "time_scale_s" if self.objective == "time" else "delta_v_scale_m_s"
            raise ValueError(f"{name} must be a positive number, got {scale!r}")
        self.scale = float(scale)
        self._time_s = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._time_s = float(info.get("time_of_flight_s", 0.0))
        return observation, info

    def step_after(self, observation, reward, terminated, truncated, info):
        t = float(info["time_of_flight_s"])
        terminal = float(info.get("terminal_reward", 0.0)) if (terminated or truncated) else 0.0
        if self.objective == "time":
            reward = -(t - self._time_s) / self.scale + terminal
        else:
            # The environment's step reward is the delta-v share (+ r_x in the last step).
            reward = float(reward) / self.scale
        self._time_s = t
        return observation, reward, terminated, truncated, info


class RedistributionRecorder(SplitStepWrapper):
    """Record, in every step's ``info``, what the N + D redistribution needs (:data:`RECORD_KEYS`).

    ``step_duration_s`` (dt_i), ``objective_reward`` (the step's r_o share: the environment's reward
    without r_x), ``terminal_reward_if_stopped`` (r_x of the state after this step, as if the
    episode ended there: the environment's own r_x in the last step) and
    ``distance_to_target_m``. Put it directly on the environment (below any observation-error
    wrapper: it reads ``info["true_observation"]`` when present, the observation otherwise). For
    the mass objective r_x costs one Lambert solve per step (about 0.3 ms).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        s = scenario_of(env)
        self.scenario = s
        u = s.units
        self._target = make_target(
            s.target_motion,
            np.array(s.target_position_m) / u.length_m,
            np.array(s.target_velocity_m_s) / u.velocity_m_s,
        )
        self._time_s = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._time_s = float(info.get("time_of_flight_s", 0.0))
        return observation, info

    def terminal_reward_at(self, time_s: float, state: np.ndarray) -> tuple[float, float]:
        """(r_x, distance to the target in m) of a non-dimensional state at ``time_s``."""
        s, u = self.scenario, self.scenario.units
        t = time_s / u.time_s
        state = np.asarray(state, dtype=float)
        target_r, target_v = self._target.state_at(t)
        e_r = float(np.linalg.norm(state[:3] - target_r)) * u.length_m
        e_v = float(np.linalg.norm(state[3:6] - target_v)) * u.velocity_m_s
        if s.objective == "time":
            r_x = scenario_time_optimal_terminal_reward(s, e_r, e_v)
        else:
            r_x = fuel_optimal_terminal_reward(
                s, self._target, t, state[:3].copy(), state[3:6].copy(), state[6] * u.mass_kg
            ).reward_m_s
        return r_x, e_r

    def step_after(self, observation, reward, terminated, truncated, info):
        t = float(info["time_of_flight_s"])
        info = dict(info)
        state = info.get("true_observation", observation)
        r_x, distance = self.terminal_reward_at(t, state)
        reward_o = float(reward)
        if terminated or truncated:
            r_x = float(info["terminal_reward"])
            reward_o -= r_x
        # numpy scalars: TorchRL's info reader needs a dtype.
        info["step_duration_s"] = np.float64(t - self._time_s)
        info["objective_reward"] = np.float64(reward_o)
        info["terminal_reward_if_stopped"] = np.float64(r_x)
        info["distance_to_target_m"] = np.float64(distance)
        self._time_s = t
        return observation, reward, terminated, truncated, info


# ---------------------------------------------------------------------------------------------
# The N + D form: pure functions over a recorded episode.


@dataclass(frozen=True)
class Redistribution:
    """The N + D redistribution of one recorded episode of N + D steps.

    ``rewards`` has one entry per recorded step (zero for the discarded ones), ``kept`` is the mask
    of the first N steps; ``objective_reward`` and ``terminal_reward`` are r_o and r_x at step N.
    """

    rewards: np.ndarray
    kept: np.ndarray
    kept_steps: int
    objective_reward: float
    terminal_reward: float

    @property
    def discarded_steps(self) -> int:
        return len(self.rewards) - self.kept_steps


def redistribute_rewards(
    step_durations_s: Sequence[float],
    objective_reward: float,
    terminal_reward: float,
    kept_steps: int | None = None,
) -> np.ndarray:
    """The paper's redistributed rewards: ``r_o dt_i / t_N`` for i <= N, plus ``r_x`` at step N.

    ``objective_reward`` and ``terminal_reward`` are r_o and r_x of the trajectory truncated after
    ``kept_steps`` = N steps (default: all of them); steps after N get 0 (they are discarded, see
    :class:`Redistribution` for the mask).

    >>> redistribute_rewards([1.0, 1.0, 2.0, 5.0], objective_reward=-4.0, terminal_reward=-1.0,
    ...                      kept_steps=3).tolist()
    [-1.0, -1.0, -3.0, 0.0]
    """
    durations = np.asarray(step_durations_s, dtype=float)
    if durations.ndim != 1 or len(durations) == 0:
        raise ValueError(f"step_durations_s must be a non-empty 1-D sequence, got {durations!r}")
    if not np.all(np.isfinite(durations)) or np.any(durations < 0):
        raise ValueError(f"step_durations_s must be finite and >= 0, got {durations.tolist()}")
    n = len(durations) if kept_steps is None else int(kept_steps)
    if not (1 <= n <= len(durations)):
        raise ValueError(f"kept_steps must be in [1, {len(durations)}], got {kept_steps!r}")
    t_n = float(durations[:n].sum())
    if not t_n > 0:
        raise ValueError("the kept steps last no time (t_N = 0): nothing to redistribute over")
    rewards = np.zeros(len(durations))
    rewards[:n] = objective_reward * durations[:n] / t_n
    rewards[n - 1] += terminal_reward
    return rewards


def closest_approach(record: Mapping[str, np.ndarray]) -> int:
    """N at the closest approach: the first step whose end state is nearest the target."""
    return int(np.argmin(np.asarray(record["distance_to_target_m"]))) + 1


def full_episode(record: Mapping[str, np.ndarray]) -> int:
    """N = N + D: keep every step (D = 0)."""
    return len(record["step_duration_s"])


def best_total_reward(record: Mapping[str, np.ndarray]) -> int:
    """N maximising the truncated episode's r_o + r_x (the first of equal ones)."""
    objective = np.cumsum(np.asarray(record["objective_reward"], dtype=float))
    return int(np.argmax(objective + np.asarray(record["terminal_reward_if_stopped"]))) + 1


TRUNCATION_RULES: dict[str, Callable[[Mapping[str, np.ndarray]], int]] = {
    "closest_approach": closest_approach,
    "full_episode": full_episode,
    "best_total_reward": best_total_reward,
}


def _rule(rule: str | Callable) -> Callable[[Mapping[str, np.ndarray]], int]:
    if callable(rule):
        return rule
    if rule not in TRUNCATION_RULES:
        raise ValueError(f"unknown truncation rule {rule!r}; known are {sorted(TRUNCATION_RULES)}")
    return TRUNCATION_RULES[rule]


def redistribute_episode(
    record: Mapping[str, Sequence[float]], rule: str | Callable = "closest_approach"
) -> Redistribution:
    """The N + D redistribution of a recorded episode (:data:`RECORD_KEYS` arrays, one per step).

    ``rule`` picks N from the record: a name in :data:`TRUNCATION_RULES` or a callable
    ``record -> N``. r_o at N is the sum of the first N ``objective_reward`` shares (time:
    -t_N / t_f; mass: Isp g0 log(m_N / m_0)); r_x is ``terminal_reward_if_stopped`` at N.
    """
    arrays = {k: np.asarray(record[k], dtype=float) for k in RECORD_KEYS if k in record}
    missing = [
        k
        for k in ("step_duration_s", "objective_reward", "terminal_reward_if_stopped")
        if k not in arrays
    ]
    if missing:
        raise ValueError(f"the record lacks {missing}; record episodes with RedistributionRecorder")
    n = _rule(rule)(arrays)
    steps = len(arrays["step_duration_s"])
    if not (1 <= n <= steps):
        raise ValueError(f"truncation rule {rule!r} chose N = {n!r}, outside [1, {steps}]")
    r_o = float(arrays["objective_reward"][:n].sum())
    r_x = float(arrays["terminal_reward_if_stopped"][n - 1])
    rewards = redistribute_rewards(arrays["step_duration_s"], r_o, r_x, n)
    kept = np.arange(steps) < n
    return Redistribution(rewards, kept, n, r_o, r_x)


def returns_to_go(rewards: Sequence[float], gamma: float = 1.0) -> np.ndarray:
    """Discounted returns ``R_i = sum_j gamma^(j - i) r_j`` (the paper's Eq. for R_i)."""
    out = np.zeros(len(rewards))
    running = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        running = float(rewards[i]) + gamma * running
        out[i] = running
    return out


def episode_records(infos: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """The record of one episode from its step infos (from :class:`RedistributionRecorder`)."""
    return {k: np.array([float(info[k]) for info in infos]) for k in RECORD_KEYS}
