"""``spacegc-envs compile``: build environments' integrators once, ahead of time.

Heyoka keeps compiled integrators in its disk cache (``~/.cache/heyoka`` by default), so a build
pays the compilation once per machine. Run this before starting many processes at once
(``SubprocVecEnv`` workers, evaluation pools) with a configuration that compiles slowly, such as
``integrator_compact_mode=False`` in integrated mode (about 30 s cold, 0.3 s cached), so that the
workers find the cache instead of all compiling together::

    spacegc-envs compile --env SpaceGC/Psyche-v0 --non-compact --num-envs 8
"""

from __future__ import annotations

import argparse
import time

from spacegc_envs.cli_arguments import int_at_least
from spacegc_envs.scenarios import env_id_argument

CONTROL_MODES = ("zoh", "integrated", "impulsive")


_lane_count = int_at_least(1, "lane count")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--env",
        nargs="+",
        type=env_id_argument,
        default=None,
        metavar="ENV",
        help="environment ids or scenario names, e.g. SpaceGC/Psyche-v0 or psyche "
        "(default: all four)",
    )
    parser.add_argument(
        "--control-mode",
        default="integrated",
        choices=CONTROL_MODES,
        help="control mode to build (default integrated)",
    )
    parser.add_argument(
        "--non-compact", action="store_true", help="integrator_compact_mode=False for the control"
    )
    parser.add_argument(
        "--tolerance", type=float, default=None, help="integrator_tolerance (default: the env's)"
    )
    parser.add_argument(
        "--num-envs",
        type=_lane_count,
        nargs="*",
        default=[],
        metavar="N",
        help="also build the batched vector env with these lane counts",
    )


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import heyoka as hy

    from spacegc_envs._registration import env_ids

    kwargs = {"control_mode": args.control_mode, "integrator_tolerance": args.tolerance}
    if args.non_compact:
        kwargs["integrator_compact_mode"] = False
    for env_id in args.env or env_ids():
        start = time.perf_counter()
        gym.make(env_id, **kwargs).close()
        print(f"{env_id}: environment built in {time.perf_counter() - start:.1f} s", flush=True)
        for num_envs in args.num_envs:
            start = time.perf_counter()
            gym.make_vec(env_id, num_envs=num_envs, **kwargs).close()
            print(
                f"{env_id}: batched vector env of {num_envs} built in "
                f"{time.perf_counter() - start:.1f} s",
                flush=True,
            )
    size_mb = hy.llvm_state.get_diskcache_size() / 1e6
    print(f"heyoka disk cache: {hy.llvm_state.get_diskcache_path()} ({size_mb:.0f} MB)")
    return 0
