"""Trajectory-bundle plots (the paper's figures of trajectories under initial-condition errors)."""

from __future__ import annotations

import numpy as np

# The zoom's half-width: at least this many convergence radii, else the spread of the final
# positions about the target (with a margin), leaving out finals farther than OUTLIER_RADII
# convergence radii (failed runs: they are counted in the panel title, the zoom stays a zoom).
ZOOM_MIN_RADII = 3.0
ZOOM_MARGIN = 1.25
OUTLIER_RADII = 20.0


def _step_times(run, scenario) -> np.ndarray:
    """Non-dimensional times of a run's recorded states: one per step, the last at arrival."""
    u = scenario.units
    count = len(run.trajectory)
    times = np.arange(count) * (scenario.action_interval_s / u.time_s)
    times = np.minimum(times, run.time_of_flight_s / u.time_s)
    times[-1] = run.time_of_flight_s / u.time_s
    return times


def relative_positions_m(run, scenario, target) -> np.ndarray:
    """A run's positions (m) relative to the target where it is at each recorded state."""
    positions = np.asarray(run.trajectory[:, :3], dtype=float) * scenario.units.length_m
    if scenario.target_motion == "fixed":
        return positions - np.array(scenario.target_position_m)
    target_m = np.array([target.state_at(t)[0] for t in _step_times(run, scenario)])
    return positions - target_m * scenario.units.length_m


def zoom_half_width_m(final_distances_m, convergence_m: float) -> tuple[float, int]:
    """(half-width in m, finals left out) of the arrival zoom; see the module's constants."""
    d = np.asarray(final_distances_m, dtype=float)
    if d.size == 0:
        return ZOOM_MIN_RADII * convergence_m, 0
    kept = d[d <= OUTLIER_RADII * convergence_m]
    spread = ZOOM_MARGIN * float(kept.max()) if kept.size else 0.0
    return max(ZOOM_MIN_RADII * convergence_m, spread), int(d.size - kept.size)


def bundle_figure(result, kind: str = "IC", max_trajectories: int | None = None):
    """The figure of the ``kind`` trajectories (and the nominal one), or ``None`` when the
    evaluation kept no trajectories. Returns a matplotlib ``Figure`` (Agg canvas attached).

    Top row: the x-y and x-z projections of the whole bundle in the scenario frame, with the
    scenario's context (:func:`spacegc_envs.rendering.draw_scene`: orbits, Mars at the nominal
    arrival, a landing body's section through the target). Bottom row: the arrival, in positions
    relative to the target where it is at each state (so that a moving target's final positions
    are their errors), over a few convergence radii or the spread of the final positions, with
    the convergence sphere (and the body's section, finer) drawn. The bottom axes are
    ``figure.zoom_axes``, the top ones ``figure.full_axes``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from spacegc_envs.rendering import (
        COLORS,
        LABEL_FINAL,
        PROJECTIONS,
        draw_body,
        draw_scene,
        draw_trajectories,
        format_length,
        human_title,
        length_unit,
        scenario_surface,
        unique_legend_entries,
    )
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
    surface = scenario_surface(s)
    everything = runs + nominal
    reference = nominal[0] if nominal else runs[0]

    figure = Figure(figsize=(11, 11), dpi=110, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2)
    full, zoom = axes[0], axes[1]

    draw_scene(full, s, target, surface, arrival_time=reference.time_of_flight_s / u.time_s)
    if runs:
        draw_trajectories(
            full,
            s,
            [r.trajectory for r in runs],
            target,
            labels=[f"{kind} runs"] + [None] * (len(runs) - 1),
            color=COLORS["bundle"],
            lw=0.7,
            alpha=0.8,
            scene=False,
        )
    if nominal:
        draw_trajectories(
            full, s, [nominal[0].trajectory], target, labels=["nominal"], lw=1.6, scene=False
        )

    # The zoom: relative positions, in a unit fit to its size.
    relative = [relative_positions_m(r, s, target) for r in everything]
    finals = np.array([p[-1] for p in relative])
    half_m, left_out = zoom_half_width_m(np.linalg.norm(finals, axis=1), s.convergence_position_m)
    scale, unit = length_unit(half_m)
    if surface is not None:
        # A finer section about the target, over the zoom (and a margin).
        draw_body(
            zoom,
            s,
            surface,
            scale,
            origin_m=s.target_position_m,
            half_width_m=1.5 * half_m,
        )
    angle = np.linspace(0.0, 2.0 * np.pi, 361)
    radius = s.convergence_position_m / scale
    for ax, (i, j, a, b) in zip(zoom, PROJECTIONS, strict=True):
        for k, path in enumerate(relative):
            is_nominal = k >= len(runs)
            ax.plot(
                path[:, i] / scale,
                path[:, j] / scale,
                lw=1.6 if is_nominal else 0.7,
                color=COLORS["nominal"] if is_nominal else COLORS["bundle"],
                alpha=1.0 if is_nominal else 0.8,
                zorder=2,
            )
        ax.plot(
            finals[:, i] / scale,
            finals[:, j] / scale,
            "o",
            ms=3,
            color=COLORS["final"],
            label=LABEL_FINAL,
            zorder=6,
        )
        ax.plot(
            radius * np.cos(angle),
            radius * np.sin(angle),
            ":",
            lw=1.0,
            color=COLORS["target"],
            label=f"convergence radius ({format_length(s.convergence_position_m)})",
            zorder=3,
        )
        ax.plot(
            0,
            0,
            "*",
            ms=12,
            color=COLORS["target"],
            mec="0.2",
            mew=0.5,
            label="target (at each arrival)" if s.target_motion != "fixed" else "target",
            zorder=5,
        )
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(-half_m / scale, half_m / scale)
        ax.set_ylim(-half_m / scale, half_m / scale)
        ax.set_xlabel(f"$\\Delta${a} [{unit}]")
        ax.set_ylabel(f"$\\Delta${b} [{unit}]")
        ax.grid(alpha=0.3, lw=0.5)
        note = f" ({left_out} of {len(finals)} finals farther)" if left_out else ""
        ax.set_title(f"arrival, relative to the target{note}", fontsize=10)
    for ax in full:
        ax.set_title("whole transfer", fontsize=10)

    handles, labels = unique_legend_entries(*full, *zoom)
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    converged = sum(r.converged for r in runs)
    figure.suptitle(
        f"{result.policy.name} on {human_title(s)} ({result.env_id}): {len(runs)} runs with "
        f"{kind} errors, {converged} converged in full state"
    )
    figure.full_axes, figure.zoom_axes = list(full), list(zoom)
    return figure


def plot_bundle(
    result, path: str, kind: str = "IC", max_trajectories: int | None = None
) -> str | None:
    """Write :func:`bundle_figure` as a PNG at ``path``; the path, or ``None`` when the
    evaluation kept no trajectories."""
    figure = bundle_figure(result, kind, max_trajectories)
    if figure is None:
        return None
    figure.savefig(path)
    return path
