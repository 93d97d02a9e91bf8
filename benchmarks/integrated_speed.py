"""Integrated-policy mode: microseconds per step with the paper's 3x32 network in the equations of
motion, for one environment and for the batched vector env, construction time (cold and with
heyoka's caches), the same rollout with scipy, and what the default tolerance costs in accuracy.

    python benchmarks/integrated_speed.py [--steps 2000] [--vector-steps 400] [--num-envs 8]
                                          [--scipy-steps 20] [--non-compact] [--envs ID ...]

Actions are PPO-like: the network's mean plus N(0, 0.1) noise, clipped to the box, computed
outside the timed call. "One env" times ``gymnasium.make(id, control_mode="integrated").step``;
"batched" times ``gymnasium.make_vec(id, num_envs, control_mode="integrated").step`` and divides
by ``num_envs`` (microseconds per environment step). Both at the default tolerance (1e-12 in
integrated mode) and at machine epsilon; each figure is the median of 5 blocks of steps.
``--non-compact`` adds rows for ``integrator_compact_mode=False`` at the default tolerance (its
cold builds compile for about 30 s each; machine epsilon, order 20, would take 98 s each and is
not timed).

Cold construction compiles into an empty, temporary heyoka disk cache (the user's cache is left
alone); "cached" is a second construction in a fresh process, which finds the disk cache. The
scipy version integrates the same closed loop (numpy network, held perturbation) with
``solve_ivp(DOP853, rtol=1e-12)`` and an absolute tolerance scaled to the state (per component:
1e-12 |r0| for the positions, 1e-12 |v0| for the velocities, 1e-12 for the mass) from the same
states, step by step; its right-hand side is careful: the network is numpy (three matrix
products), everything else scalar math on plain floats.

"scipy xN" integrates the N lanes as one stacked system (one numpy network call per right-hand
side for all lanes, a common step size), the fair reference for the batched env.

"scipy rel. diff" (and "scipy xN rel. diff") is the largest relative difference (largest
component difference over the largest state component) between scipy's state at the end of a
step and the environment's, over the steps timed that neither end nor reset an episode: the
check that both integrate the same system.

"deviation" is the largest relative difference, over one whole episode of the same noisy
actions, between the states at the default tolerance and at machine epsilon (denominators floored
at 1e-3 non-dimensional units).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from spacegc_envs import control

MACHINE_EPSILON = float(np.finfo(float).eps)
# The scipy reference's tolerances: rtol, and atol scaled to the state (see state_scaled_atol).
SCIPY_RTOL = 1e-12
SCIPY_ATOL_SCALE = 1e-12

CONSTRUCT = """
import sys, time
import heyoka as hy
if sys.argv[2]:
    hy.llvm_state.set_diskcache_path(sys.argv[2])
import gymnasium as gym, spacegc_envs
start = time.perf_counter()
if int(sys.argv[4]):
    gym.make_vec(sys.argv[1], num_envs=int(sys.argv[4]), control_mode="integrated",
                 integrator_compact_mode=sys.argv[3] == "1")
else:
    gym.make(sys.argv[1], control_mode="integrated", integrator_compact_mode=sys.argv[3] == "1")
