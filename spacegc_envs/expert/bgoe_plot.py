"""The figure of a BGOE dataset (:mod:`spacegc_envs.expert.bgoe`): its bundles of optimal
trajectories and their controls, as in the paper's figures of the generated examples.

``spacegc-envs generate psyche --out data/psyche --quick --plot bgoe_psyche.png`` writes it after
generating; :func:`plot_dataset` draws an existing dataset directory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spacegc_envs.expert.bgoe import bundle_kind, load_arrays, read_manifest
from spacegc_envs.scenarios import get_scenario

# Trajectories drawn per bundle: enough to show a bundle's spread, few enough to see through.
DEFAULT_PER_BUNDLE = 40


def _format_si(value: float, unit: str) -> str:
    """``value`` with its unit, in km above 10 km (a box half-width on an axis label)."""
    if unit == "m" and value >= 1e4:
        return f"{value / 1e3:,.0f} km"
    return f"{value:,.3g} {unit}"


def _subsample(bundle: np.ndarray, per_bundle: int) -> np.ndarray:
    """Indices of at most ``per_bundle`` rows of each bundle, the first ones (the generator's
    order is random already, so the first rows are a fair sample)."""
    keep = [np.flatnonzero(bundle == b)[:per_bundle] for b in np.unique(bundle)]
    return np.concatenate(keep) if keep else np.zeros(0, dtype=int)


def bundle_label(index: int, report: dict) -> str:
    """A bundle's legend entry: its number, costate perturbation (or box-filling fraction) and
    time-of-flight factor."""
    label = f"{index}: {bundle_kind(report)}, T x {report['tf_factor']:g}"
    fraction = report.get("initial_mass_fraction", 1.0)
    return label if fraction == 1.0 else f"{label}, m0 x {fraction:g}"


def dataset_figure(directory: str | Path, per_bundle: int = DEFAULT_PER_BUNDLE):
    """A matplotlib ``Figure`` (Agg canvas attached) of the dataset in ``directory``.

    Top: the x-y and x-z projections of up to ``per_bundle`` trajectories of each bundle in the
    scenario frame, coloured by bundle, with the scenario's context
    (:func:`spacegc_envs.rendering.draw_scene`; Earth-Mars' Mars at the nominal arrival, where
    every trajectory of the dataset ends). Bottom left: where the drawn trajectories start,
    relative to the nominal start, inside the box of the initial-condition errors that
    the generator accepts, as position x against velocity x in box half-widths (random costate
    perturbations spread the starts in position far more than in velocity; box-filling bundles
    fill both). Bottom right: the optimal control along them against the fraction
    of each one's time of flight, the throttle for the mass-optimal cases and, for the
    time-optimal one (always at full thrust), the thrust direction's in-plane angle.
    """
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from spacegc_envs.rendering import (
        draw_scene,
        draw_trajectories,
        human_title,
        scenario_surface,
        unique_legend_entries,
    )
    from spacegc_envs.targets import scenario_target

    manifest = read_manifest(directory)
    arrays = load_arrays(directory)
    scenario = get_scenario(manifest["scenario"])
    rows = _subsample(arrays["bundle"], per_bundle)
    fuel = scenario.objective == "mass"

    figure = Figure(figsize=(12, 11), dpi=110, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2)
    projection_axes, (start_axes, control_axes) = axes[0], axes[1]
    # The starts in box half-widths (box_scale included): position x, velocity x.
    units = manifest["units"]
    box_m = manifest["box"]["dr"] * units["length_m"]
    box_m_s = manifest["box"]["dv"] * units["length_m"] / units["time_s"]
    nominal_start = np.array([scenario.initial_position_m[0], scenario.initial_velocity_m_s[0]])
    target = scenario_target(scenario)
    nominal_tof = manifest["nominal_time_of_flight"]
    draw_scene(
        projection_axes[:2],
        scenario,
        target,
        scenario_surface(scenario),
        arrival_time=nominal_tof,
    )
    # Each sample's share of its trajectory's time of flight (jittered datasets are not evenly
    # sampled, so it comes from the stored times, not from the sample index).
    elapsed_fraction = 1.0 - arrays["time_to_go"] / arrays["time_of_flight"][:, None]
    palette = colormaps["viridis"]
    reports = manifest["bundles"]
    for index, report in enumerate(reports):
        mine = rows[arrays["bundle"][rows] == index]
        if not len(mine):
            continue
        color = palette(index / max(len(reports) - 1, 1))
        label = bundle_label(index, report)
        draw_trajectories(
            projection_axes[:2],
            scenario,
            [arrays["state"][i] for i in mine],
            target,
            labels=[label] + [None] * (len(mine) - 1),
            color=color,
            lw=0.6,
            alpha=0.7,
            scene=False,
        )
        for i in mine:
            if fuel:
                control = arrays["throttle"][i]
            else:
                direction = arrays["direction"][i]
                control = np.degrees(np.unwrap(np.arctan2(direction[:, 1], direction[:, 0])))
            control_axes.plot(elapsed_fraction[i], control, lw=0.6, alpha=0.6, color=color)
        start = arrays["initial_state"][mine]
        start_si = np.stack(
            [start[:, 0] * units["length_m"], start[:, 3] * units["length_m"] / units["time_s"]],
            axis=1,
        )
        offsets = (start_si - nominal_start) / np.array([box_m, box_m_s])
        start_axes.plot(offsets[:, 0], offsets[:, 1], "o", ms=3, color=color, alpha=0.8)
    start_axes.plot([-1, 1, 1, -1, -1], [-1, -1, 1, 1, -1], "k--", lw=0.8)
    start_axes.set_xlabel(f"(x - x0) / {_format_si(box_m, 'm')}")
    start_axes.set_ylabel(f"(vx - vx0) / {_format_si(box_m_s, 'm/s')}")
    start_axes.set_title(
        "starts about the nominal one, in the IC box (its half-widths)", fontsize=9
    )
    start_axes.set_aspect("equal", adjustable="datalim")
    start_axes.grid(alpha=0.3, lw=0.5)
    control_axes.set_xlabel("fraction of the time of flight")
    control_axes.set_ylabel("throttle" if fuel else "thrust direction in the x-y plane [deg]")
    control_axes.grid(alpha=0.3, lw=0.5)
    total = len(arrays["bundle"])
    figure.suptitle(
        f"{human_title(scenario)}: BGOE optimal examples, {len(rows)} of {total} trajectories "
        f"({len(reports)} bundles)"
    )
    handles, labels = unique_legend_entries(projection_axes[0], projection_axes[1])
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    return figure


def plot_dataset(
    directory: str | Path, path: str | Path, per_bundle: int = DEFAULT_PER_BUNDLE
) -> Path:
    """Write :func:`dataset_figure` of ``directory`` as a PNG at ``path``; returns the path."""
    dataset_figure(directory, per_bundle).savefig(path)
    return Path(path)
