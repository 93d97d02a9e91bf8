"""Trajectory figures: the environments' ``render()`` frames and the pieces of the demo's and the
evaluation's PNGs (matplotlib's Agg canvas, no pyplot).

Every drawing takes non-dimensional state rows (``scenario.units``) and draws them in the
scenario's frame, in AU for the interplanetary cases and km for the landings, in the x-y and x-z
projections, with equal axes and the Okabe-Ito colour-blind-safe palette. The context of each
scenario is drawn with it: the Sun, the target (and its orbit, or Earth's and Mars' orbits and
Mars at arrival for a moving target), or a landing body's section through the target (the
event's level set of its surface model, computed once per scenario and cached).

``render()`` frames reuse one figure per environment (keyed by the environment's target object):
the static part is drawn once and kept as a bitmap; a frame restores it and draws the path and
the spacecraft only (blitting), unless the path leaves the view and the limits must grow.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from spacegc_envs.scenarios import ASTRONOMICAL_UNIT_M, Scenario, SurfaceEvent

# Okabe & Ito's palette (distinguishable with the common colour-vision deficiencies).
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
}
COLORS = {
    "path": OKABE_ITO["blue"],
    "bundle": OKABE_ITO["sky_blue"],
    "nominal": OKABE_ITO["blue"],
    "start": OKABE_ITO["bluish_green"],
    "final": OKABE_ITO["black"],
    "target": OKABE_ITO["vermillion"],
    "sun": OKABE_ITO["orange"],
    "earth": OKABE_ITO["bluish_green"],
    "mars": OKABE_ITO["vermillion"],
    "body_fill": "0.86",
    "body_edge": "0.35",
}

HUMAN_TITLES = {
    "gtoc11": "GTOC11 rendezvous",
    "earth_mars": "Earth\N{EN DASH}Mars rendezvous",
    "psyche": "Psyche landing",
    "67p": "67P landing",
}

# Legend labels (the tests find the artists by them).
LABEL_START = "start"
LABEL_FINAL = "final position"
LABEL_TARGET = "target"
LABEL_MARS_ARRIVAL = "Mars at arrival"
LABEL_MARS_DEPARTURE = "Mars at departure"

PROJECTIONS = ((0, 1, "x", "y"), (0, 2, "x", "z"))
_UNITS_M = {"AU": ASTRONOMICAL_UNIT_M, "10$^6$ km": 1e9, "km": 1e3, "m": 1.0}


def human_title(scenario: Scenario) -> str:
    """A title for figures: "GTOC11 rendezvous", ..., or the scenario's own title."""
    return HUMAN_TITLES.get(scenario.name, scenario.title)


def display_unit(scenario: Scenario) -> tuple[float, str]:
    """(metres per unit, unit name) of the full-scale plots: AU or km."""
    if scenario.length_unit_m >= 1e9:
        return ASTRONOMICAL_UNIT_M, "AU"
    return 1e3, "km"


def length_unit(half_width_m: float) -> tuple[float, str]:
    """(metres per unit, unit name) for a view of half-width ``half_width_m``: AU, km or m."""
    if half_width_m >= 0.05 * ASTRONOMICAL_UNIT_M:
        return ASTRONOMICAL_UNIT_M, "AU"
    if half_width_m >= 2e8:
        return 1e9, "10$^6$ km"
    if half_width_m >= 5e3:
        return 1e3, "km"
    return 1.0, "m"


def unit_in_m(name: str) -> float:
    """Metres per unit of a unit name used in the axis labels ("AU", "km", ...)."""
    return _UNITS_M[name]


# ------------------------------------------------------------------------------- body shapes
_SURFACES: dict = {}
_SECTIONS: dict = {}


def scenario_surface(scenario: Scenario):
    """``(surface model, event level in m)`` of a landing scenario (cached), else ``None``: the
    level set the environment's event uses (``altitude_m``, or the target's altitude)."""
    if not isinstance(scenario.event, SurfaceEvent):
        return None
    key = (scenario.event.body, scenario.event.altitude_m, scenario.target_position_m)
    if key not in _SURFACES:
        from spacegc_envs.bodies import load_shipped_model

        model = load_shipped_model(scenario.event.body)
        if scenario.event.altitude_m is None:
            level_m = float(model.altitude(scenario.target_position_m))
        else:
            level_m = float(scenario.event.altitude_m)
        _SURFACES[key] = (model, level_m)
    return _SURFACES[key]


