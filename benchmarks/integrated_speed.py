"""Integrated-policy mode: microseconds per step with the paper's 3x32 network in the equations of
motion, construction time (cold and with heyoka's caches), and the same rollout with scipy.

    python benchmarks/integrated_speed.py [--steps 2000] [--scipy-steps 20] [--non-compact]

Cold construction compiles into an empty, temporary heyoka disk cache (the user's cache is left
alone); "cached" is a second construction in a fresh process, which finds the disk cache. The
scipy version integrates the same closed loop (numpy network, held perturbation) with
``solve_ivp(DOP853, rtol=1e-12)`` from the same states, step by step.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

CONSTRUCT = """
import sys, time
import heyoka as hy
if sys.argv[2]:
    hy.llvm_state.set_diskcache_path(sys.argv[2])
import gymnasium as gym, spacegc_envs
start = time.perf_counter()
gym.make(sys.argv[1], control_mode="integrated", integrator_compact_mode=sys.argv[3] == "1")
print(time.perf_counter() - start)
"""


def construction_seconds(env_id: str, cache_dir: str, compact: bool) -> float:
    out = subprocess.run(
        [sys.executable, "-c", CONSTRUCT, env_id, cache_dir, "1" if compact else "0"],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def time_steps(env_id: str, n_steps: int, compact: bool, tolerance: float | None = None) -> float:
    import gymnasium as gym

    import spacegc_envs  # noqa: F401

    env = gym.make(
        env_id,
        control_mode="integrated",
        integrator_compact_mode=compact,
        integrator_tolerance=tolerance,
    )
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    noise = rng.normal(0.0, 0.1, size=(n_steps, *env.action_space.shape))
    elapsed = 0.0
    for k in range(n_steps):
        # PPO-like actions: the network mean plus exploration noise (drawn outside the timing).
        action = np.clip(env.unwrapped.network_action() + noise[k], -1, 1).astype(np.float32)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    return elapsed / n_steps * 1e6


def time_scipy_steps(env_id: str, n_steps: int) -> float:
    import gymnasium as gym
    from scipy.integrate import solve_ivp

    import spacegc_envs  # noqa: F401

    env = gym.make(env_id, control_mode="integrated").unwrapped
    net, flat, c = env._control.network, env.network_parameters(), env.constants
    layers = net.unflatten(flat)
    fuel = env._fuel_optimal
    n = c.dimension

    def rhs(t, s, delta):
        z = net.numpy_forward_layers(s[:n], layers, pre_activation=True)
        out = np.tanh(z + delta)
        throttle = (out[0] + 1) / 2 if fuel else 1.0
        direction = out[1:] if fuel else out
        direction = direction / np.linalg.norm(direction)
        r, v = s[:3], s[3:6]
        mass = s[6] if fuel else 1.0
        a = -r / (r @ r) ** 1.5 + c.thrust_acceleration * throttle / mass * direction
        a[0] += 2 * c.omega * v[1] + c.omega**2 * r[0]
        a[1] += -2 * c.omega * v[0] + c.omega**2 * r[1]
        out = np.concatenate([v, a])
        return out if not fuel else np.append(out, -c.mass_flow * throttle)

    env.reset(seed=0)
    elapsed = 0.0
    for _ in range(n_steps):
        state, t0 = env._state.copy(), env._integrator.time
        t1 = min(t0 + env._step_interval, env._time_limit)
        delta = np.zeros(env._action_dim)
        start = time.perf_counter()
        solve_ivp(rhs, (t0, t1), state, method="DOP853", rtol=1e-12, atol=1e-14, args=(delta,))
        elapsed += time.perf_counter() - start
        _, _, terminated, truncated, _ = env.step(env.network_action())
        if terminated or truncated:
            env.reset()
    return elapsed / n_steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--scipy-steps", type=int, default=20)
    parser.add_argument("--non-compact", action="store_true", help="also time compact_mode=False")
    parser.add_argument("--envs", nargs="*", default=None)
    parser.add_argument(
        "--tolerance", type=float, default=None, help="also time this integrator tolerance"
    )
    args = parser.parse_args()
    import spacegc_envs

    env_ids = args.envs or spacegc_envs.env_ids()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores; Python {platform.python_version()}\n"
        f"command: python benchmarks/integrated_speed.py {' '.join(sys.argv[1:])}\n"
    )
    modes = [True, False] if args.non_compact else [True]
    tolerance_column = f" us/step at tol {args.tolerance:g} |" if args.tolerance else ""
    print(
        "| environment | compact | cold build [s] | cached build [s] | us/step | scipy us/step | ratio |"
        + tolerance_column
    )
    print("|---|---|---|---|---|---|---|" + ("---|" if args.tolerance else ""))
    for env_id in env_ids:
        scipy_us = time_scipy_steps(env_id, args.scipy_steps)
        for compact in modes:
            with tempfile.TemporaryDirectory() as cache:
                cold = construction_seconds(env_id, cache, compact)
                cached = construction_seconds(env_id, cache, compact)
            ours = time_steps(env_id, args.steps, compact)
            extra = ""
            if args.tolerance:
                extra = f" {time_steps(env_id, args.steps, compact, args.tolerance):.1f} |"
            print(
                f"| {env_id} | {compact} | {cold:.2f} | {cached:.2f} | {ours:.1f} | "
                f"{scipy_us:.0f} | {scipy_us / ours:.0f} |" + extra
            )


if __name__ == "__main__":
    main()