print(time.perf_counter() - start)
"""


def construction_seconds(env_id: str, cache_dir: str, compact: bool, num_envs: int = 0) -> float:
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            CONSTRUCT,
            env_id,
            cache_dir,
            "1" if compact else "0",
            str(num_envs),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def noisy_network_actions(means: np.ndarray, rng) -> np.ndarray:
    return np.clip(means + rng.normal(0.0, 0.1, size=means.shape), -1.0, 1.0)


BLOCKS = 5


def median_of_blocks(step, n_steps: int) -> float:
    """The median over ``BLOCKS`` blocks of the mean seconds per call of ``step()`` (which
    returns the seconds it timed): robust to a transient load on a shared machine."""
    per_block = max(1, n_steps // BLOCKS)
    return float(
        np.median([sum(step() for _ in range(per_block)) / per_block for _ in range(BLOCKS)])
    )


def time_steps(env_id: str, n_steps: int, compact: bool, tolerance: float | None) -> float:
    import gymnasium as gym

    env = gym.make(
        env_id,
        control_mode="integrated",
        integrator_compact_mode=compact,
        integrator_tolerance=tolerance,
    )
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def step() -> float:
        action = noisy_network_actions(env.unwrapped.network_action(), rng).astype(np.float32)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed = time.perf_counter() - start
        if terminated or truncated:
            env.reset()
        return elapsed

    return median_of_blocks(step, n_steps) * 1e6


def time_vector_steps(
    env_id: str, n_steps: int, num_envs: int, compact: bool, tolerance: float | None
) -> float:
    """Microseconds per environment step in the batched vector env (autoreset included)."""
    import gymnasium as gym

    vector = gym.make_vec(
        env_id,
        num_envs=num_envs,
        control_mode="integrated",
        integrator_compact_mode=compact,
        integrator_tolerance=tolerance,
    )
    rng = np.random.default_rng(0)
    vector.reset(seed=0)

    def step() -> float:
        actions = noisy_network_actions(np.array(vector.call("network_action")), rng)
        start = time.perf_counter()
        vector.step(actions)
        return time.perf_counter() - start

    return median_of_blocks(step, n_steps) / num_envs * 1e6


def default_tolerance_deviation(env_id: str, max_steps: int = 1000) -> float:
    import gymnasium as gym

    runs = []
    for tolerance in (None, MACHINE_EPSILON):
        env = gym.make(env_id, control_mode="integrated", integrator_tolerance=tolerance)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        states = []
        for _ in range(max_steps):
            env.step(noisy_network_actions(env.unwrapped.network_action(), rng))
            states.append(np.array(env.unwrapped._state))
            if env.unwrapped._needs_reset:
                break
        runs.append(np.array(states))
    n = min(len(r) for r in runs)
    default, eps = runs[0][:n], runs[1][:n]
    return float(np.max(np.abs(default - eps) / np.maximum(np.abs(eps), 1e-3)))


def numpy_closed_loop(env, lanes: int):
    """The closed loop with the held perturbation and a numpy network: for one state or for
    ``lanes`` stacked states of shape (N, n).

    The one-state form is careful: only the network is numpy (three 32-wide matrix products);
    the rest of the right-hand side (tanh, the map to throttle and direction, which is the
    suite's :func:`spacegc_envs.control.action_to_control`, gravity, the rotating frame's
    Coriolis and centrifugal terms, the mass flow) is scalar math on plain floats. The stacked
    form is numpy throughout (one call per operation for all lanes).
    """
    net, flat, c = env._control.network, env.network_parameters(), env.constants
    layers = net.unflatten(flat)
    forward = net.numpy_forward_layers
    fuel = env._fuel_optimal
    n = c.dimension
    w, w2, c_t = c.omega, c.omega * c.omega, c.thrust_acceleration
    mass_flow = c.mass_flow
    to_control = control.action_to_control
    fade = getattr(control, "DIRECTION_FADE_NORM", None)

    def stacked_direction_rule(throttle, d):
        """spacegc_envs.control's rule for (N, 3) direction parts, in numpy."""
        q = np.sum(d * d, axis=1, keepdims=True)
        if fade is None:  # a plain normalisation
            return throttle, d / np.sqrt(q)
        # The coast rule: fraction q^2 / (q^2 + eps^4) along d / (q^2 + eps^4)^(1/4).
        s = q * q + fade**4
        return throttle * (q * q / s), d * s**-0.25

    def rhs_one(t, s, delta):
        z = forward(s, layers, pre_activation=True).tolist()
        outputs = [math.tanh(zk + dk) for zk, dk in zip(z, delta, strict=True)]
        # The suite's own map from an output in (-1, 1) to (throttle, thrust direction).
        throttle, (dx, dy, dz) = to_control(outputs, fuel)
        if fuel:
            x, y, z_, vx, vy, vz, m = s.tolist()
        else:
            (x, y, z_, vx, vy, vz), m = s.tolist(), 1.0
        thrust = c_t * throttle / m
        r2 = x * x + y * y + z_ * z_
        k = 1.0 / (r2 * math.sqrt(r2))
        out = [
            vx,
            vy,
            vz,
            -x * k + thrust * dx + 2.0 * w * vy + w2 * x,
            -y * k + thrust * dy - 2.0 * w * vx + w2 * y,
            -z_ * k + thrust * dz,
        ]
        if fuel:
            out.append(-mass_flow * throttle)
        return out

    def rhs_stacked(t, y, delta):
        s = y.reshape(-1, n)
        out = np.tanh(forward(s, layers, pre_activation=True) + delta)
        throttle = (out[:, :1] + 1) / 2 if fuel else 1.0
        direction = out[:, 1:] if fuel else out
        throttle, direction = stacked_direction_rule(throttle, direction)
        r, v = s[:, :3], s[:, 3:6]
        mass = s[:, 6:7] if fuel else 1.0
        radius = np.linalg.norm(r, axis=1, keepdims=True)
        a = -r / radius**3 + c.thrust_acceleration * throttle / mass * direction
        a[:, 0] += 2 * c.omega * v[:, 1] + c.omega**2 * r[:, 0]
        a[:, 1] += -2 * c.omega * v[:, 0] + c.omega**2 * r[:, 1]
        parts = [v, a] if not fuel else [v, a, -c.mass_flow * throttle]
        return np.concatenate(parts, axis=1).ravel()

    return rhs_one if lanes == 1 else rhs_stacked


def state_scaled_atol(states: np.ndarray) -> np.ndarray:
    """Per component of each (N, n) state: SCIPY_ATOL_SCALE times |r0| for the positions, |v0|
    for the velocities, 1 for the mass; flattened like the stacked state."""
    atol = np.empty_like(states)
    atol[:, :3] = np.linalg.norm(states[:, :3], axis=1, keepdims=True)
    atol[:, 3:6] = np.linalg.norm(states[:, 3:6], axis=1, keepdims=True)
    atol[:, 6:] = 1.0
    return SCIPY_ATOL_SCALE * atol.ravel()


