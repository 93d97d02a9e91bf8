"""Terminal events of an episode, as heyoka ``t_event`` objects, in non-dimensional units.

The integrator stops exactly on the first event to trigger (heyoka locates its time by
polynomial root finding on the Taylor expansion), so an episode ends at the event, not at a step
boundary. Order in the integrator: the target event first, then crash, then escape.
"""

from __future__ import annotations

from dataclasses import dataclass

import heyoka as hy

from spacegc_envs.scenarios import Scenario, SphereEvent, SurfaceEvent


@dataclass(frozen=True)
class TerminalEvents:
    """The events of one scenario and the outcome name of each, in integrator order."""

    events: list
    outcomes: tuple[str, ...]
    # For a surface event: the altitude (m) of the level set and the surface model used.
    surface_level_m: float | None = None
    surface_model: object | None = None


def _radius_squared(x, y, z):
    return hy.sum([x * x, y * y, z * z])


def build_terminal_events(scenario: Scenario, target) -> TerminalEvents:
    """The target, crash and escape events of ``scenario``; ``target`` gives the target's motion."""
    length_m = scenario.units.length_m
    x, y, z = hy.make_vars("x", "y", "z")
    negative = hy.event_direction.negative
    events, outcomes = [], []
    level_m = model = None

    if isinstance(scenario.event, SphereEvent):
        tx, ty, tz = target.position_expression(hy.time)
        radius = scenario.event.radius_m / length_m
        distance_squared = _radius_squared(x - tx, y - ty, z - tz)
        events.append(hy.t_event(distance_squared - radius * radius, direction=negative))
    elif isinstance(scenario.event, SurfaceEvent):
        from spacegc_envs.bodies import load_shipped_model

        model = load_shipped_model(scenario.event.body)
        if scenario.event.altitude_m is None:
            level_m = float(model.altitude(scenario.target_position_m))
        else:
            level_m = float(scenario.event.altitude_m)
        altitude_m = model.altitude_expression(length_m * x, length_m * y, length_m * z)
        events.append(hy.t_event((altitude_m - level_m) / length_m, direction=negative))
    outcomes.append("target_event")

    if scenario.crash_radius_m is not None:
        crash = scenario.crash_radius_m / length_m
        events.append(hy.t_event(_radius_squared(x, y, z) - crash * crash, direction=negative))
        outcomes.append("crash")
    escape = scenario.escape_radius_m / length_m
    events.append(hy.t_event(escape * escape - _radius_squared(x, y, z), direction=negative))
    outcomes.append("escape")
    return TerminalEvents(events, tuple(outcomes), level_m, model)
