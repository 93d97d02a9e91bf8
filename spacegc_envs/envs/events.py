"""Terminal events of an episode, as ``(expression, direction)`` pairs in non-dimensional units.

:func:`spacegc_envs.dynamics.make_integrator` turns them into heyoka ``t_event`` objects (or
``t_event_batch`` ones for the batched vector environment).

The integrator stops exactly on the first event to trigger (heyoka locates its time by
polynomial root finding on the Taylor expansion), so an episode ends at the event, not at a step
boundary.

Rendezvous scenarios have one integrator ("stage") with the target-sphere, crash and escape events.

Landing scenarios have two stages, because heyoka also sizes its timestep on the event equations:
the surface network's rapid spatial variation would force dozens of Taylor steps per action step
everywhere, even 100 km from the body. Far from the body (stage 0) the only events are entering
the body's bounding sphere (a radius that contains the whole event level set) and escaping; on
entering, the environment hands the state over to stage 1, which carries the surface event and
an exit event that hands it back. Both stages are compiled once; the hand-over happens at an
event, so it is exact, and the episode is the same as with one integrator. Most near-surface
steps are screened (:mod:`spacegc_envs.envs.surface_screen`): taken without the surface event
where the step's Taylor polynomial provably stays above the event's level.

The exit sphere is larger than the entry sphere by :data:`EXIT_SPHERE_MARGIN` (relative).
On one sphere, a lander handed back to stage 0 would start on the entry event's zero, where
rounding decides its sign: one that left stage 1 grazing and turned back in at once could
re-enter without the entry function ever turning positive, fly on in stage 0 (which has no
surface event) and go through the body. A 67P training run failed so, once in about 20 M steps
(the integration failed in stage 0 at the nucleus' centre; that grazing was the cause is
inferred). With the margin, the far stage's entry function starts at about 2e-4 b^2, far above
rounding, at the cost of 1e-4 b of near stage outside the entry sphere (0.28 m on 67P, 15 m on
Psyche).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import heyoka as hy
import numpy as np

from spacegc_envs.scenarios import Scenario, SphereEvent, SurfaceEvent

TARGET_EVENT = "target_event"
# The near stage's exit sphere over its entry sphere (radii): a hysteresis (see the module doc).
EXIT_SPHERE_MARGIN = 1e-4
# Outcomes of the form "stage:<k>" hand the state over to stage k.
STAGE_SWITCH_PREFIX = "stage:"


@dataclass(frozen=True)
class Stage:
    """The events of one integrator (``(expression, direction)`` pairs) and the outcome name of
    each, in integrator order."""

    events: list
    outcomes: tuple[str, ...]
    # Heyoka's compact mode for this stage's integrator: on for a network event (it compiles in
    # seconds instead of minutes, for a somewhat slower step).
    compact_mode: bool = False
    # The near-surface stage's screen (envs/surface_screen.py): steps proven to stay above the
    # surface event's level run in a twin integrator without it (the stage's first event).
    screen: object | None = None

    @property
    def screened_events(self) -> list:
        """The events of the screened twin integrator: all but the surface event (the first);
        the twin's event k is the stage's event k + 1."""
        return self.events[1:]


@dataclass(frozen=True)
class TerminalEvents:
    """The stages of one scenario; the episode starts in the stage that contains the start."""

    stages: list[Stage]
    # For a surface event: the altitude (m) of the level set, the surface model, and the radius
    # (non-dimensional) of the sphere that separates the stages.
    surface_level_m: float | None = None
    surface_model: object | None = None
    bounding_radius: float | None = None
    episode_outcomes: tuple[str, ...] = field(default=(TARGET_EVENT, "crash", "escape"))

    def stage_of(self, position) -> int:
        """The stage for a start at ``position`` (non-dimensional)."""
        if self.bounding_radius is None:
            return 0
        return 1 if float(np.dot(position, position)) < self.bounding_radius**2 else 0


def _radius_squared(x, y, z):
    return hy.sum([x * x, y * y, z * z])


@functools.lru_cache(maxsize=16)
def _bounding_radius_cached(body: str, level_m: float) -> float:
    from spacegc_envs.bodies import load_shipped_model

    return bounding_radius_m(load_shipped_model(body), level_m)


@functools.lru_cache(maxsize=16)
def _surface_screen(body: str, level_m: float, length_m: float):
    from spacegc_envs.bodies import load_shipped_model
    from spacegc_envs.envs.surface_screen import SurfaceScreen

    return SurfaceScreen(load_shipped_model(body), level_m, length_m)


def bounding_radius_m(
    model, level_m: float, n_directions: int = 4000, margin: float = 0.05
) -> float:
    """A radius (m) beyond which the model's altitude exceeds ``level_m`` in every direction.

    Sphere tracing along ``n_directions`` quasi-uniform rays from 3 mean radii inward: the
    altitude is a distance, so stepping inward by (a fraction of) its excess over the level
    cannot jump over the level set, and each ray stops at its outermost crossing. The result is
    the largest crossing plus ``margin`` mean radii.
    """
    mean_radius = model.mean_radius_m
    k = np.arange(n_directions) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / n_directions)
    azimuth = math.pi * (1.0 + 5.0**0.5) * k  # Fibonacci sphere
    directions = np.stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1
    )
    radius = np.full(n_directions, 3.0 * mean_radius + level_m)
    active = np.arange(n_directions)
    for _ in range(200):
        excess = model.altitude(directions[active] * radius[active, None]) - level_m
        moving = excess > 1e-3 * mean_radius
        if not moving.any():
            break
        active = active[moving]
        # 0.8: a fitted distance may have slopes somewhat above 1.
        radius[active] -= 0.8 * excess[moving]
    else:
        raise ValueError("sphere tracing of the surface model's level set did not converge")
    return float(radius.max() + margin * mean_radius)


def build_terminal_events(scenario: Scenario, target) -> TerminalEvents:
    """The stages and events of ``scenario``; ``target`` gives the target's motion."""
    length_m = scenario.units.length_m
    x, y, z = hy.make_vars("x", "y", "z")
    negative, positive = hy.event_direction.negative, hy.event_direction.positive
    escape = scenario.escape_radius_m / length_m
    escape_event = (escape * escape - _radius_squared(x, y, z), negative)
    crash_events, crash_outcomes = [], []
    if scenario.crash_radius_m is not None:
        crash = scenario.crash_radius_m / length_m
        crash_events.append((_radius_squared(x, y, z) - crash * crash, negative))
        crash_outcomes.append("crash")

    if isinstance(scenario.event, SphereEvent):
        tx, ty, tz = target.position_expression(hy.time)
        radius = scenario.event.radius_m / length_m
        distance_squared = _radius_squared(x - tx, y - ty, z - tz)
        sphere = (distance_squared - radius * radius, negative)
        stage = Stage(
            [sphere, *crash_events, escape_event], (TARGET_EVENT, *crash_outcomes, "escape")
        )
        return TerminalEvents([stage])

    if not isinstance(scenario.event, SurfaceEvent):
        raise TypeError(f"unsupported event {scenario.event!r}")
    from spacegc_envs.bodies import load_shipped_model

    model = load_shipped_model(scenario.event.body)
    if scenario.event.altitude_m is None:
        level_m = float(model.altitude(scenario.target_position_m))
    else:
        level_m = float(scenario.event.altitude_m)
    bound = _bounding_radius_cached(scenario.event.body, level_m) / length_m
    inside = _radius_squared(x, y, z) - bound * bound
    exit_radius = bound * (1.0 + EXIT_SPHERE_MARGIN)
    outside = _radius_squared(x, y, z) - exit_radius * exit_radius
    altitude_m = model.altitude_expression(length_m * x, length_m * y, length_m * z)
    surface = ((altitude_m - level_m) / length_m, negative)
    far = Stage(
        [(inside, negative), *crash_events, escape_event],
        (f"{STAGE_SWITCH_PREFIX}1", *crash_outcomes, "escape"),
    )
    near = Stage(
        [surface, (outside, positive), *crash_events],
        (TARGET_EVENT, f"{STAGE_SWITCH_PREFIX}0", *crash_outcomes),
        compact_mode=True,
        screen=_surface_screen(scenario.event.body, level_m, length_m),
    )
    return TerminalEvents([far, near], level_m, model, bound)
