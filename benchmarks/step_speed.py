"""Microseconds per ``env.step`` through ``gymnasium.make``, against the same step with scipy.

    python benchmarks/step_speed.py [--steps 20000] [--scipy-steps 300] [--envs ID ...]

For each environment: zero-order hold, uniformly random actions drawn before timing (drawing them
costs more than a step), resets included when an episode ends.

The reference is a careful scipy version of the same step: ``solve_ivp(DOP853)`` at rtol = 1e-10
with an absolute tolerance scaled to the state (per component: 1e-10 |r0| for the positions,
1e-10 |v0| for the velocities, 1e-10 for the mass, r0 and v0 the step's initial position and
velocity), a right-hand side in scalar math (plain Python floats, no numpy call inside it), the
same terminal events as scipy event functions (written in scalar math too; a landing's surface
model is evaluated only inside the sphere that bounds the event level set, as the environment's
staged integrators do). It integrates from the same states with the same held control, and the
script prints how far its final state lands from the environment's (largest component difference
over the largest state component), in the same run: it must agree to about 1e-8.

The former reference (a numpy right-hand side with ``np.cross``-style vector operations and
``np.concatenate``, rtol = 1e-13 and one absolute tolerance for all components) is reported
alongside as "numpy RHS": it costs more per step than the careful one, so it flatters the suite.
``--scipy-steps 0`` skips both references.

``--tolerances 1e-14 1e-12 1e-10`` measures instead what heyoka's tolerance costs and changes in
zero-order hold (issue 14's item 2): for each tolerance, the Taylor order of each event stage,
CPU microseconds per step, and over ``--episodes`` whole episodes (ZEM/ZEV guidance plus N(0, 0.3)
noise, the same noise at every tolerance, so that landings land) against machine epsilon: the
largest state difference relative to the largest state component, how many outcomes differ, and
the largest differences of the return, of the final position error (m) and velocity error (m/s).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import gymnasium as gym
import numpy as np
from scipy.integrate import solve_ivp

import spacegc_envs
from spacegc_envs.scenarios import SphereEvent

# The careful reference's tolerances (see the module docstring).
CAREFUL_RTOL = 1e-10
CAREFUL_ATOL_SCALE = 1e-10
# The former reference's.
NUMPY_RTOL = 1e-13


def time_gymnasium_steps(env_id: str, n_steps: int) -> tuple[float, int]:
    """(microseconds per ``env.step``, episodes ended) over ``n_steps`` steps."""
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(4096, *env.action_space.shape)).astype(np.float32)
    env.reset(seed=0)
    for k in range(min(200, n_steps)):  # warm-up (and the passive checker's first-step checks)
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
    """The environment's ZOH step written with scipy: the same equations and the same events.

    ``careful=True``: scalar-math right-hand side and events, rtol 1e-10 and an absolute tolerance
    scaled to the state. ``careful=False``: the former numpy right-hand side at rtol 1e-13.
    """

    def __init__(self, env, careful: bool = True) -> None:
        self.careful = careful
        c = env.constants
        self.omega, self.c_t, self.c_m = c.omega, c.thrust_acceleration, c.mass_flow
        s = env.scenario
        length = env.units.length_m
        events = []
        if isinstance(s.event, SphereEvent):
            radius_squared = (s.event.radius_m / length) ** 2
            target = env.unwrapped._target

            if careful:

                def sphere(t, y):
                    x, y_, z = y[:3].tolist()
                    tx, ty, tz = target.state_at(t)[0].tolist()
                    return (x - tx) ** 2 + (y_ - ty) ** 2 + (z - tz) ** 2 - radius_squared

            else:

                def sphere(t, y):
                    return np.sum((y[:3] - target.state_at(t)[0]) ** 2) - radius_squared

            events.append(sphere)
        else:
            terminal = env.unwrapped.terminal_events
            model, level = terminal.surface_model, terminal.surface_level_m
            bound_squared = terminal.bounding_radius**2

            if careful:

                def surface(t, y):
                    # Outside the bounding sphere the altitude exceeds the level everywhere:
                    # any positive value there keeps the sign, without evaluating the model.
                    x, y_, z = y[:3].tolist()
                    r2 = x * x + y_ * y_ + z * z
                    if r2 > bound_squared:
                        return r2 - bound_squared + 1.0
                    return (float(model.altitude(y[:3] * length)) - level) / length

            else:

                def surface(t, y):
                    return (model.altitude(y[:3] * length) - level) / length

            events.append(surface)
        if s.crash_radius_m is not None:
            crash_squared = (s.crash_radius_m / length) ** 2
            events.append(lambda t, y: self._radius_squared(y) - crash_squared)
        escape_squared = (s.escape_radius_m / length) ** 2
        events.append(lambda t, y: escape_squared - self._radius_squared(y))
        for event in events:
            event.terminal, event.direction = True, -1
        self.events = events

    def _radius_squared(self, y) -> float:
        if self.careful:
            x, y_, z = y[:3].tolist()
            return x * x + y_ * y_ + z * z
        return y[:3] @ y[:3]

    def careful_rhs(self, throttle: float, direction):
        """The right-hand side for one held control, in plain floats."""
        w, w2 = self.omega, self.omega * self.omega
        ux, uy, uz = (float(d) for d in direction)
        c_m = self.c_m
        thrust = self.c_t * float(throttle)
        mass_rate = None if c_m is None else -c_m * float(throttle)

        if mass_rate is None:

            def rhs(t, state):
                x, y, z, vx, vy, vz = state.tolist()
                r2 = x * x + y * y + z * z
                k = 1.0 / (r2 * math.sqrt(r2))
                return [
                    vx,
                    vy,
                    vz,
                    -x * k + thrust * ux + 2.0 * w * vy + w2 * x,
                    -y * k + thrust * uy - 2.0 * w * vx + w2 * y,
                    -z * k + thrust * uz,
                ]

        else:

            def rhs(t, state):
                x, y, z, vx, vy, vz, m = state.tolist()
                r2 = x * x + y * y + z * z
                k = 1.0 / (r2 * math.sqrt(r2))
                a = thrust / m
                return [
                    vx,
                    vy,
                    vz,
                    -x * k + a * ux + 2.0 * w * vy + w2 * x,
                    -y * k + a * uy - 2.0 * w * vx + w2 * y,
                    -z * k + a * uz,
                    mass_rate,
                ]

        return rhs

    def numpy_rhs(self, t, y, throttle, direction):
        r, v = y[:3], y[3:6]
        w = self.omega
        mass = y[6] if self.c_m is not None else 1.0
        a = -r / (r @ r) ** 1.5 + self.c_t * throttle / mass * direction
        a[0] += 2 * w * v[1] + w * w * r[0]
        a[1] += -2 * w * v[0] + w * w * r[1]
        out = np.concatenate([v, a])
        return out if self.c_m is None else np.append(out, -self.c_m * throttle)

    def step(self, state, t0, t1, throttle, direction):
        """The state at ``t1`` (or at the first terminal event) from ``state`` at ``t0``."""
        if self.careful:
            atol = np.empty_like(state)
            atol[:3] = CAREFUL_ATOL_SCALE * math.sqrt(float(state[:3] @ state[:3]))
            atol[3:6] = CAREFUL_ATOL_SCALE * math.sqrt(float(state[3:6] @ state[3:6]))
            atol[6:] = CAREFUL_ATOL_SCALE
            fun, rtol = self.careful_rhs(throttle, direction), CAREFUL_RTOL
        else:
            direction = np.asarray(direction, dtype=float)

            def fun(t, y):
                return self.numpy_rhs(t, y, throttle, direction)

            rtol, atol = NUMPY_RTOL, NUMPY_RTOL * np.abs(state).max()
        solution = solve_ivp(
            fun, (t0, t1), state, method="DOP853", rtol=rtol, atol=atol, events=self.events
        )
        return solution.y[:, -1], solution.t[-1]


def compare_with_scipy(env_id: str, n_steps: int) -> dict[str, tuple[float, float]]:
    """For the careful and the numpy reference: (microseconds per scipy step, largest relative
    difference of its final state to the environment's), over the same ``n_steps`` steps."""
    env = gym.make(env_id).unwrapped
    references = {"careful": ScipyStep(env, careful=True), "numpy": ScipyStep(env, careful=False)}
    elapsed = dict.fromkeys(references, 0.0)
    worst = dict.fromkeys(references, 0.0)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(n_steps):
        action = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        state, t0 = np.array(env._integrator.state), env._integrator.time
        t1 = min(t0 + env._step_interval, env._time_limit)
        _, _, terminated, truncated, _ = env.step(action)
        # The control the step held (zero-order hold: throttle, then the direction).
        pars = np.array(env._integrator.pars)
        throttle, direction = float(pars[0]), pars[1:4].copy()
        final = np.array(env._integrator.state)
        for name, reference in references.items():
            start = time.perf_counter()
            y, _ = reference.step(state, t0, t1, throttle, direction)
            elapsed[name] += time.perf_counter() - start
            difference = float(np.max(np.abs(y - final)) / np.abs(final).max())
            worst[name] = max(worst[name], difference)
        if terminated or truncated:
            env.reset()
    return {name: (elapsed[name] / n_steps * 1e6, worst[name]) for name in references}


def guided_episode(env, seed: int, max_steps: int = 5000):
    """One episode of ZEM/ZEV plus N(0, 0.3) noise from ``reset(seed=seed)``: (states, return,
    final info, CPU seconds in ``step``, steps)."""
    from spacegc_envs.guidance import ZemZevGuidance

    guidance = ZemZevGuidance(env.scenario)
    rng = np.random.default_rng(seed)
    observation, _ = env.reset(seed=seed)
    flight_time, total, states, cpu = 0.0, 0.0, [], 0.0
    for step in range(1, max_steps + 1):
        noise = rng.normal(0.0, 0.3, env.action_space.shape)
        action = np.clip(guidance(observation, flight_time) + noise, -1.0, 1.0)
        start = time.process_time()
        observation, reward, terminated, truncated, info = env.step(action)
        cpu += time.process_time() - start
        total += reward
        states.append(np.array(env._state))
        flight_time = info["time_of_flight_s"]
        if terminated or truncated:
            return np.array(states), total, info, cpu, step
    return np.array(states), total, info, cpu, max_steps


def tolerance_study(env_id: str, tolerances: list[float], episodes: int) -> None:
    eps = float(np.finfo(float).eps)
    runs = {}
    for tolerance in [eps, *tolerances]:
        env = gym.make(env_id, integrator_tolerance=tolerance).unwrapped
        orders = "/".join(str(integrator.order) for integrator in env._integrators)
        runs[tolerance] = (orders, [guided_episode(env, seed) for seed in range(episodes)])
    reference = runs[eps][1]
    for tolerance, (orders, results) in runs.items():
        cpu = sum(r[3] for r in results) / sum(r[4] for r in results) * 1e6
        worst_state = worst_return = worst_position = worst_velocity = 0.0
        outcomes_differ = 0
        for (states, total, info, *_), (states_0, total_0, info_0, *_) in zip(
            results, reference, strict=True
        ):
            n = min(len(states), len(states_0))
            scale = np.abs(states_0[:n]).max(axis=1, keepdims=True)
            worst_state = max(worst_state, float((np.abs(states[:n] - states_0[:n]) / scale).max()))
            outcomes_differ += info["outcome"] != info_0["outcome"]
            worst_return = max(worst_return, abs(total - total_0))
            worst_position = max(
                worst_position, abs(info["position_error_m"] - info_0["position_error_m"])
            )
            worst_velocity = max(
                worst_velocity, abs(info["velocity_error_m_s"] - info_0["velocity_error_m_s"])
            )
        print(
            f"| {env_id} | {tolerance:.1e} | {orders} | {cpu:.1f} | {worst_state:.1e} | "
            f"{outcomes_differ} / {episodes} | {worst_return:.1e} | {worst_position:.1e} | "
            f"{worst_velocity:.1e} |",
            flush=True,
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--scipy-steps", type=int, default=300, help="0: no scipy reference")
    parser.add_argument("--envs", nargs="*", default=None, help="default: all four")
    parser.add_argument("--tolerances", nargs="*", type=float, default=None)
    parser.add_argument("--episodes", type=int, default=10, help="--tolerances episodes")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.scipy_steps < 0:
        parser.error("--steps must be positive and --scipy-steps non-negative")
    if args.tolerances is not None:
        if args.episodes < 1 or not all(0.0 < t < 1.0 for t in args.tolerances):
            parser.error("--episodes must be positive and each tolerance in (0, 1)")
        arguments = " ".join(sys.argv[1:] if argv is None else argv)
        print(f"command: python benchmarks/step_speed.py {arguments}; load {os.getloadavg()}\n")
        print(
            "| environment | tolerance | Taylor order per stage | CPU us/step | max state diff | "
            "outcomes differing | max return diff | max final position error diff [m] | "
            "max final velocity error diff [m/s] |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for env_id in args.envs or ["SpaceGC/Psyche-v0", "SpaceGC/67P-v0"]:
            tolerance_study(env_id, args.tolerances, args.episodes)
        return
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or '?'}; "
        f"Python {platform.python_version()}; numpy {np.__version__}; gymnasium {gym.__version__}"
    )
    arguments = " ".join(sys.argv[1:] if argv is None else argv)
    print(f"command: python benchmarks/step_speed.py {arguments}\n")
    print(
        "| environment | us/step (gymnasium.make) | episodes | us/step scipy careful | ratio "
        "| max rel. diff careful | us/step scipy numpy RHS | ratio numpy RHS | "
        "max rel. diff numpy RHS |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for env_id in args.envs or spacegc_envs.env_ids():
        ours, episodes = time_gymnasium_steps(env_id, args.steps)
        cells = ["-"] * 6
        if args.scipy_steps:
            figures = compare_with_scipy(env_id, args.scipy_steps)
            cells = []
            for name in ("careful", "numpy"):
                theirs, difference = figures[name]
                cells += [f"{theirs:.1f}", f"{theirs / ours:.1f}", f"{difference:.1e}"]
        print(f"| {env_id} | {ours:.2f} | {episodes} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
