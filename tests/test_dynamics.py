"""Equations of motion against independent references: scipy DOP853 with a numpy right-hand side
written from the textbook vector form, conserved quantities, the frame change, the rocket equation."""

from __future__ import annotations

import math

import heyoka as hy
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from spacegc_envs.dynamics import NonDimensionalConstants, make_integrator
from spacegc_envs.scenarios import SCENARIOS

SCENARIO_NAMES = sorted(SCENARIOS)


def numpy_rhs(constants: NonDimensionalConstants, throttle: float, direction: np.ndarray):
    """The textbook rotating-frame equations, W x v and W x (W x r) as vector cross products."""
    w = np.array([0.0, 0.0, constants.omega])

    def rhs(t, s):
        r, v = s[:3], s[3:6]
        mass = s[6] if constants.mass_flow is not None else 1.0
        a = -r / np.linalg.norm(r) ** 3 - 2 * np.cross(w, v) - np.cross(w, np.cross(w, r))
        a = a + constants.thrust_acceleration * throttle / mass * direction
        out = [*v, *a]
        if constants.mass_flow is not None:
            out.append(-constants.mass_flow * throttle)
        return out

    return rhs


def initial_state(name: str) -> np.ndarray:
    s = SCENARIOS[name]
    u = s.units
    state = [
        *(np.array(s.initial_position_m) / u.length_m),
        *(np.array(s.initial_velocity_m_s) / u.velocity_m_s),
        1.0,
    ]
    return np.array(state[: NonDimensionalConstants.of(s).dimension])


def integrate(constants, state, duration, throttle=0.0, direction=(1.0, 0.0, 0.0)):
    ta = make_integrator(constants)
    ta.state[:] = state
    ta.pars[:] = [throttle, *direction]
    outcome = ta.propagate_until(duration)[0]
    assert outcome == hy.taylor_outcome.time_limit
    return ta.state.copy()


def scipy_reference(constants, state, duration, throttle=0.0, direction=(1.0, 0.0, 0.0)):
    solution = solve_ivp(
        numpy_rhs(constants, throttle, np.array(direction)),
        (0.0, duration),
        state,
        method="DOP853",
        rtol=1e-13,
        atol=1e-15,
    )
    return solution.y[:, -1]


def episode_duration(name: str) -> float:
    s = SCENARIOS[name]
    return 10 * s.action_interval_s / s.units.time_s


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_coasting_matches_scipy_dop853(name):
    constants = NonDimensionalConstants.of(SCENARIOS[name])
    state = initial_state(name)
    duration = episode_duration(name)
    ours = integrate(constants, state, duration)
    reference = scipy_reference(constants, state, duration)
    np.testing.assert_allclose(
        ours[:6], reference[:6], rtol=0, atol=1e-10 * np.abs(state[:6]).max()
    )


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_full_thrust_step_matches_scipy_dop853(name):
    constants = NonDimensionalConstants.of(SCENARIOS[name])
    state = initial_state(name)
    direction = np.array([0.3, -0.5, 0.2])
    direction /= np.linalg.norm(direction)
    duration = SCENARIOS[name].action_interval_s / SCENARIOS[name].units.time_s
    ours = integrate(constants, state, duration, 1.0, direction)
    reference = scipy_reference(constants, state, duration, 1.0, direction)
    scale = np.abs(state).max()
    np.testing.assert_allclose(ours, reference, rtol=0, atol=1e-10 * scale)
    # The thrust made a difference that the tolerance resolves.
    coast = integrate(constants, state, duration)
    assert np.abs(ours[:6] - coast[:6]).max() > 1e4 * 1e-10 * scale


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_energy_or_jacobi_integral_conserved(name):
    constants = NonDimensionalConstants.of(SCENARIOS[name])
    state = initial_state(name)
    w = constants.omega

    def integral(s):
        r, v = s[:3], s[3:6]
        # Jacobi: |v|^2/2 - mu/|r| - |W x r|^2/2 (energy when W = 0).
        return v @ v / 2 - 1 / np.linalg.norm(r) - w * w * (r[0] ** 2 + r[1] ** 2) / 2

    ta = make_integrator(constants)
    ta.state[:] = state
    ta.pars[:] = [0.0, 1.0, 0.0, 0.0]
    grid = np.linspace(0.0, episode_duration(name), 50)
    _outcome, *_, states = ta.propagate_grid(grid)
    values = np.array([integral(s) for s in states])
    assert np.abs(values - values[0]).max() < 1e-13 * abs(values[0]) + 1e-15
    # And it is not trivially constant: the kinetic term changes along the arc.
    speeds = np.linalg.norm(states[:, 3:6], axis=1)
    assert speeds.max() - speeds.min() > 1e-6 * speeds.max()


def rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("name", ["gtoc11", "psyche", "67p"])
def test_rotating_frame_run_equals_inertial_run_after_frame_change(name):
    """Thrust fixed in the rotating frame turns with it in the inertial frame: both runs agree."""
    rotating = NonDimensionalConstants.of(SCENARIOS[name])
    inertial = NonDimensionalConstants(0.0, rotating.thrust_acceleration, rotating.mass_flow)
    w = rotating.omega
    state = initial_state(name)
    direction = np.array([0.6, 0.0, 0.8])
    duration = episode_duration(name)
    end_rotating = integrate(rotating, state, duration, 0.5, direction)

    # The inertial run: direction R(w t) u, written with heyoka's time expression.
    t = hy.time
    turning = (
        hy.cos(w * t) * direction[0] - hy.sin(w * t) * direction[1],
        hy.sin(w * t) * direction[0] + hy.cos(w * t) * direction[1],
        hy.expression(direction[2]),
    )
    ta = make_integrator(inertial, throttle=hy.expression(0.5), direction=turning)
    r0, v0 = state[:3], state[3:6]
    ta.state[:3] = r0
    ta.state[3:6] = v0 + np.cross([0.0, 0.0, w], r0)
    if rotating.mass_flow is not None:
        ta.state[6] = state[6]
    ta.propagate_until(duration)
    r_in, v_in = ta.state[:3], ta.state[3:6]
    back = rotation(-w * duration)
    r_rot = back @ r_in
    v_rot = back @ v_in - np.cross([0.0, 0.0, w], r_rot)
    scale = np.abs(state[:6]).max()
    np.testing.assert_allclose(r_rot, end_rotating[:3], rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(v_rot, end_rotating[3:6], rtol=0, atol=1e-11 * scale)


@pytest.mark.parametrize("name", ["earth_mars", "psyche", "67p"])
def test_mass_flow_follows_the_rocket_equation(name):
    """Far from the body (gravity 1e-12 in these units), the velocity gained is c log(m0 / m)."""
    scenario = SCENARIOS[name]
    constants = NonDimensionalConstants.of(scenario)
    far = 1e6
    state = np.array([far, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    inertial = NonDimensionalConstants(0.0, constants.thrust_acceleration, constants.mass_flow)
    duration = 10 * scenario.action_interval_s / scenario.units.time_s
    end = integrate(inertial, state, duration, 1.0, (0.0, 1.0, 0.0))
    assert end[6] == pytest.approx(1.0 - constants.mass_flow * duration, rel=1e-14)
    exhaust = constants.thrust_acceleration / constants.mass_flow
    assert end[4] == pytest.approx(exhaust * math.log(1.0 / end[6]), rel=1e-9)
