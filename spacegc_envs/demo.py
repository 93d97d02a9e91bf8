"""``spacegc-envs demo``: fly the ZEM/ZEV guidance law on every environment, print a table, plot.

Each environment is made with ``gymnasium.make`` by its registered id, exactly as a user would.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

COLUMNS = (
    ("environment", "{:<21}"),
    ("outcome", "{:<13}"),
    ("steps", "{:>5}"),
    ("time of flight", "{:>15}"),
    ("m_f/m0", "{:>8}"),
    ("e_r", "{:>12}"),
    ("e_v [m/s]", "{:>10}"),
    ("converged", "{:>9}"),
    ("return", "{:>10}"),
    ("wall [ms]", "{:>9}"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("demo_trajectories.png"), help="PNG path")
    parser.add_argument("--seed", type=int, default=0)


def fly(env_id: str, seed: int = 0):
    """One episode of the ZEM/ZEV law; returns (states, final info, return, wall seconds)."""
    import gymnasium as gym

    import spacegc_envs  # noqa: F401  (registration, in case the start-up hook is turned off)
    from spacegc_envs.guidance import ZemZevGuidance

    env = gym.make(env_id)
    guidance = ZemZevGuidance(env.unwrapped.scenario)
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    states, total = [obs.astype(float)], 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(guidance(obs, info["time_of_flight_s"]))
        states.append(obs.astype(float))
        total += reward
        if terminated or truncated:
            return env.unwrapped, np.array(states), info, total, time.perf_counter() - start


def _format_time(seconds: float) -> str:
    if seconds > 3e7:
        return f"{seconds / (365.25 * 86400):.4f} yr"
    if seconds > 2e5:
        return f"{seconds / 86400:.2f} d"
    return f"{seconds / 3600:.4f} h"


def _format_length(metres: float) -> str:
    return f"{metres / 1e3:,.1f} km" if metres >= 1e4 else f"{metres:,.2f} m"


def run(args: argparse.Namespace) -> int:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    import spacegc_envs
    from spacegc_envs.rendering import draw_trajectories

    figure = Figure(figsize=(16, 8), dpi=90)
    FigureCanvasAgg(figure)
    grid = figure.subplots(2, 4)
    print(" ".join(fmt.format(name) for name, fmt in COLUMNS))
    for column, env_id in enumerate(spacegc_envs.env_ids()):
        env, states, info, total, wall = fly(env_id, args.seed)
        row = (
            env_id.removeprefix("SpaceGC/"),
            info["outcome"],
            info["steps"],
            _format_time(info["time_of_flight_s"]),
            f"{info['final_mass_fraction']:.4f}",
            _format_length(info["position_error_m"]),
            f"{info['velocity_error_m_s']:.3f}",
            "yes" if info["converged"] else "no",
            f"{total:.4g}",
            f"{wall * 1e3:.1f}",
        )
        print(" ".join(fmt.format(value) for (_, fmt), value in zip(COLUMNS, row, strict=True)))
        draw_trajectories(
            grid[:, column], env.scenario, [states], env._target, surface=env.surface_for_plots()
        )
    figure.tight_layout()
    figure.savefig(args.out)
    print(f"\nTrajectory plot (x-y and x-z projections, scenario frames): {args.out}")
    return 0
