"""Trajectory-bundle plots (the paper's figures of trajectories under initial-condition errors)."""

from __future__ import annotations

import numpy as np


def _display_scale(scenario) -> float:
    # The unit draw_trajectories uses: AU for the interplanetary cases, km otherwise.
    from spacegc_envs.scenarios import ASTRONOMICAL_UNIT_M

    return ASTRONOMICAL_UNIT_M if scenario.length_unit_m >= 1e9 else 1e3


def plot_bundle(
    result, path: str, kind: str = "IC", max_trajectories: int | None = None
) -> str | None:
    """Write a PNG of the ``kind`` trajectories (and the nominal one) in the scenario frame.

    Top row: the x-y and x-z projections of the whole bundle, as in the paper's figures, drawn by
    :func:`spacegc_envs.rendering.draw_trajectories`; bottom row: the same, zoomed on the arrival
    (the final positions, and the target where it is at each arrival, marked x, for a moving
    target). Returns the path, or ``None`` when the evaluation kept no trajectories.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from spacegc_envs.rendering import draw_trajectories
    from spacegc_envs.targets import scenario_target

    runs = [r for r in result.of_kind(kind) if r.trajectory is not None]
    nominal = [r for r in result.of_kind("nominal") if r.trajectory is not None]
    if not runs and not nominal:
        return None
    if max_trajectories is not None:
        runs = runs[:max_trajectories]
    s = result.scenario
    u = s.units
    target = scenario_target(s)
    scale = u.length_m / _display_scale(s)
    figure = Figure(figsize=(11, 9.5), dpi=100)
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2)
    finals, arrivals = [], []
    for r in runs + nominal:
        finals.append(r.trajectory[-1, :3] * scale)
        arrivals.append(target.state_at(r.time_of_flight_s / u.time_s)[0] * scale)
    finals, arrivals = np.array(finals), np.array(arrivals)
    for row in axes:
        if runs:
            draw_trajectories(row, s, [r.trajectory for r in runs], target)
        if nominal:
            draw_trajectories(row, s, [nominal[0].trajectory], target, labels=["nominal"])
        for ax, (i, j) in zip(row, ((0, 1), (0, 2)), strict=True):
            ax.plot(finals[:, i], finals[:, j], ".", ms=3, color="black", label="final positions")
            if s.target_motion != "fixed":
                ax.plot(
                    arrivals[:, i],
                    arrivals[:, j],
                    "x",
                    ms=5,
                    color="tab:red",
                    label="target at arrival",
                )
    # Zoom: the box holding the final positions and the target (at arrival), with a margin.
    # (For a moving target, the star drawn at its initial position is left out of the box.)
    points = np.vstack([finals, arrivals])
    for ax, (i, j) in zip(axes[1], ((0, 1), (0, 2)), strict=True):
        low, high = points[:, [i, j]].min(axis=0), points[:, [i, j]].max(axis=0)
        centre = 0.5 * (low + high)
        half = 0.6 * max(float((high - low).max()), 1e-9)
        # A square box with equal axes (draw_trajectories' "datalim" aspect would override limits).
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_title("arrival (zoom)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    axes[0][0].legend(unique.values(), unique.keys(), loc="best", fontsize=8)
    converged = sum(r.converged for r in runs)
    figure.suptitle(
        f"{result.policy.name} on {result.env_id}: {len(runs)} runs with {kind} errors "
        f"({converged} converged in full state)"
    )
    figure.tight_layout()
    figure.savefig(path)
    return path
