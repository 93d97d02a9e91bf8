"""``spacegc-envs demo``: fly the ZEM/ZEV guidance law on every environment, print a table, plot.

Each environment is made with ``gymnasium.make`` by its registered id, exactly as a user would.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from spacegc_envs.scenarios import ASTRONOMICAL_UNIT_M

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
    parser.add_argument(
        "--seed", type=int, default=0, help="reset seed of every environment (default 0)"
    )


def fly(env_id: str, seed: int = 0, dense: bool = False):
    """One episode of the ZEM/ZEV law; returns (env, states, final info, return, wall seconds).

    ``states``: the observations at every step, or with ``dense=True`` the path sampled densely
    from the integrator's continuous output (the env is made with ``render_mode="rgb_array"``,
    which records it; nothing is rendered).
    """
    import gymnasium as gym

    import spacegc_envs  # noqa: F401  (registration, in case the start-up hook is turned off)
    from spacegc_envs.guidance import ZemZevGuidance

    env = gym.make(env_id, render_mode="rgb_array" if dense else None)
    guidance = ZemZevGuidance(env.unwrapped.scenario)
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    states, total = [obs.astype(float)], 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(guidance(obs, info["time_of_flight_s"]))
        states.append(obs.astype(float))
        total += reward
        if terminated or truncated:
            wall = time.perf_counter() - start
            if dense:
                states = list(env.unwrapped.rendered_path())
            return env.unwrapped, np.array(states), info, total, wall


def _format_time(seconds: float) -> str:
    if seconds > 3e7:
        return f"{seconds / (365.25 * 86400):.4f} yr"
    if seconds > 2e5:
        return f"{seconds / 86400:.2f} d"
    return f"{seconds / 3600:.4f} h"


def _format_length(metres: float) -> str:
    return f"{metres / 1e3:,.1f} km" if metres >= 1e4 else f"{metres:,.2f} m"


OUTCOME_WORDS = {
    "target_event": "reached the target event",
    "time_limit": "time limit reached",
    "crash": "crashed",
    "escape": "escaped",
    "integration_step_limit": "integration step limit",
}


def _format_speed(metres_per_second: float) -> str:
    if metres_per_second >= 1e3:
        return f"{metres_per_second / 1e3:.3g} km/s"
    return f"{metres_per_second:.3g} m/s"


def outcome_label(info) -> str:
    """The episode's outcome in a figure's words (from the final ``info``)."""
    outcome = OUTCOME_WORDS.get(info["outcome"], str(info["outcome"]).replace("_", " "))
    converged = "converged" if info["converged"] else "not converged"
    error = info["position_error_m"]
    error_text = f"{error / ASTRONOMICAL_UNIT_M:.3g} AU" if error >= 1e10 else _format_length(error)
    return (
        f"{outcome} ({converged})\n"
        f"time of flight {_format_time(info['time_of_flight_s'])}, "
        f"$m_f/m_0$ = {info['final_mass_fraction']:.4f}\n"
        f"$e_r$ = {error_text}, $e_v$ = {_format_speed(info['velocity_error_m_s'])}"
    )


def _frame_words(scenario, landing: bool) -> str:
    if landing:
        return "body-fixed frame"
    if scenario.frame == "rotating":
        return "frame rotating with the target"
    return "heliocentric inertial frame"


def build_demo_figure(flights):
    """The demo's figure: one column per flight ``(env, states, info)`` (``env`` unwrapped,
    ``states`` non-dimensional rows), x-y above x-z, titled by scenario and outcome, each column
    with its legend. Returns the matplotlib ``Figure`` (Agg canvas attached)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from spacegc_envs.rendering import draw_trajectories, human_title, unique_legend_entries

    figure = Figure(figsize=(4.4 * len(flights), 10), dpi=110, layout="constrained")
    FigureCanvasAgg(figure)
    columns = figure.subfigures(1, len(flights), wspace=0.03, squeeze=False)[0]
    for column, (env, states, info) in zip(columns, flights, strict=True):
        scenario = env.scenario
        axes = column.subplots(2, 1)
        draw_trajectories(
            axes,
            scenario,
            [states],
            env._target,
            labels=["trajectory"],
            surface=env.surface_for_plots(),
            arrival_time=info["time_of_flight_s"] / scenario.units.time_s,
        )
        frame = _frame_words(scenario, env.surface_for_plots() is not None)
        column.suptitle(f"{human_title(scenario)}\n({frame})", fontsize=12, fontweight="bold")
        axes[0].set_title(outcome_label(info), fontsize=8.5)
        handles, labels = unique_legend_entries(*axes)
        column.legend(
            handles, labels, loc="outside lower center", ncol=2, fontsize=8, frameon=False
        )
    figure.suptitle(
        "ZEM/ZEV guidance on the four environments: x-y and x-z projections"
        " (landing bodies: sections through the target)",
        fontsize=13,
    )
    return figure


def save_demo_figure(figure, path) -> None:
    """Write the demo's figure (a PNG at its own resolution)."""
    figure.savefig(path)


def run(args: argparse.Namespace) -> int:
    import spacegc_envs

    print(" ".join(fmt.format(name) for name, fmt in COLUMNS))
    flights = []
    for env_id in spacegc_envs.env_ids():
        env, states, info, total, wall = fly(env_id, args.seed, dense=True)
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
        flights.append((env, states, info))
    save_demo_figure(build_demo_figure(flights), args.out)
    print(f"\nTrajectory plot (x-y and x-z projections, scenario frames): {args.out}")
    return 0
