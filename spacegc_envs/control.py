"""The one mapping from an action (or a network output) in [-1, 1] to the engine's control.

=================  ===================  =========================================
objective          action / output      commanded throttle tau, direction part d
=================  ===================  =========================================
time-optimal       (a1, a2, a3)         tau = 1, d = (a1, a2, a3)
mass-optimal       (a0, a1, a2, a3)     tau = (a0 + 1) / 2, d = (a1, a2, a3)
=================  ===================  =========================================

**The coast rule**, the same in every control mode (zero-order hold, integrated, impulsive).
With q = abs(d)^2 and eps = :data:`DIRECTION_FADE_NORM`, the engine runs at the fraction
phi = q^2 / (q^2 + eps^4) of the commanded throttle, along n = d / (q^2 + eps^4)^(1/4)::

    thrust = T_max tau phi n,        mass flow = T_max tau phi / c,        abs(n) = phi^(1/4) <= 1

So a direction part of norm well above eps is the unit direction d / abs(d) at full commanded
throttle (at abs(d) = 1 the thrust is 1 - 7.8e-6 of it, at 0.5 1 - 1.25e-4), and below eps the
thrust fades to zero as (abs(d) / eps)^5: a zero direction is a coast. Both are analytic functions
of d everywhere, so with the network inside the equations of motion the right-hand side stays
smooth where the network's direction output passes through zero; a plain normalisation d / abs(d)
is singular there, and heyoka's steps collapse (measured: 15-20x the step cost for a 1e-7 action,
and integrations that never finish). The thrust never exceeds what the mass flow pays for
(abs(n) <= 1: below eps a little propellant is wasted, never gained).

eps = 0.05 was chosen by measurement (benchmarks/near_zero_direction.py): with it a 1e-7 action
costs what any other action costs in integrated mode on all four environments; 0.02 still cost
1.7-2x and 0.01 3.5x on 67P; the quartic form keeps the change to ordinary actions 40-500x smaller
(at abs(d) = 0.3 to 1) than the quadratic q / (q + eps^2) at the same eps, and sixth or eighth
powers cost 1.7x again at 1e-7 (their poles lie closer to the real axis).
"""

from __future__ import annotations

import math

import numpy as np

# Actions may exceed the Box by this much (float32 round-off); beyond it they are refused.
ACTION_BOUND_TOLERANCE = 1e-6
# eps of the coast rule (module doc): the direction norm below which the thrust fades out.
DIRECTION_FADE_NORM = 0.05
_EPS4 = DIRECTION_FADE_NORM**4


def checked_action_values(action) -> list[float]:
    """The action's components as floats; ``ValueError`` for one outside [-1, 1] (beyond
    round-off) or not finite."""
    values = action.tolist() if hasattr(action, "tolist") else list(action)
    for v in values:
        # False for NaN as well as for out-of-range values.
        if not (-1.0 - ACTION_BOUND_TOLERANCE <= v <= 1.0 + ACTION_BOUND_TOLERANCE):
            raise ValueError(f"action {values} has a component outside [-1, 1] or not finite")
    return values


def thrust_of_direction(
    dx: float, dy: float, dz: float
) -> tuple[float, tuple[float, float, float]]:
    """``(phi, n)`` of the coast rule (module doc) for a direction part ``d``."""
    q = dx * dx + dy * dy + dz * dz
    q2 = q * q
    s = q2 + _EPS4
    # s^(-1/4) through square roots, which are correctly rounded in C and in numpy alike, so that
    # the vectorised form below gives these numbers bit for bit (numpy's pow does not always).
    inverse_norm = 1.0 / math.sqrt(math.sqrt(s))
    return q2 / s, (dx * inverse_norm, dy * inverse_norm, dz * inverse_norm)


def checked_actions(actions) -> np.ndarray:
    """Actions of many lanes ``(n, action_dim)`` as float64; ``ValueError`` naming the first lane
    with a component outside [-1, 1] (beyond round-off) or not finite."""
    actions = np.asarray(actions, dtype=np.float64)
    bound = 1.0 + ACTION_BOUND_TOLERANCE
    # False for NaN as well as for out-of-range values.
    valid = ((actions >= -bound) & (actions <= bound)).all(axis=1)
    if not valid.all():
        lane = int(np.flatnonzero(~valid)[0])
        raise ValueError(
            f"action {actions[lane].tolist()} of lane {lane} has a component outside [-1, 1] "
            "or not finite"
        )
    return actions


def actions_to_controls(actions: np.ndarray, fuel_optimal: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`action_to_control` of many lanes at once, bit for bit: ``(throttle tau phi (n,),
    direction n (3, n))`` of checked actions ``(n, action_dim)``."""
    if fuel_optimal:
        throttle = np.clip(0.5 * (actions[:, 0] + 1.0), 0.0, 1.0)
        dx, dy, dz = actions[:, 1], actions[:, 2], actions[:, 3]
    else:
        throttle = np.ones(actions.shape[0])
        dx, dy, dz = actions[:, 0], actions[:, 1], actions[:, 2]
    q = dx * dx + dy * dy + dz * dz
    q2 = q * q
    s = q2 + _EPS4
    inverse_norm = 1.0 / np.sqrt(np.sqrt(s))
    return throttle * (q2 / s), np.stack([dx * inverse_norm, dy * inverse_norm, dz * inverse_norm])


def action_to_control(action, fuel_optimal: bool) -> tuple[float, tuple[float, float, float]]:
    """``(throttle tau phi, direction n)`` of an action (a sequence of floats), by the coast rule.

    Raises ``ValueError`` for a component outside [-1, 1] (beyond round-off) or not finite.
    """
    values = checked_action_values(action)
    if fuel_optimal:
        throttle = min(max(0.5 * (values[0] + 1.0), 0.0), 1.0)
        dx, dy, dz = values[1:]
    else:
        throttle = 1.0
        dx, dy, dz = values
    fraction, direction = thrust_of_direction(dx, dy, dz)
    return throttle * fraction, direction


def control_expressions(outputs, fuel_optimal: bool):
    """``(throttle tau phi, (nx, ny, nz))`` heyoka expressions of output expressions in (-1, 1),
    by the coast rule."""
    import heyoka as hy

    if fuel_optimal:
        throttle = 0.5 * (outputs[0] + 1.0)
        direction = outputs[1:4]
    else:
        throttle = hy.expression(1.0)
        direction = outputs[0:3]
    q = hy.sum([d * d for d in direction])
    q2 = q * q
    s = q2 + _EPS4
    inverse_norm = s**-0.25
    return throttle * (q2 / s), tuple(d * inverse_norm for d in direction)
