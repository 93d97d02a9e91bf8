"""Microseconds per ``env.step`` through ``gymnasium.make``, against the same step with scipy.

    python benchmarks/step_speed.py [--steps 20000] [--scipy-steps 300]

For each environment: zero-order hold, uniformly random actions drawn before timing (drawing them
costs more than a step), resets included when an episode ends. The scipy version integrates the
same equations (numpy right-hand side, the same terminal events as scipy event functions) with
``solve_ivp(DOP853)`` at rtol = 1e-13, the tightest it reaches reliably, from the same states,
and the script reports how far each integrator lands from the other, in the same run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import numpy as np
from scipy.integrate import solve_ivp

import spacegc_envs
from spacegc_envs.scenarios import SphereEvent


def time_gymnasium_steps(env_id: str, n_steps: int) -> tuple[float, int]:
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(4096, *env.action_space.shape)).astype(np.float32)
    env.reset(seed=0)
    for k in range(200):  # warm-up (and the passive checker's first-step checks)
        *_, terminated, truncated, _ = env.step(actions[k])
        if terminated or truncated:
            env.reset()
    env.reset(seed=0)
    episodes = 0
    start = time.perf_counter()
    for k in range(n_steps):
        _, _, terminated, truncated, _ = env.step(actions[k & 4095])
        if terminated or truncated:
            env.reset()
            episodes += 1
    return (time.perf_counter() - start) / n_steps * 1e6, episodes


class ScipyStep:
    """The environment's ZOH step, written with scipy: same equations, same events."""

    def __init__(self, env) -> None:
        self.env = env
        c = env.constants
        self.omega, self.c_t, self.c_m = c.omega, c.thrust_acceleration, c.mass_flow
        s = env.scenario
        length = env.units.length_m
        events = []
        if isinstance(s.event, SphereEvent):
            radius = s.event.radius_m / length
            target = env._target

            def sphere(t, y):
                return np.sum((y[:3] - target.state_at(t)[0]) ** 2) - radius**2

            events.append(sphere)
        else:
            model, level = env.terminal_events.surface_model, env.terminal_events.surface_level_m

            def surface(t, y):
                return (model.altitude(y[:3] * length) - level) / length

            events.append(surface)
        if s.crash_radius_m is not None:
            crash = s.crash_radius_m / length
            events.append(lambda t, y: y[:3] @ y[:3] - crash**2)
        escape = s.escape_radius_m / length
        events.append(lambda t, y: escape**2 - y[:3] @ y[:3])
        for event in events:
            event.terminal, event.direction = True, -1
        self.events = events

    def rhs(self, t, y, throttle, direction):
        r, v = y[:3], y[3:6]
        w = self.omega
        mass = y[6] if self.c_m is not None else 1.0
        a = -r / (r @ r) ** 1.5 + self.c_t * throttle / mass * direction
        a[0] += 2 * w * v[1] + w * w * r[0]
        a[1] += -2 * w * v[0] + w * w * r[1]
        out = np.concatenate([v, a])
        return out if self.c_m is None else np.append(out, -self.c_m * throttle)

    def step(self, state, t0, t1, throttle, direction):
        solution = solve_ivp(
            lambda t, y: self.rhs(t, y, throttle, direction),
            (t0, t1),
            state,
            method="DOP853",
            rtol=1e-13,
            atol=1e-13 * np.abs(state).max(),
            events=self.events,
        )
        return solution.y[:, -1], solution.t[-1]


def compare_with_scipy(env_id: str, n_steps: int) -> tuple[float, float]:
    """(microseconds per scipy step, max relative state difference to heyoka's step)."""
    env = gym.make(env_id).unwrapped
    scipy_step = ScipyStep(env)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    elapsed, worst, done = 0.0, 0.0, 0
    while done < n_steps:
        action = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        state, t0 = env._state.copy(), env._integrator.time
        t1 = min(t0 + env._step_interval, env._time_limit)
        env._control.apply(np.asarray(action, dtype=float), t1 - t0)
        throttle, direction = float(env._pars[0]), np.array(env._pars[1:4])
        start = time.perf_counter()
        y, _ = scipy_step.step(state, t0, t1, throttle, direction)
        elapsed += time.perf_counter() - start
        _, _, terminated, truncated, _ = env.step(action)
        worst = max(worst, float(np.max(np.abs(y - env._state)) / np.abs(env._state).max()))
        done += 1
        if terminated or truncated:
            env.reset()
    return elapsed / n_steps * 1e6, worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--scipy-steps", type=int, default=300)
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or '?'}; "
        f"Python {platform.python_version()}; numpy {np.__version__}; gymnasium {gym.__version__}"
    )
    print(
        f"command: python benchmarks/step_speed.py --steps {args.steps} --scipy-steps {args.scipy_steps}\n"
    )
    print(
        "| environment | us/step (gymnasium.make) | episodes | us/step scipy DOP853 | ratio | max rel. diff |"
    )
    print("|---|---|---|---|---|---|")
    for env_id in spacegc_envs.env_ids():
        ours, episodes = time_gymnasium_steps(env_id, args.steps)
        theirs, difference = compare_with_scipy(env_id, args.scipy_steps)
        print(
            f"| {env_id} | {ours:.2f} | {episodes} | {theirs:.1f} | {theirs / ours:.0f} | {difference:.1e} |"
        )


if __name__ == "__main__":
    main()
