"""Milliseconds per ``env.render()`` frame (``render_mode="rgb_array"``), per environment.

    python benchmarks/render_speed.py [--frames 30] [--envs ID ...]

Each environment flies the ZEM/ZEV guidance law and renders after every step, as
``gymnasium.wrappers.RecordVideo`` does; an episode that ends is reset and flown again. The first
frame (the figure's creation, and a landing's body outline) is reported apart; the figure printed
per environment is the median over the ``--frames`` frames after it. Only ``render()`` is timed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym

import spacegc_envs
from spacegc_envs.guidance import ZemZevGuidance


def time_frames(env_id: str, frames: int) -> tuple[float, float, tuple[int, ...]]:
    """(first frame ms, median ms of the ``frames`` frames after it, image shape)."""
    env = gym.make(env_id, render_mode="rgb_array")
    guidance = ZemZevGuidance(env.unwrapped.scenario)
    observation, info = env.reset(seed=0)
    times, shape = [], ()
    while len(times) < frames + 1:
        observation, _, terminated, truncated, info = env.step(
            guidance(observation, info["time_of_flight_s"])
        )
        start = time.perf_counter()
        image = env.render()
        times.append(time.perf_counter() - start)
        shape = image.shape
        if terminated or truncated:
            observation, info = env.reset()
    env.close()
    return times[0] * 1e3, statistics.median(times[1:]) * 1e3, shape


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30, help="timed frames after the first")
    parser.add_argument("--envs", nargs="+", default=None, help="environment ids (default: all)")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error("--frames must be at least 1")
    print(f"{'environment':<22} {'first [ms]':>10} {'median [ms/frame]':>18}  image")
    for env_id in args.envs or spacegc_envs.env_ids():
        first, median, shape = time_frames(env_id, args.frames)
        print(f"{env_id:<22} {first:>10.1f} {median:>18.1f}  {'x'.join(map(str, shape))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