def body_sections(scenario: Scenario, surface, half_width_m=None, resolution: int = 241):
    """The event level set's sections through the target, one list of matplotlib ``Path`` (in
    metres, scenario frame) per projection of :data:`PROJECTIONS` (x-y at the target's z, x-z
    at its y). The region inside is closed polygons (with holes where the section has them).

    The grid is ``resolution`` points a side over +-``half_width_m`` about the target (default:
    about the body's centre, 1.6 mean radii). Cached per scenario, level and grid.
    """
    import contourpy
    from matplotlib.path import Path

    model, level_m = surface
    target = np.array(scenario.target_position_m, dtype=float)
    if half_width_m is None:
        centre, half = np.zeros(3), 1.6 * model.mean_radius_m
    else:
        centre, half = target, float(half_width_m)
    key = (scenario, float(level_m), id(model), tuple(centre), half, resolution)
    if key in _SECTIONS:
        return _SECTIONS[key][1]
    sections = []
    for i, j, _, _ in PROJECTIONS:
        a = np.linspace(centre[i] - half, centre[i] + half, resolution)
        b = np.linspace(centre[j] - half, centre[j] + half, resolution)
        grid_a, grid_b = np.meshgrid(a, b)
        points = np.tile(target, (grid_a.size, 1))
        points[:, i], points[:, j] = grid_a.ravel(), grid_b.ravel()
        altitude = model.altitude(points).reshape(grid_a.shape)
        generator = contourpy.contour_generator(a, b, altitude, fill_type="OuterCode")
        polygons, codes = generator.filled(float(altitude.min()) - 1.0, float(level_m))
        sections.append([Path(p, c) for p, c in zip(polygons, codes, strict=True)])
    # The model is kept with its sections, so that its id is not reused while the key lives.
    _SECTIONS[key] = (model, sections)
    if len(_SECTIONS) > 32:
        _SECTIONS.pop(next(iter(_SECTIONS)))
    return sections


def draw_body(axes, scenario: Scenario, surface, scale_m: float, origin_m=(0.0, 0.0, 0.0), **kw):
    """Fill the body's sections (see :func:`body_sections`) on a pair of projection axes, drawn
    in units of ``scale_m`` metres relative to ``origin_m``."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path

    sections = body_sections(scenario, surface, **kw)
    _, level_m = surface
    origin = np.asarray(origin_m, dtype=float)
    label = f"event surface (h = {format_length(level_m)})"
    for ax, (i, j, _, _), paths in zip(axes, PROJECTIONS, sections, strict=True):
        for k, path in enumerate(paths):
            vertices = (path.vertices - origin[[i, j]]) / scale_m
            patch = PathPatch(
                Path(vertices, path.codes),
                facecolor=COLORS["body_fill"],
                edgecolor=COLORS["body_edge"],
                lw=0.8,
                label=label if k == 0 else None,
                zorder=0.5,
            )
            ax.add_patch(patch)


def format_length(metres: float) -> str:
    """A length for labels: "577,000 km", "1 km", "51.5 m"."""
    if abs(metres) >= 1e6:
        return f"{metres / 1e3:,.0f} km"
    return f"{metres / 1e3:.3g} km" if abs(metres) >= 1e3 else f"{metres:.3g} m"


# ---------------------------------------------------------------------------------- orbits
def kepler_orbit(target, samples: int = 721) -> np.ndarray:
    """Positions (non-dimensional, (samples, 3)) around a KeplerTarget's ellipse."""
    anomaly = np.linspace(0.0, 2.0 * math.pi, samples)
    a, e = target.semi_major_axis, target.eccentricity
    b = a * math.sqrt(1.0 - e * e)
    return np.outer(a * (np.cos(anomaly) - e), target.p_hat) + np.outer(
        b * np.sin(anomaly), target.q_hat
    )


def _is_moving(target) -> bool:
    return hasattr(target, "semi_major_axis")


