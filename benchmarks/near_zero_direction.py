"""Step cost where the thrust direction passes through zero, and what the coast rule changes.

    python benchmarks/near_zero_direction.py [--steps 30] [--fuzz-steps 10000] [--network PATH]

Three measurements, in integrated mode (the network inside the equations of motion), where a
direction output near zero made heyoka's steps collapse before the coast rule
(:mod:`spacegc_envs.control`):

1. **Action kinds**: median microseconds per step over ``--steps`` steps from the start, for the
   network's own mean, a 1e-7 action (a valid action: an undecided policy's mean is near zero),
   a zero action and uniform random actions.
2. **Fuzz**: ``--fuzz-steps`` steps of extreme valid actions (+-1 components, uniform, 1e-7,
   +-1e-7, zeros, one axis), episodes reset as they end; the median, 99.9th percentile and worst
   step, split by integration stage (the landings' near-surface stage, with its surface-network
   event, costs more by design), and the largest number of Taylor steps one step took.
3. **What the rule changes** (with ``--network PATH``, a G&CNET file): the network flown
   deterministically with the coast rule and with the plain normalisation d / abs(d) (eps = 0,
   the rule before), the smallest direction norm along the way, and the differences at the end.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import numpy as np

import spacegc_envs
from spacegc_envs import control
from spacegc_envs.envs import spacecraft_env
from spacegc_envs.gcnet import load_gcnet


def _kinds(space, rng):
    return {
        "network mean": None,
        "1e-7": lambda: np.full(space.shape, 1e-7),
        "zero": lambda: np.zeros(space.shape),
        "uniform": lambda: rng.uniform(space.low, space.high),
    }


def time_action_kinds(env_id: str, steps: int) -> dict[str, float]:
    env = gym.make(env_id, control_mode="integrated")
    rng = np.random.default_rng(0)
    medians = {}
    for name, draw in _kinds(env.action_space, rng).items():
        env.reset(seed=0)
        times = []
        for _ in range(steps):
            action = env.unwrapped.network_action() if draw is None else draw()
            start = time.perf_counter()
            *_, terminated, truncated, _ = env.step(action)
            times.append(time.perf_counter() - start)
            if terminated or truncated:
                break
        medians[name] = float(np.median(times)) * 1e6
    return medians


def _extreme_action(space, rng, k: int) -> np.ndarray:
    kind = k % 6
    if kind == 0:
        return rng.choice([-1.0, 1.0], size=space.shape)
    if kind == 1:
        return rng.uniform(space.low, space.high)
    if kind == 2:
        return np.full(space.shape, 1e-7)
    if kind == 3:
        return rng.choice([-1e-7, 1e-7], size=space.shape)
    if kind == 4:
        return np.zeros(space.shape)
    return np.eye(space.shape[0])[rng.integers(space.shape[0])] * rng.choice([-1.0, 1.0])


def fuzz(env_id: str, steps: int) -> dict:
    env = gym.make(env_id, control_mode="integrated")
    unwrapped = env.unwrapped
    rng = np.random.default_rng(7)
    taylor_steps = [0]

    def counting_propagate(t: float) -> int:
        # The environment's own propagation (no rendering), counting heyoka's Taylor steps.
        result = unwrapped._integrator.propagate_until(t, max_steps=unwrapped._taylor_step_limit)
        taylor_steps[0] += int(result[3])
        return int(result[0])

    unwrapped._propagate = counting_propagate
    env.reset(seed=0)
    by_stage: dict[int, list[float]] = {}
    outcomes: dict[str, int] = {}
    most_taylor_steps = 0
    for k in range(steps):
        action = _extreme_action(env.action_space, rng, k)
        stage = unwrapped._stage
        taylor_steps[0] = 0
        start = time.perf_counter()
        *_, terminated, truncated, info = env.step(action)
        by_stage.setdefault(stage, []).append(time.perf_counter() - start)
        most_taylor_steps = max(most_taylor_steps, taylor_steps[0])
        if terminated or truncated:
            outcomes[info["outcome"]] = outcomes.get(info["outcome"], 0) + 1
            env.reset(seed=int(rng.integers(2**31)))
    every = np.concatenate([np.array(v) for v in by_stage.values()]) * 1e6
    return {
        "median": float(np.median(every)),
        "p999": float(np.percentile(every, 99.9)),
        "worst": float(every.max()),
        "most_taylor_steps": most_taylor_steps,
        "stages": {
            stage: (len(v), float(np.median(v)) * 1e6, float(np.max(v)) * 1e6)
            for stage, v in sorted(by_stage.items())
        },
        "outcomes": outcomes,
    }


def _fly(env_id: str, path: str, eps4: float):
    """``(info at the end, smallest direction norm)`` of the network of ``path`` flown
    deterministically under the coast rule with eps^4 = ``eps4`` (0: the plain d / abs(d))."""
    network, parameters, _ = load_gcnet(path)
    saved = control._EPS4
    control._EPS4 = eps4
    spacecraft_env._INTEGRATOR_TEMPLATES.clear()
    try:
        env = gym.make(
            env_id, control_mode="integrated", network=network, network_parameters=parameters
        )
        env.reset(seed=0)
        unwrapped, smallest = env.unwrapped, np.inf
        while True:
            action = unwrapped.network_action()
            direction = action[1:] if unwrapped._fuel_optimal else action
            smallest = min(smallest, float(np.linalg.norm(direction)))
            *_, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                return info, smallest
    finally:
        control._EPS4 = saved
        spacecraft_env._INTEGRATOR_TEMPLATES.clear()


def compare_rules(env_id: str, path: str) -> None:
    rule, smallest = _fly(env_id, path, control._EPS4)
    plain, _ = _fly(env_id, path, 0.0)
    print(f"\n## What the coast rule changes: {path} on {env_id}\n")
    print(f"smallest direction norm of the network's actions along the path: {smallest:.3g}\n")
    print(f"| | coast rule (eps = {control.DIRECTION_FADE_NORM}) | plain d/abs(d) | difference |")
    print("|---|---|---|---|")
    for key in (
        "time_of_flight_s",
        "position_error_m",
        "velocity_error_m_s",
        "final_mass_fraction",
    ):
        a, b = rule[key], plain[key]
        print(f"| {key} | {a:.10g} | {b:.10g} | {a - b:.3g} |")
    print(f"| outcome | {rule['outcome']} | {plain['outcome']} | |")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30, help="steps per action kind")
    parser.add_argument("--fuzz-steps", type=int, default=10_000)
    parser.add_argument("--envs", nargs="*", default=spacegc_envs.env_ids())
    parser.add_argument("--network", help="a G&CNET file: measure what the coast rule changes")
    parser.add_argument("--network-env", default="SpaceGC/Psyche-v0", help="its environment")
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(
        f"command: python benchmarks/near_zero_direction.py --steps {args.steps} "
        f"--fuzz-steps {args.fuzz_steps}\n"
    )
    print(
        "| env | network mean us | 1e-7 us | zero us | uniform us | fuzz median us | "
        "fuzz p99.9 us | fuzz worst us | most Taylor steps in a step | "
        "per stage (steps, median us, worst us) | outcomes |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for env_id in args.envs:
        kinds = time_action_kinds(env_id, args.steps)
        result = fuzz(env_id, args.fuzz_steps)
        stages = "; ".join(
            f"{stage}: {n}, {median:.0f}, {worst:.0f}"
            for stage, (n, median, worst) in result["stages"].items()
        )
        print(
            f"| {env_id} | {kinds['network mean']:.1f} | {kinds['1e-7']:.1f} | "
            f"{kinds['zero']:.1f} | {kinds['uniform']:.1f} | {result['median']:.1f} | "
            f"{result['p999']:.1f} | {result['worst']:.1f} | {result['most_taylor_steps']} | "
            f"{stages} | {result['outcomes']} |",
            flush=True,
        )
    if args.network:
        compare_rules(args.network_env, args.network)


if __name__ == "__main__":
    main()