def time_scipy_steps(env_id: str, n_steps: int, num_envs: int = 1) -> tuple[float, float]:
    """(microseconds per environment step with scipy, largest relative difference of its final
    states to the environment's); ``num_envs`` > 1 integrates that many lanes of the batched
    vector env as one stacked system (one numpy network call per right-hand side for all
    lanes), the fair reference for the batched env. The difference is over the lanes' steps
    that neither end an episode (an event or the time limit cuts them short) nor reset one."""
    import gymnasium as gym
    from scipy.integrate import solve_ivp

    vector = gym.make_vec(env_id, num_envs=num_envs, control_mode="integrated")
    first = vector.envs[0]
    rhs = numpy_closed_loop(first, num_envs)
    # The environments fly the network's mean: the held perturbation is zero.
    delta = [0.0] * first._action_dim if num_envs == 1 else np.zeros((num_envs, first._action_dim))
    vector.reset(seed=0)
    elapsed, worst = 0.0, 0.0
    resetting = np.zeros(num_envs, dtype=bool)
    for _ in range(n_steps):
        states = np.array([env._state for env in vector.envs])
        start = time.perf_counter()
        solution = solve_ivp(
            rhs,
            (0.0, first._step_interval),
            states.ravel(),
            method="DOP853",
            rtol=SCIPY_RTOL,
            atol=state_scaled_atol(states),
            args=(delta,),
        )
        elapsed += time.perf_counter() - start
        _, _, terminated, truncated, _ = vector.step(np.array(vector.call("network_action")))
        ours = np.array([env._state for env in vector.envs])
        theirs = solution.y[:, -1].reshape(ours.shape)
        for lane in np.flatnonzero(~(terminated | truncated | resetting)):
            difference = np.max(np.abs(theirs[lane] - ours[lane])) / np.abs(ours[lane]).max()
            worst = max(worst, float(difference))
        resetting = terminated | truncated
    return elapsed / (n_steps * num_envs) * 1e6, worst


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--vector-steps", type=int, default=400)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--scipy-steps", type=int, default=20)
    parser.add_argument("--non-compact", action="store_true", help="also time compact_mode=False")
    parser.add_argument("--envs", nargs="*", default=None)
    args = parser.parse_args(argv)
    arguments = sys.argv[1:] if argv is None else argv
    import spacegc_envs

    env_ids = args.envs or spacegc_envs.env_ids()
    n = args.num_envs
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores; Python {platform.python_version()}\n"
        f"command: python benchmarks/integrated_speed.py {' '.join(arguments)}\n"
        "us/step at the default tolerance (1e-12) and at machine eps; ratios: scipy (one env or "
        "stacked lanes) over ours at the default tolerance\n"
    )
    print(
        "| environment | compact | cold build [s] | cached build [s] | "
        f"cached make_vec({n}) [s] | one env us/step | one env, eps | batched x{n} us/step | "
        f"batched, eps | scipy us/step | scipy x{n} us/step | ratio one env | ratio batched | "
        f"ratio batched / scipy batched | deviation | scipy rel. diff | scipy x{n} rel. diff |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for env_id in env_ids:
        scipy_us, scipy_difference = time_scipy_steps(env_id, args.scipy_steps)
        scipy_batched_us, scipy_batched_difference = time_scipy_steps(env_id, args.scipy_steps, n)
        deviation = default_tolerance_deviation(env_id)
        for compact in [True, False] if args.non_compact else [True]:
            with tempfile.TemporaryDirectory() as cache:
                cold = construction_seconds(env_id, cache, compact)
                cached = construction_seconds(env_id, cache, compact)
                construction_seconds(env_id, cache, compact, n)  # compiles the batch integrator
                cached_vector = construction_seconds(env_id, cache, compact, n)
            one = time_steps(env_id, args.steps, compact, None)
            batched = time_vector_steps(env_id, args.vector_steps, n, compact, None)
            # Not timed non-compact: each would compile for ~98 s first (order 20).
            one_eps = batched_eps = float("nan")
            if compact:
                one_eps = time_steps(env_id, args.steps, compact, MACHINE_EPSILON)
                batched_eps = time_vector_steps(
                    env_id, args.vector_steps, n, compact, MACHINE_EPSILON
                )
            print(
                f"| {env_id} | {compact} | {cold:.2f} | {cached:.2f} | {cached_vector:.2f} | "
                f"{one:.1f} | {one_eps:.1f} | {batched:.1f} | {batched_eps:.1f} | "
                f"{scipy_us:.0f} | {scipy_batched_us:.0f} | {scipy_us / one:.1f} | "
                f"{scipy_us / batched:.1f} | {scipy_batched_us / batched:.1f} | {deviation:.1e} | "
                f"{scipy_difference:.1e} | {scipy_batched_difference:.1e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