def draw_scene(axes, scenario: Scenario, target, surface=None, arrival_time=None) -> None:
    """The scenario's context on a pair of projection axes (full-scale units): the Sun and the
    target for the interplanetary cases, Earth's and Mars' orbits and Mars at departure (and at
    ``arrival_time``, non-dimensional, when given) for a moving target, the body's section for a
    landing (``surface = (model, level_m)``)."""
    from spacegc_envs.targets import KeplerTarget

    scale, unit = display_unit(scenario)
    length = scenario.units.length_m / scale
    if surface is not None:
        draw_body(axes, scenario, surface, scale)
    interplanetary = unit == "AU"
    if _is_moving(target):
        earth = KeplerTarget(
            np.array(scenario.initial_position_m) / scenario.units.length_m,
            np.array(scenario.initial_velocity_m_s) / scenario.units.velocity_m_s,
        )
        orbits = (
            (earth, COLORS["earth"], "Earth's orbit"),
            (target, COLORS["mars"], "Mars' orbit"),
        )
    else:
        orbits = ()
    departure = target.state_at(0.0)[0] * length
    for ax, (i, j, a, b) in zip(axes, PROJECTIONS, strict=True):
        if interplanetary:
            ax.plot(0, 0, "o", ms=8, color=COLORS["sun"], mec="0.3", mew=0.5, label="Sun", zorder=3)
        for body, color, label in orbits:
            points = kepler_orbit(body) * length
            ax.plot(points[:, i], points[:, j], "--", lw=0.8, color=color, label=label, zorder=1)
        if _is_moving(target):
            ax.plot(
                departure[i],
                departure[j],
                "o",
                ms=6,
                mfc="none",
                mec=COLORS["mars"],
                mew=1.2,
                label=LABEL_MARS_DEPARTURE,
                zorder=4,
            )
            if arrival_time is not None:
                arrival = target.state_at(float(arrival_time))[0] * length
                ax.plot(
                    arrival[i],
                    arrival[j],
                    "*",
                    ms=12,
                    color=COLORS["mars"],
                    mec="0.2",
                    mew=0.5,
                    label=LABEL_MARS_ARRIVAL,
                    zorder=5,
                )
        else:
            if interplanetary and scenario.frame == "rotating":
                radius = float(np.linalg.norm(departure))
                angle = np.linspace(0.0, 2.0 * math.pi, 361)
                if (i, j) == (0, 1):
                    ax.plot(
                        radius * np.cos(angle),
                        radius * np.sin(angle),
                        ":",
                        lw=0.8,
                        color=COLORS["target"],
                        label="target's orbit (inertial)",
                        zorder=1,
                    )
            ax.plot(
                departure[i],
                departure[j],
                "*",
                ms=12,
                color=COLORS["target"],
                mec="0.2",
                mew=0.5,
                label=LABEL_TARGET,
                zorder=5,
            )
        ax.set_xlabel(f"{a} [{unit}]")
        ax.set_ylabel(f"{b} [{unit}]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3, lw=0.5)


def draw_trajectories(
    axes,
    scenario: Scenario,
    trajectories,
    target,
    labels=None,
    surface=None,
    arrival_time=None,
    color=None,
    lw=1.2,
    scene=True,
    alpha=1.0,
) -> None:
    """Draw position histories (non-dimensional state rows) on a pair of projection axes, with
    their start and final positions, and the scenario's context (:func:`draw_scene`) unless
    ``scene=False``."""
    if scene:
        draw_scene(axes, scenario, target, surface, arrival_time)
    scale, _ = display_unit(scenario)
    length = scenario.units.length_m / scale
    labels = list(labels) if labels is not None else [None] * len(trajectories)
    color = color or COLORS["path"]
    for ax, (i, j, _, _) in zip(axes, PROJECTIONS, strict=True):
        for k, (states, label) in enumerate(zip(trajectories, labels, strict=True)):
            ax.plot(
                states[:, i] * length,
                states[:, j] * length,
                lw=lw,
                color=color,
                alpha=alpha,
                label=label,
                zorder=2,
            )
            first = k == 0
            ax.plot(
                states[0, i] * length,
                states[0, j] * length,
                "o",
                ms=5,
                color=COLORS["start"],
                mec="0.2",
                mew=0.4,
                label=LABEL_START if first else None,
                zorder=6,
            )
            ax.plot(
                states[-1, i] * length,
                states[-1, j] * length,
                "o",
                ms=3.5,
                color=COLORS["final"],
                label=LABEL_FINAL if first else None,
                zorder=6,
            )


def unique_legend_entries(*axes_or_figures):
    """(handles, labels) of the artists of the given axes, one per label, in drawing order."""
    entries: dict = {}
    for container in axes_or_figures:
        handles, labels = container.get_legend_handles_labels()
        for handle, label in zip(handles, labels, strict=True):
            entries.setdefault(label, handle)
    return list(entries.values()), list(entries.keys())


# ------------------------------------------------------------------------- render() frames
class FrameRenderer:
    """One environment's ``render()`` figure: the static scene drawn once, the path blitted.

    ``clock=True``: frames get a time (a moving target is drawn where it is, and the clock).
    """

    def __init__(
        self, scenario: Scenario, target, surface=None, clock=False, figsize=(8, 4), dpi=100
    ):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        # The target is not kept: the renderers are held in a dictionary keyed weakly by it.
        self.scenario, self.surface, self.clock = scenario, surface, clock
        self.figure = Figure(figsize=figsize, dpi=dpi, layout="constrained")
        self.canvas = FigureCanvasAgg(self.figure)
        self.axes = self.figure.subplots(1, 2)
        draw_scene(self.axes, scenario, target, surface)
        scale, _ = display_unit(scenario)
        self._length = scenario.units.length_m / scale
        self._paths, self._heads, self._starts, self._targets = [], [], [], []
        for ax in self.axes:
            ax.set_aspect("auto")  # equal scales kept by the limits (see _set_view)
            (path,) = ax.plot([], [], lw=1.2, color=COLORS["path"], label="trajectory", zorder=2)
            (start,) = ax.plot(
                [], [], "o", ms=5, color=COLORS["start"], mec="0.2", mew=0.4, label=LABEL_START
            )
            (head,) = ax.plot([], [], "o", ms=5, color=COLORS["final"], label="spacecraft")
            self._paths.append(path)
            self._starts.append(start)
            self._heads.append(head)
            if clock and _is_moving(target):
                (mars,) = ax.plot(
                    [], [], "*", ms=12, color=COLORS["mars"], mec="0.2", mew=0.5, label="Mars now"
                )
                self._targets.append(mars)
        handles, labels = unique_legend_entries(*self.axes)
        self.figure.legend(handles, labels, loc="outside right center", fontsize=7, frameon=False)
        frame = f"{scenario.frame} frame" + (" (body-fixed)" if surface is not None else "")
        self.figure.suptitle(f"{human_title(scenario)}, {frame}", fontsize=10)
        self._clock = self.figure.text(0.01, 0.99, "", fontsize=8, va="top", ha="left")
        self._static = self._static_box()
        self._dynamic = [*self._paths, *self._starts, *self._heads, *self._targets, self._clock]
        self._background = None
        self._view = None
        self._count = 0

    def _static_box(self) -> np.ndarray:
        """Per projection, (low, high) of the scene's drawn data, in plot units."""
        boxes = []
        for ax in self.axes:
            ax.relim()
            limits = ax.dataLim
            boxes.append(np.array([[limits.x0, limits.y0], [limits.x1, limits.y1]]))
        return np.array(boxes)

    def _apply_limits(self, box: np.ndarray) -> None:
        for ax, (low, high) in zip(self.axes, box, strict=True):
            centre, half = 0.5 * (low + high), 0.5 * (high - low)
            half = 1.08 * np.maximum(half, 1e-12 + 0.02 * half.max())
            # Equal scales on both axes, by widening one range to the axes' shape (the limits
            # are set, not left to matplotlib's aspect adjustment, which would warn).
            extent = ax.get_window_extent()
            ratio = extent.height / extent.width
            half = np.maximum(half, [half[1] / ratio, half[0] * ratio])
            ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
            ax.set_ylim(centre[1] - half[1], centre[1] + half[1])

    def _set_view(self, box: np.ndarray) -> None:
        """Redraw the static part for new limits (the layout follows the new tick labels)."""
        for artist in self._dynamic:
            artist.set_visible(False)
        self._apply_limits(box)
        self.figure.draw_without_rendering()  # the constrained layout for these tick labels
        self._apply_limits(box)  # the axes' shape in that layout
        self.figure.set_layout_engine("none")
        self.canvas.draw()
        self.figure.set_layout_engine("constrained")
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)
        for artist in self._dynamic:
            artist.set_visible(True)
        self._view = np.array(
            [
                [[ax.get_xlim()[0], ax.get_ylim()[0]], [ax.get_xlim()[1], ax.get_ylim()[1]]]
                for ax in self.axes
            ]
        )

    def frame(self, states: np.ndarray, time=None, target=None) -> np.ndarray:
        """An RGB image (H, W, 3) of ``states`` (non-dimensional rows) over the scene; ``time``
        (non-dimensional) places a moving ``target`` and writes the clock."""
        states = np.asarray(states, dtype=float)
        positions = states[:, :3] * self._length
        box = np.array(
            [
                [positions[:, [i, j]].min(axis=0), positions[:, [i, j]].max(axis=0)]
                for i, j, _, _ in PROJECTIONS
            ]
        )
        mars = None
        if self._targets and time is not None and target is not None:
            mars = target.state_at(float(time))[0] * self._length
            point = np.array([[mars[i], mars[j]] for i, j, _, _ in PROJECTIONS])
            box = np.stack([np.minimum(box[:, 0], point), np.maximum(box[:, 1], point)], axis=1)
        outside = self._view is None or bool(
            (box[:, 0] < self._view[:, 0]).any() or (box[:, 1] > self._view[:, 1]).any()
        )
        restarted = len(states) < self._count
        self._count = len(states)
        if outside or restarted:
            union = np.stack(
                [
                    np.minimum(self._static[:, 0], box[:, 0]),
                    np.maximum(self._static[:, 1], box[:, 1]),
                ],
                axis=1,
            )
            if outside and not restarted and self._view is not None:
                # Grow by more than needed: a path that keeps leaving the view redraws rarely.
                centre = 0.5 * (union[:, 0] + union[:, 1])
                union = centre[:, None] + 1.15 * (union - centre[:, None])
            self._set_view(union)
        canvas = self.canvas
        canvas.restore_region(self._background)
        for ax, (i, j, _, _), path, start, head in zip(
            self.axes, PROJECTIONS, self._paths, self._starts, self._heads, strict=True
        ):
            path.set_data(positions[:, i], positions[:, j])
            start.set_data(positions[:1, i], positions[:1, j])
            head.set_data(positions[-1:, i], positions[-1:, j])
            ax.draw_artist(path)
            ax.draw_artist(start)
            ax.draw_artist(head)
        if mars is not None:
            for ax, (i, j, _, _), marker in zip(self.axes, PROJECTIONS, self._targets, strict=True):
                marker.set_data([mars[i]], [mars[j]])
                ax.draw_artist(marker)
        if self.clock and time is not None:
            seconds = float(time) * self.scenario.units.time_s
            self._clock.set_text(f"t = {_format_duration(seconds)}")
            self.figure.draw_artist(self._clock)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _format_duration(seconds: float) -> str:
    if seconds >= 2e5:
        return f"{seconds / 86400:.1f} d"
    return f"{seconds / 3600:.3f} h"


def _same_surface(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return a[0] is b[0] and a[1] == b[1]


_RENDERERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def plot_trajectory(
    scenario: Scenario, states: np.ndarray, target, surface=None, time=None
) -> np.ndarray:
    """An RGB image (H, W, 3, uint8) of one trajectory's x-y and x-z projections.

    One figure per ``target`` object (one per environment) is kept and reused while the
    scenario and surface stay the same. ``time`` (non-dimensional, optional): the current time,
    to place a moving target and show the clock.
    """
    renderer = _RENDERERS.get(target)
    if (
        renderer is None
        or renderer.scenario != scenario
        or not _same_surface(renderer.surface, surface)
        or renderer.clock != (time is not None)
    ):
        renderer = FrameRenderer(scenario, target, surface, clock=time is not None)
        _RENDERERS[target] = renderer
    return renderer.frame(states, time, target)
