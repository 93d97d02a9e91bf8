"""Trajectory plots (``render_mode="rgb_array"`` and the demo's PNG), with matplotlib's Agg backend."""

from __future__ import annotations

import numpy as np

from spacegc_envs.scenarios import ASTRONOMICAL_UNIT_M, Scenario

_PROJECTIONS = ((0, 1, "x", "y"), (0, 2, "x", "z"))


def _display_unit(scenario: Scenario) -> tuple[float, str]:
    if scenario.length_unit_m >= 1e9:
        return ASTRONOMICAL_UNIT_M, "AU"
    return 1e3, "km"


def draw_surface_sections(axes, scenario: Scenario, surface) -> None:
    """Outline the event level set of ``surface = (model, level_m)`` in the two projection planes
    through the target (x-y at the target's z, x-z at its y)."""
    model, level_m = surface
    scale, _ = _display_unit(scenario)
    extent = 1.6 * model.mean_radius_m
    grid = np.linspace(-extent, extent, 181)
    a, b = np.meshgrid(grid, grid)
    target = np.array(scenario.target_position_m)
    for ax, (i, j, _, _) in zip(axes, _PROJECTIONS, strict=True):
        points = np.tile(target, (a.size, 1))
        points[:, i], points[:, j] = a.ravel(), b.ravel()
        altitude = model.altitude(points).reshape(a.shape)
        ax.contourf(
            a / scale, b / scale, altitude, levels=[altitude.min(), level_m], colors=["0.85"]
        )
        ax.contour(a / scale, b / scale, altitude, levels=[level_m], colors=["0.4"], linewidths=0.8)


def draw_trajectories(
    axes, scenario: Scenario, trajectories, target, labels=None, surface=None
) -> None:
    """Draw position histories (non-dimensional state rows) on a pair of projection axes, and the
    body's event surface when ``surface = (model, level_m)`` is given."""
    if surface is not None:
        draw_surface_sections(axes, scenario, surface)
    scale, unit = _display_unit(scenario)
    length = scenario.units.length_m / scale
    target_position = np.array(scenario.target_position_m) / scale
    labels = labels or [None] * len(trajectories)
    for ax, (i, j, a, b) in zip(axes, _PROJECTIONS, strict=True):
        for states, label in zip(trajectories, labels, strict=True):
            ax.plot(states[:, i] * length, states[:, j] * length, lw=1.2, label=label)
            ax.plot(states[0, i] * length, states[0, j] * length, "o", ms=4, color="tab:green")
        ax.plot(target_position[i], target_position[j], "*", ms=10, color="tab:red", label="target")
        ax.plot(0, 0, "o", ms=6, color="orange" if unit == "AU" else "grey")
        ax.set_xlabel(f"{a} [{unit}]")
        ax.set_ylabel(f"{b} [{unit}]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{scenario.name}: {scenario.frame} frame")


def plot_trajectory(scenario: Scenario, states: np.ndarray, target, surface=None) -> np.ndarray:
    """An RGB image (H, W, 3) of one trajectory's x-y and x-z projections."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8, 4), dpi=80)
    canvas = FigureCanvasAgg(figure)
    axes = figure.subplots(1, 2)
    draw_trajectories(axes, scenario, [states], target, surface=surface)
    figure.tight_layout()
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3]
    return image.copy()
