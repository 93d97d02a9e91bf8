"""Microseconds per environment step: the batched vector env against Gymnasium's SyncVectorEnv.

    python benchmarks/vector_speed.py [--mode zoh] [--num-envs 8] [--steps 2000] [--envs ID ...]

The same environments (``control_mode`` as given), uniformly random actions drawn before timing,
autoreset included; ``gymnasium.make_vec`` with ``vectorization_mode="vector_entry_point"``
(the batched env) and ``"sync"``. For the integrated mode see integrated_speed.py, which uses
PPO-like actions around the network's mean.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import gymnasium as gym
import numpy as np

import spacegc_envs


def microseconds_per_env_step(vector, n_steps: int) -> float:
    vector.reset(seed=0)
    actions = np.random.default_rng(0).uniform(
        -1.0, 1.0, (n_steps, vector.num_envs, *vector.single_action_space.shape)
    )
    start = time.perf_counter()
    for a in actions:
        vector.step(a)
    return (time.perf_counter() - start) / (n_steps * vector.num_envs) * 1e6


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="zoh", choices=("zoh", "integrated", "impulsive"))
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--envs", nargs="*", default=None, help="default: all four")
    args = parser.parse_args(argv)
    arguments = sys.argv[1:] if argv is None else argv
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores; Python {platform.python_version()}\n"
        f"command: python benchmarks/vector_speed.py {' '.join(arguments)}\n"
    )
    print("| environment | batched us/env-step | sync us/env-step | sync / batched |")
    print("|---|---|---|---|")
    for env_id in args.envs or spacegc_envs.env_ids():
        figures = [
            microseconds_per_env_step(
                gym.make_vec(
                    env_id,
                    num_envs=args.num_envs,
                    vectorization_mode=mode,
                    control_mode=args.mode,
                ),
                args.steps,
            )
            for mode in ("vector_entry_point", "sync")
        ]
        print(f"| {env_id} | {figures[0]:.1f} | {figures[1]:.1f} | {figures[1] / figures[0]:.2f} |")


if __name__ == "__main__":
    main()
