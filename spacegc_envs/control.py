"""The one mapping from an action (or a network output) in [-1, 1] to the engine's control.

=================  ===================  =========================================
objective          action / output      control
=================  ===================  =========================================
time-optimal       (a1, a2, a3)         full thrust along u = a / abs(a)
mass-optimal       (a0, a1, a2, a3)     throttle (a0 + 1) / 2, direction as above
=================  ===================  =========================================

A direction part of norm below :data:`ZERO_DIRECTION_NORM` means no thrust (a coast). The numeric
form serves the zero-order-hold and impulsive modes; the expression form serves the integrated
mode, where the network's tanh output keeps every component inside (-1, 1).
"""

from __future__ import annotations

import math

# Actions may exceed the Box by this much (float32 round-off); beyond it they are refused.
ACTION_BOUND_TOLERANCE = 1e-6
ZERO_DIRECTION_NORM = 1e-9


def checked_action_values(action) -> list[float]:
    """The action's components as floats; ``ValueError`` for one outside [-1, 1] (beyond
    round-off) or not finite."""
    values = action.tolist() if hasattr(action, "tolist") else list(action)
    for v in values:
        # False for NaN as well as for out-of-range values.
        if not (-1.0 - ACTION_BOUND_TOLERANCE <= v <= 1.0 + ACTION_BOUND_TOLERANCE):
            raise ValueError(f"action {values} has a component outside [-1, 1] or not finite")
    return values


def is_coast(values: list[float], fuel_optimal: bool) -> bool:
    """Whether checked action ``values`` have a zero direction (no thrust)."""
    dx, dy, dz = values[1:4] if fuel_optimal else values[0:3]
    return math.sqrt(dx * dx + dy * dy + dz * dz) < ZERO_DIRECTION_NORM


def action_to_control(action, fuel_optimal: bool) -> tuple[float, tuple[float, float, float]]:
    """``(throttle, unit direction)`` of an action (a sequence of floats).

    Raises ``ValueError`` for a component outside [-1, 1] (beyond round-off) or not finite.
    """
    values = checked_action_values(action)
    if fuel_optimal:
        throttle = min(max(0.5 * (values[0] + 1.0), 0.0), 1.0)
        dx, dy, dz = values[1:]
    else:
        throttle = 1.0
        dx, dy, dz = values
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if norm < ZERO_DIRECTION_NORM:
        return 0.0, (1.0, 0.0, 0.0)
    return throttle, (dx / norm, dy / norm, dz / norm)


def control_expressions(outputs, fuel_optimal: bool):
    """``(throttle, (ux, uy, uz))`` heyoka expressions of output expressions in (-1, 1)."""
    import heyoka as hy

    if fuel_optimal:
        throttle = 0.5 * (outputs[0] + 1.0)
        direction = outputs[1:4]
    else:
        throttle = hy.expression(1.0)
        direction = outputs[0:3]
    inverse_norm = hy.sum([d * d for d in direction]) ** -0.5
    return throttle, tuple(d * inverse_norm for d in direction)
