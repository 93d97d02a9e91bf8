"""What training pays per environment step: the three rows of issue 14, against careful scipy.

    python benchmarks/training_step_cost.py [--envs ID ...] [--repeats 5] [--steps 400]
                                            [--scipy-steps 200]

Rows, per environment, each the median (and min-max spread) of ``--repeats`` timed blocks of
``--steps`` steps, uniformly random actions drawn before timing, autoreset included:

* ``gymnasium.make`` in zero-order hold (one environment);
* ``gymnasium.make_vec(id, num_envs=32)`` in zero-order hold, the batched vector env, on its
  array path and, for comparison, lane by lane (what the array path replaced);
* ``gymnasium.make_vec(id, num_envs=8, control_mode="integrated")``, lanes flying the network's
  mean plus PPO-like exploration noise.

The reference is the careful scipy step of ``step_speed.py`` (a scalar-math right-hand side,
DOP853 at rtol 1e-10 with an absolute tolerance scaled to the state) for zero-order hold, and
``integrated_speed.py``'s closed loop with a numpy 3 x 32 network (rtol 1e-12, stacked over the
8 lanes, the fair reference for the batched env) for the integrated row; both print how far
their final states land from the environment's.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import spacegc_envs

HERE = Path(__file__).resolve().parent


def _sibling(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def blocks(step_block, repeats: int) -> tuple[float, float, float]:
    """(median, min, max) microseconds per env-step over ``repeats`` blocks."""
    figures = sorted(step_block() for _ in range(repeats))
    return float(np.median(figures)), figures[0], figures[-1]


def one_env_block(env_id: str, steps: int):
    env = gym.make(env_id)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape))
    env.reset(seed=0)

    def block() -> float:
        start = time.perf_counter()
        for action in actions:
            *_, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return (time.perf_counter() - start) / steps * 1e6

    block()  # warm-up
    return block


def vector_block(env_id: str, steps: int, num_envs: int, mode: str, array_path: bool = True):
    vector = gym.make_vec(env_id, num_envs=num_envs, control_mode=mode)
    vector._array_path = vector._array_path and array_path
    rng = np.random.default_rng(0)
    shape = (steps, num_envs, *vector.single_action_space.shape)
    noise = rng.normal(0.0, 0.2, shape) if mode == "integrated" else rng.uniform(-1, 1, shape)
    vector.reset(seed=0)

    def block() -> float:
        start = time.perf_counter()
        for k in range(steps):
            if mode == "integrated":
                means = np.array(vector.call("network_action"))
                actions = np.clip(means + noise[k], -1.0, 1.0)
            else:
                actions = noise[k]
            vector.step(actions)
        return (time.perf_counter() - start) / (steps * num_envs) * 1e6

    block()
    return block


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="*", default=spacegc_envs.env_ids())
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=400, help="steps per timed block")
    parser.add_argument("--scipy-steps", type=int, default=200)
    args = parser.parse_args(argv)
    arguments = sys.argv[1:] if argv is None else argv
    step_speed, integrated_speed = _sibling("step_speed"), _sibling("integrated_speed")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f}; Python {platform.python_version()}\n"
        f"command: python benchmarks/training_step_cost.py {' '.join(arguments)}\n"
    )
    print(
        "| environment | row | us per env-step, median [min, max] | careful scipy us | "
        "scipy / row | scipy's final-state difference |"
    )
    print("|---|---|---|---|---|---|")
    for env_id in args.envs:
        careful_us, careful_difference = step_speed.compare_with_scipy(env_id, args.scipy_steps)[
            "careful"
        ]
        integrated_us, integrated_difference = integrated_speed.time_scipy_steps(
            env_id, max(args.scipy_steps // 10, 2), num_envs=8
        )
        rows = [
            ("make, zoh", one_env_block(env_id, args.steps), careful_us, careful_difference),
            (
                "make_vec(32), zoh, array path",
                vector_block(env_id, args.steps, 32, "zoh"),
                careful_us,
                careful_difference,
            ),
            (
                "make_vec(32), zoh, lane by lane",
                vector_block(env_id, args.steps, 32, "zoh", array_path=False),
                careful_us,
                careful_difference,
            ),
            (
                "make_vec(8), integrated",
                vector_block(env_id, max(args.steps // 8, 2), 8, "integrated"),
                integrated_us,
                integrated_difference,
            ),
        ]
        for name, block, reference_us, difference in rows:
            median, low, high = blocks(block, args.repeats)
            print(
                f"| {env_id} | {name} | {median:.2f} [{low:.2f}, {high:.2f}] | "
                f"{reference_us:.0f} | {reference_us / median:.0f}x | {difference:.1e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
