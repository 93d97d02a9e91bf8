"""Equations of motion of a thrusting spacecraft about a point mass, as heyoka systems.

State ``[x, y, z, vx, vy, vz]`` and, for a finite specific impulse, ``m``; all non-dimensional in
the scenario's :class:`~spacegc_envs.scenarios.Units` (mu = 1, mass unit m0). The control enters as
heyoka expressions (a throttle in [0, 1] and a unit direction), so that the same system serves
zero-order hold (runtime parameters, :func:`zoh_control`) and any other control law.

Rotating frame, W = omega z (the standard accelerations; the paper prints a sign slip: docs/deviations.md)::

    r' = v
    v' = -r / |r|^3 - 2 W x v - W x (W x r) + (c_T / m) alpha u
    m' = -c_m alpha

With an infinite specific impulse (GTOC11) there is no mass equation and the acceleration is the
constant c_T alpha u (m = 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import heyoka as hy
import numpy as np

from spacegc_envs.scenarios import Scenario

STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "m")

# Integrators built in this process: lets tests assert that weight updates do not recompile.
_builds = 0


def integrator_build_count() -> int:
    """How many integrators :func:`make_integrator` has built (compiled) in this process."""
    return _builds


@dataclass(frozen=True)
class NonDimensionalConstants:
    """The constants of the equations of motion in non-dimensional units."""

    omega: float  # frame rotation rate (0: inertial)
    thrust_acceleration: float  # c_T = T_max / (m0 * acceleration unit)
    mass_flow: float | None  # c_m = T_max / (Isp g0) * time unit / m0; None: no mass equation

    @classmethod
    def of(cls, scenario: Scenario) -> NonDimensionalConstants:
        units = scenario.units
        mass_flow = None
        if scenario.has_mass:
            mass_flow = (
                scenario.thrust_newton
                / scenario.exhaust_velocity_m_s
                * units.time_s
                / units.mass_kg
            )
        return cls(
            omega=scenario.rotation_rate_rad_s * units.time_s,
            thrust_acceleration=scenario.thrust_newton / (units.mass_kg * units.acceleration_m_s2),
            mass_flow=mass_flow,
        )

    @property
    def dimension(self) -> int:
        return 6 if self.mass_flow is None else 7


def state_variables(dimension: int) -> list[hy.expression]:
    return list(hy.make_vars(*STATE_NAMES[:dimension]))


def zoh_control() -> tuple[hy.expression, tuple[hy.expression, hy.expression, hy.expression]]:
    """Throttle and direction as runtime parameters 0..3, set once per step (zero-order hold)."""
    return hy.par[0], (hy.par[1], hy.par[2], hy.par[3])


ZOH_PARAMETER_COUNT = 4


def equations_of_motion(
    constants: NonDimensionalConstants,
    throttle: hy.expression,
    direction: tuple[hy.expression, hy.expression, hy.expression],
) -> list[tuple[hy.expression, hy.expression]]:
    """The heyoka system ``[(variable, right-hand side), ...]`` for these constants and control."""
    variables = state_variables(constants.dimension)
    x, y, z, vx, vy, vz = variables[:6]
    inverse_r3 = hy.sum([x * x, y * y, z * z]) ** -1.5
    if constants.mass_flow is None:
        thrust_scale = constants.thrust_acceleration * throttle
    else:
        thrust_scale = constants.thrust_acceleration * throttle / variables[6]
    ux, uy, uz = direction
    ax = -x * inverse_r3 + thrust_scale * ux
    ay = -y * inverse_r3 + thrust_scale * uy
    az = -z * inverse_r3 + thrust_scale * uz
    w = constants.omega
    if w != 0.0:
        # -2 W x v - W x (W x r) for W = w z.
        ax = ax + 2.0 * w * vy + w * w * x
        ay = ay - 2.0 * w * vx + w * w * y
    system = [(x, vx), (y, vy), (z, vz), (vx, ax), (vy, ay), (vz, az)]
    if constants.mass_flow is not None:
        system.append((variables[6], -constants.mass_flow * throttle))
    return system


def make_integrator(
    constants: NonDimensionalConstants,
    *,
    throttle: hy.expression | None = None,
    direction: tuple[hy.expression, hy.expression, hy.expression] | None = None,
    terminal_events: list | None = None,
    tolerance: float | None = None,
    compact_mode: bool = False,
    batch_size: int | None = None,
):
    """A Taylor-adaptive integrator of the equations of motion, ZOH-controlled by default.

    ``terminal_events`` are ``(expression, direction)`` pairs (an expression that crosses zero,
    a ``heyoka.event_direction``). With ``batch_size`` the integrator is a
    ``taylor_adaptive_batch`` of that many independent lanes (heyoka's SIMD batch mode; each lane
    has its own state, time, parameters and events), else a scalar ``taylor_adaptive``.

    The initial state is a placeholder on a unit circular orbit; environments set time and state at
    each reset and reuse the integrator (it is compiled once).
    """
    global _builds
    if throttle is None or direction is None:
        throttle, direction = zoh_control()
    system = equations_of_motion(constants, throttle, direction)
    placeholder = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0][: constants.dimension]
    kwargs = {}
    if tolerance is not None:
        if not (0 < tolerance < 1) or not math.isfinite(tolerance):
            raise ValueError(f"tolerance must be in (0, 1), got {tolerance!r}")
        kwargs["tol"] = tolerance
    events = terminal_events or []
    _builds += 1
    if batch_size is None:
        return hy.taylor_adaptive(
            system,
            placeholder,
            t_events=[hy.t_event(e, direction=d) for e, d in events],
            compact_mode=compact_mode,
            **kwargs,
        )
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
    return hy.taylor_adaptive_batch(
        system,
        np.repeat(np.array(placeholder)[:, None], batch_size, axis=1),
        t_events=[hy.t_event_batch(e, direction=d) for e, d in events],
        compact_mode=compact_mode,
        **kwargs,
    )
