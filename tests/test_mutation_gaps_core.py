"""Tests for faults that the mutation run of the physics core (docs/mutation.md) showed the other
tests miss: the equations of motion, the integrator's set-up and checks, the event expressions
and stages, the control modes' parameters, the uncertainty wrappers, and astro's frame changes,
integrals and input checks.

The heyoka expressions are built here and evaluated with ``heyoka.cfunc`` against numpy forms
written from the module docs (the textbook vector form of the rotating-frame equations, the coast
rule, the event definitions), so that each test also sees code that normally runs only while an
integrator is compiled (and cached). Expected values are computed here, not read from the code.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import gymnasium as gym
import heyoka as hy
import numpy as np
import pytest

from spacegc_envs import dynamics
from spacegc_envs.astro import (
    inertial_to_rotating,
    jacobi_integral,
    orbital_energy,
    propagate_kepler,
    propagate_kepler_many,
    rotating_to_inertial,
    solve_lambert,
)
from spacegc_envs.bodies import load_shipped_model
from spacegc_envs.dynamics import (
    NonDimensionalConstants,
    equations_of_motion,
    integrator_build_count,
    make_integrator,
    state_variables,
    zoh_control,
)
from spacegc_envs.envs.control_modes import (
    ControlMode,
    Impulsive,
    IntegratedPolicy,
    ZeroOrderHold,
    make_control_mode,
)
from spacegc_envs.envs.events import (
    EXIT_SPHERE_MARGIN,
    STAGE_SWITCH_PREFIX,
    TARGET_EVENT,
    TerminalEvents,
    bounding_radius_m,
    build_terminal_events,
)
from spacegc_envs.gcnet import GCNet
from spacegc_envs.scenarios import SCENARIOS
from spacegc_envs.targets import scenario_target
from spacegc_envs.wrappers import (
    InitialConditionError,
    MissedThrust,
    OrbitDeterminationError,
    ThrustExecutionError,
    sample_thrust_error,
)
from spacegc_envs.wrappers._common import (
    RedrawClock,
    check_non_negative,
    check_period,
    check_probability,
    clear_actuator_faults,
    episode_generator,
    scenario_of,
    set_actuator_fault,
)

EPS = 0.05  # the coast rule's eps (spacegc_envs.control module doc)
NAMES = ("x", "y", "z", "vx", "vy", "vz", "m")
RNG_SEED = 20240616


def textbook_rhs(omega, c_t, c_m, state, throttle, direction):
    """The module doc's equations, W x v and W x (W x r) as numpy cross products."""
    r, v = state[:3], state[3:6]
    mass = state[6] if c_m is not None else 1.0
    w = np.array([0.0, 0.0, omega])
    a = (
        -r / np.linalg.norm(r) ** 3
        - 2.0 * np.cross(w, v)
        - np.cross(w, np.cross(w, r))
        + c_t / mass * throttle * np.asarray(direction)
    )
    out = [*v, *a]
    if c_m is not None:
        out.append(-c_m * throttle)
    return np.array(out)


# -- dynamics.NonDimensionalConstants ----------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_non_dimensional_constants_from_the_scenario_fields(name):
    s = SCENARIOS[name]
    length = s.length_unit_m
    time = math.sqrt(length**3 / s.mu_m3_s2)
    acceleration = length / time**2
    c = NonDimensionalConstants.of(s)
    assert c.omega == pytest.approx(s.rotation_rate_rad_s * time, rel=1e-14)
    assert c.thrust_acceleration == pytest.approx(
        s.thrust_newton / (s.mass_kg * acceleration), rel=1e-14
    )
    if math.isinf(s.isp_s):
        assert c.mass_flow is None
        assert c.dimension == 6
    else:
        # m' = -T / (Isp g0), in mass units per time unit.
        want = s.thrust_newton / (s.isp_s * s.g0_m_s2) * time / s.mass_kg
        assert c.mass_flow == pytest.approx(want, rel=1e-14)
        assert c.dimension == 7


# -- dynamics.state_variables, zoh_control, equations_of_motion --------------------------------


@pytest.mark.parametrize("dimension", [6, 7])
def test_state_variables_are_named_in_state_order(dimension):
    assert [str(v) for v in state_variables(dimension)] == list(NAMES[:dimension])


def test_zoh_control_is_runtime_parameters_0_to_3():
    throttle, direction = zoh_control()
    assert throttle == hy.par[0]
    assert direction == (hy.par[1], hy.par[2], hy.par[3])
    assert dynamics.ZOH_PARAMETER_COUNT == 4


@pytest.mark.parametrize("omega", [0.0, 0.37, 1.0])
@pytest.mark.parametrize("mass_flow", [None, 0.013])
def test_equations_of_motion_equal_the_textbook_vector_form(omega, mass_flow):
    constants = NonDimensionalConstants(omega, 0.021, mass_flow)
    dimension = constants.dimension
    throttle, direction = hy.par[0], (hy.par[1], hy.par[2], hy.par[3])
    system = equations_of_motion(constants, throttle, direction)
    assert [str(lhs) for lhs, _ in system] == list(NAMES[:dimension])
    variables = state_variables(dimension)
    rhs = hy.cfunc([f for _, f in system], variables)

    rng = np.random.default_rng(RNG_SEED)
    for _ in range(6):
        state = np.concatenate([rng.uniform(-2.0, 2.0, 6), rng.uniform(0.3, 1.0, 1)])[:dimension]
        pars = np.concatenate([rng.uniform(0.1, 1.0, 1), rng.uniform(-1.0, 1.0, 3)])
        got = rhs(state, pars=pars)
        want = textbook_rhs(omega, 0.021, mass_flow, state, pars[0], pars[1:])
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


# -- dynamics.make_integrator -------------------------------------------------------------------


def placeholder_is_a_unit_circular_orbit(state):
    r, v = np.asarray(state[:3]), np.asarray(state[3:6])
    assert r @ r == 1.0
    assert v @ v == 1.0
    # Circular for mu = 1 (|v| = 1 / sqrt(|r|), v perpendicular to r), in the x-y plane.
    assert r @ v == 0.0
    assert r[2] == 0.0 and v[2] == 0.0


@pytest.mark.parametrize("mass_flow", [None, 0.01])
def test_make_integrator_defaults(mass_flow):
    constants = NonDimensionalConstants(0.3, 0.02, mass_flow)
    before = integrator_build_count()
    ta = make_integrator(constants)
    assert type(ta).__name__ == "taylor_adaptive_dbl"
    assert integrator_build_count() == before + 1
    make_integrator(constants)
    assert integrator_build_count() == before + 2
    assert len(ta.state) == constants.dimension
    placeholder_is_a_unit_circular_orbit(ta.state)
    if mass_flow is not None:
        assert ta.state[6] == 1.0
    assert ta.tol == np.finfo(float).eps
    assert ta.compact_mode is False
    assert ta.with_events is False
    # Zero-order hold by default: parameters 0..3 are throttle and direction.
    assert len(ta.pars) == 4
    ta.state[:] = [1.5, 0.2, -0.1, 0.1, 0.7, 0.05, 0.8][: constants.dimension]
    ta.pars[:] = [0.6, 0.0, 0.0, 1.0]
    rhs = hy.cfunc([f for _, f in ta.sys], state_variables(constants.dimension))
    np.testing.assert_allclose(
        rhs(ta.state, pars=ta.pars),
        textbook_rhs(0.3, 0.02, mass_flow, ta.state, 0.6, [0.0, 0.0, 1.0]),
        rtol=1e-13,
    )


def test_make_integrator_with_a_tolerance_events_and_compact_mode():
    constants = NonDimensionalConstants(0.0, 0.02, None)
    x = hy.make_vars("x")
    events = [(x - 2.0, hy.event_direction.negative), (x + 3.0, hy.event_direction.positive)]
    ta = make_integrator(
        constants,
        throttle=hy.expression(0.0),
        direction=(hy.expression(1.0), hy.expression(0.0), hy.expression(0.0)),
        terminal_events=events,
        tolerance=1e-10,
        compact_mode=True,
    )
    assert ta.tol == 1e-10
    assert ta.compact_mode is True
    assert [(e.expression, e.direction) for e in ta.t_events] == events
    # A control given as expressions needs no parameters.
    assert len(ta.pars) == 0


@pytest.mark.parametrize("tolerance", [0.0, 1.0, -1e-10, 1.5, math.nan, math.inf])
def test_a_tolerance_outside_0_1_is_refused(tolerance):
    constants = NonDimensionalConstants(0.0, 0.02, None)
    with pytest.raises(ValueError) as excinfo:
        make_integrator(constants, tolerance=tolerance)
    assert str(excinfo.value) == f"tolerance must be in (0, 1), got {tolerance!r}"


@pytest.mark.parametrize("batch_size", [1, 3])
def test_batch_integrator_lanes(batch_size):
    constants = NonDimensionalConstants(0.2, 0.02, 0.01)
    x = hy.make_vars("x")
    ta = make_integrator(
        constants,
        batch_size=batch_size,
        tolerance=1e-11,
        terminal_events=[(x - 2.0, hy.event_direction.negative)],
    )
    assert type(ta).__name__ == "taylor_adaptive_batch_dbl"
    assert ta.batch_size == batch_size
    assert ta.state.shape == (7, batch_size)
    assert ta.pars.shape == (4, batch_size)
    assert ta.tol == 1e-11
    assert ta.compact_mode is False
    assert len(ta.t_events) == 1
    assert ta.t_events[0].direction == hy.event_direction.negative
    for lane in range(batch_size):
        placeholder_is_a_unit_circular_orbit(ta.state[:, lane])
        assert ta.state[6, lane] == 1.0


@pytest.mark.parametrize("batch_size", [0, -2, 2.0])
def test_a_bad_batch_size_is_refused(batch_size):
    constants = NonDimensionalConstants(0.0, 0.02, None)
    with pytest.raises(ValueError) as excinfo:
        make_integrator(constants, batch_size=batch_size)
    assert str(excinfo.value) == f"batch_size must be a positive int, got {batch_size!r}"


# -- envs.events ----------------------------------------------------------------------------------


NEGATIVE, POSITIVE = hy.event_direction.negative, hy.event_direction.positive


class SphereModel:
    """A surface model of a sphere of radius R: altitude = abs(p) - R (a distance, slope 1), or
    a constant. Records the points of its first query."""

    def __init__(self, radius_m: float, never_below_m: float | None = None) -> None:
        self.mean_radius_m = radius_m
        self.never_below_m = never_below_m
        self.first_query = None

    def altitude(self, points):
        points = np.asarray(points, dtype=float)
        if self.first_query is None:
            self.first_query = points.copy()
        if self.never_below_m is not None:
            return np.full(len(points), self.never_below_m)
        return np.linalg.norm(points, axis=1) - self.mean_radius_m


def assert_fibonacci_lattice(directions: np.ndarray) -> None:
    """The Fibonacci lattice on the unit sphere: z_k = 1 - (2k + 1) / n, and successive azimuths
    a golden angle 2 pi / phi apart (the lattice up to a rotation about z)."""
    n = len(directions)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, rtol=1e-14)
    z = 1.0 - (2.0 * np.arange(n) + 1.0) / n
    np.testing.assert_allclose(directions[:, 2], z, rtol=0, atol=1e-14)
    golden = (1.0 + math.sqrt(5.0)) / 2.0
    azimuth = np.arctan2(directions[:, 1], directions[:, 0])
    step = np.diff(azimuth) - 2.0 * math.pi / golden
    wrapped = np.angle(np.exp(1j * step))
    np.testing.assert_allclose(wrapped, 0.0, rtol=0, atol=1e-9)


@pytest.mark.parametrize("level_m", [0.0, 30.0])
def test_bounding_radius_of_a_sphere(level_m):
    radius = 200.0
    model = SphereModel(radius)
    got = bounding_radius_m(model, level_m)
    # The level set is the sphere abs(p) = R + level; the tracing stops within 1e-3 R outside it,
    # and the margin is 0.05 R.
    crossing = got - 0.05 * radius
    assert radius + level_m <= crossing <= radius + level_m + 1e-3 * radius
    # The rays start at 3 R + level, along the Fibonacci lattice of 4000 directions.
    first = model.first_query
    assert first.shape == (4000, 3)
    np.testing.assert_allclose(np.linalg.norm(first, axis=1), 3.0 * radius + level_m, rtol=1e-14)
    assert_fibonacci_lattice(first / (3.0 * radius + level_m))
    # And a different margin and number of rays are used as given.
    model = SphereModel(radius)
    got = bounding_radius_m(model, level_m, n_directions=10, margin=0.5)
    assert radius + level_m <= got - 0.5 * radius <= radius + level_m + 1e-3 * radius
    assert model.first_query.shape == (10, 3)


def test_bounding_radius_uses_the_outermost_crossing():
    # An ellipsoid-like distance: the level set is farthest along z (2 R there).
    class Stretched(SphereModel):
        def altitude(self, points):
            points = np.asarray(points, dtype=float)
            scaled = points * np.array([1.0, 1.0, 0.5])
            return np.linalg.norm(scaled, axis=1) - self.mean_radius_m

    radius = 100.0
    got = bounding_radius_m(Stretched(radius), 0.0) - 0.05 * radius
    # The lattice's pole ray is at z = 1 - 1 / 4000; its crossing is within 0.1 % of 2 R.
    assert 2.0 * radius * 0.999 <= got <= 2.0 * radius + 1e-3 * radius


def test_bounding_radius_refuses_a_level_set_it_cannot_reach():
    model = SphereModel(100.0, never_below_m=50.0)
    with pytest.raises(ValueError) as excinfo:
        bounding_radius_m(model, 0.0, n_directions=8)
    assert str(excinfo.value) == (
        "sphere tracing of the surface model's level set did not converge"
    )


def event_values(expressions, positions, time=0.0):
    """The expressions (of x, y, z and the time) at positions (n, 3)."""
    x, y, z = hy.make_vars("x", "y", "z")
    f = hy.cfunc(list(expressions), [x, y, z])
    return np.array([f(p, time=time) for p in positions])


@pytest.mark.parametrize("name", ["gtoc11", "earth_mars"])
def test_sphere_scenario_events_are_the_documented_distances(name):
    s = SCENARIOS[name]
    length = s.length_unit_m
    target = scenario_target(s)
    events = build_terminal_events(s, target)
    assert len(events.stages) == 1
    stage = events.stages[0]
    assert stage.outcomes == ("target_event", "crash", "escape")
    assert stage.compact_mode is False
    assert [d for _, d in stage.events] == [NEGATIVE] * 3
    assert events.surface_level_m is None and events.surface_model is None
    assert events.bounding_radius is None
    assert events.episode_outcomes == ("target_event", "crash", "escape")
    assert events.stage_of(np.zeros(3)) == 0

    rng = np.random.default_rng(RNG_SEED)
    positions = rng.uniform(-2.0, 2.0, (5, 3))
    for t in (0.0, 3.7):
        values = event_values([e for e, _ in stage.events], positions, t)
        if s.target_motion == "fixed":
            r_target = np.array(s.target_position_m) / length
        else:
            r_target = target.state_at(t)[0]
        soi = s.event.radius_m / length
        crash = s.crash_radius_m / length
        escape = s.escape_radius_m / length
        r2 = np.sum(positions**2, axis=1)
        want = np.stack(
            [
                np.sum((positions - r_target) ** 2, axis=1) - soi**2,
                r2 - crash**2,
                escape**2 - r2,
            ],
            axis=1,
        )
        np.testing.assert_allclose(values, want, rtol=1e-13, atol=1e-15)


def test_no_crash_event_without_a_crash_radius():
    s = dataclasses.replace(SCENARIOS["gtoc11"], crash_radius_m=None)
    stage = build_terminal_events(s, scenario_target(s)).stages[0]
    assert stage.outcomes == ("target_event", "escape")
    assert len(stage.events) == 2


def test_an_unknown_event_kind_is_refused():
    s = SCENARIOS["gtoc11"]
    fake = SimpleNamespace(
        units=s.units, escape_radius_m=s.escape_radius_m, crash_radius_m=None, event="comet"
    )
    with pytest.raises(TypeError) as excinfo:
        build_terminal_events(fake, None)
    assert str(excinfo.value) == "unsupported event 'comet'"


def test_psyche_stages_hand_over_on_the_bounding_sphere():
    s = SCENARIOS["psyche"]
    length = s.length_unit_m
    events = build_terminal_events(s, scenario_target(s))
    model = load_shipped_model("psyche")
    level = 1000.0  # the scenario's event altitude
    assert events.surface_level_m == level
    assert events.surface_model.body_name == model.body_name
    assert events.surface_model.mean_radius_m == model.mean_radius_m
    bound = bounding_radius_m(model, level) / length
    assert events.bounding_radius == pytest.approx(bound, rel=1e-15)
    far, near = events.stages
    assert far.outcomes == (f"{STAGE_SWITCH_PREFIX}1", "escape")
    assert near.outcomes == (TARGET_EVENT, f"{STAGE_SWITCH_PREFIX}0")
    assert STAGE_SWITCH_PREFIX == "stage:" and TARGET_EVENT == "target_event"
    assert (far.compact_mode, near.compact_mode) == (False, True)
    assert [d for _, d in far.events] == [NEGATIVE, NEGATIVE]
    assert [d for _, d in near.events] == [NEGATIVE, POSITIVE]

    rng = np.random.default_rng(RNG_SEED)
    directions = rng.normal(size=(4, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    positions = directions * np.array([[0.5], [0.9], [1.2], [3.0]]) * bound
    r2 = np.sum(positions**2, axis=1)
    escape = s.escape_radius_m / length
    far_values = event_values([e for e, _ in far.events], positions)
    np.testing.assert_allclose(far_values[:, 0], r2 - bound**2, rtol=1e-13)
    np.testing.assert_allclose(far_values[:, 1], escape**2 - r2, rtol=1e-13)
    # The surface event: (altitude(L r) - level) / L, with the model's numpy altitude.
    # The near stage's exit: a slightly larger sphere (a hysteresis; events.py's module doc).
    near_values = event_values([near.events[1][0]], positions)[:, 0]
    exit_radius = bound * (1.0 + EXIT_SPHERE_MARGIN)
    assert EXIT_SPHERE_MARGIN == 1e-4
    np.testing.assert_allclose(near_values, r2 - exit_radius**2, rtol=1e-13)
    surface = event_values([near.events[0][0]], positions)[:, 0]
    want = (model.altitude(positions * length) - level) / length
    np.testing.assert_allclose(surface, want, rtol=1e-11, atol=1e-13)

    # The start's stage: inside the bounding sphere (strictly) is the near stage.
    assert events.stage_of(0.99 * bound * directions[0]) == 1
    assert events.stage_of(1.01 * bound * directions[0]) == 0
    assert events.stage_of(np.array([bound, 0.0, 0.0])) == 0


def test_67p_level_is_the_model_altitude_of_the_target():
    s = SCENARIOS["67p"]
    assert s.event.altitude_m is None
    events = build_terminal_events(s, scenario_target(s))
    model = load_shipped_model("67p")
    assert events.surface_level_m == float(model.altitude(np.array(s.target_position_m)))


def test_stage_of_without_a_bounding_sphere_is_0():
    events = TerminalEvents([], bounding_radius=None)
    assert events.stage_of(np.array([0.0, 0.0, 0.0])) == 0
    events = TerminalEvents([], bounding_radius=3.0)
    assert events.stage_of(np.array([2.0, 1.0, math.sqrt(2.0)])) == 1  # 7 < 9
    assert events.stage_of(np.array([0.0, 0.0, 0.0])) == 1
    assert events.stage_of(np.array([3.0, 0.0, 0.0])) == 0  # on the sphere
    assert events.stage_of(np.array([2.5, 2.0, 0.0])) == 0  # 10.25 > 9


# -- envs.control_modes ---------------------------------------------------------------------------


WITH_MASS = NonDimensionalConstants(0.0, 0.02, 0.01)
NO_MASS = NonDimensionalConstants(0.1, 0.03, None)


def coast_rule(d):
    """(phi, n) of the documented coast rule: phi = q^2 / (q^2 + eps^4), n = d / (q^2 + eps^4)^(1/4)."""
    d = np.asarray(d, dtype=float)
    q = float(d @ d)
    return q**2 / (q**2 + EPS**4), d / (q**2 + EPS**4) ** 0.25


def documented_control(action, fuel_optimal):
    """(throttle, direction) of an action by spacegc_envs.control's table and coast rule."""
    a = np.asarray(action, dtype=float)
    tau, d = (min(max((a[0] + 1.0) / 2.0, 0.0), 1.0), a[1:4]) if fuel_optimal else (1.0, a[:3])
    phi, n = coast_rule(d)
    return tau * phi, n


def fake_integrator(n_pars, state):
    return SimpleNamespace(pars=np.zeros(n_pars), state=np.array(state, dtype=float))


def test_control_mode_base_state_and_actuator_faults():
    mode = ControlMode(WITH_MASS, fuel_optimal=True)
    assert mode.constants is WITH_MASS and mode.fuel_optimal is True
    assert (mode.action_dim, ControlMode(NO_MASS, False).action_dim) == (4, 3)
    assert mode.engine_on is True and mode.thrust_error == (0.0, 0.0, 0.0)
    assert mode.faulted is False
    for method, args in [("expressions", ()), ("parameter_count", ()), ("apply", ([0.0], 1.0))]:
        with pytest.raises(NotImplementedError):
            getattr(mode, method)(*args)
    for engine_on, error, faulted in [
        (True, (0.0, 0.0, 0.0), False),
        (False, (0.0, 0.0, 0.0), True),
        (True, (0.0, 0.0, 1e-3), True),
        (True, (-0.2, 0.0, 0.0), True),
        (False, (0.0, 0.1, 0.0), True),
    ]:
        mode.set_actuator_error(engine_on, error)
        assert (mode.engine_on, mode.thrust_error, mode.faulted) == (engine_on, error, faulted)


def test_bind_getstate_and_rebind():
    mode = ZeroOrderHold(WITH_MASS, fuel_optimal=True)
    first = fake_integrator(4, [1.0, 0, 0, 0, 1, 0, 1])
    mode.bind(first)
    assert mode.pars is first.pars and mode.state is first.state
    mode.set_actuator_error(False, (0.1, 0.0, 0.0))
    state = mode.__getstate__()
    assert "pars" not in state and "state" not in state
    assert state["engine_on"] is False and state["thrust_error"] == (0.1, 0.0, 0.0)
    assert state["constants"] is WITH_MASS and state["action_dim"] == 4
    first.pars[:] = [0.5, 0.0, 1.0, 0.0]
    second = fake_integrator(4, [2.0, 0, 0, 0, 0.5, 0, 0.9])
    mode.rebind(second)
    assert mode.pars is second.pars and mode.state is second.state
    np.testing.assert_array_equal(second.pars, [0.5, 0.0, 1.0, 0.0])


@pytest.mark.parametrize("fuel_optimal", [True, False])
def test_zero_order_hold_parameters(fuel_optimal):
    mode = ZeroOrderHold(WITH_MASS, fuel_optimal)
    assert mode.name == "zoh" and mode.parameter_count() == 4
    assert mode.expressions() == (hy.par[0], (hy.par[1], hy.par[2], hy.par[3]))
    ta = fake_integrator(4, [1.0, 0, 0, 0, 1, 0, 1])
    mode.bind(ta)
    action = [0.2, 0.3, -0.6, 0.1] if fuel_optimal else [0.3, -0.6, 0.1]
    throttle, n = documented_control(action, fuel_optimal)
    mode.apply(np.array(action), 1.0)
    np.testing.assert_allclose(ta.pars, [throttle, *n], rtol=1e-14)
    # A thrust-execution error is added to the direction.
    error = np.array([0.01, -0.02, 0.03])
    mode.set_actuator_error(True, tuple(error))
    mode.apply(np.array(action), 1.0)
    np.testing.assert_allclose(ta.pars, [throttle, *(n + error)], rtol=1e-14)
    # An outage, or a zero throttle, coasts (the direction parameters then multiply a zero
    # throttle: docs/mutation.md lists the mutants of their values as equivalent).
    mode.set_actuator_error(False, (0.01, -0.02, 0.03))
    mode.apply(np.array(action), 1.0)
    assert ta.pars[0] == 0.0
    if fuel_optimal:
        mode.set_actuator_error(True, (0.0, 0.0, 0.0))
        ta.pars[:] = 7.0
        mode.apply(np.array([-1.0, 0.3, -0.6, 0.1]), 1.0)
        assert ta.pars[0] == 0.0


@pytest.mark.parametrize("constants", [WITH_MASS, NO_MASS])
def test_impulsive_delta_v_and_rocket_equation(constants):
    fuel_optimal = constants.mass_flow is not None
    mode = Impulsive(constants, fuel_optimal)
    assert mode.name == "impulsive" and mode.parameter_count() == 0
    # Between impulses the spacecraft coasts (the direction multiplies a zero throttle).
    throttle, _ = mode.expressions()
    assert throttle == hy.expression(0.0)
    state = [1.0, 0.2, 0.0, 0.1, 0.9, -0.05, 0.8]
    ta = fake_integrator(0, state[: constants.dimension])
    mode.bind(ta)
    action = [0.4, 0.3, -0.6, 0.1] if fuel_optimal else [0.3, -0.6, 0.1]
    tau, n = documented_control(action, fuel_optimal)
    dt = 0.7
    mass = 0.8 if fuel_optimal else 1.0
    dv = tau * constants.thrust_acceleration * dt / mass
    error = np.array([0.01, 0.02, -0.03])
    mode.set_actuator_error(True, tuple(error))
    mode.apply(np.array(action), dt)
    want_v = np.array(state[3:6]) + dv * (n + error)
    np.testing.assert_allclose(ta.state[3:6], want_v, rtol=1e-14)
    np.testing.assert_array_equal(ta.state[:3], state[:3])
    if fuel_optimal:
        # The rocket equation with c = c_T / c_m, and the delta-v of the commanded throttle.
        c = constants.thrust_acceleration / constants.mass_flow
        assert ta.state[6] == pytest.approx(0.8 * math.exp(-dv / c), rel=1e-14)
    # An outage changes nothing.
    before = ta.state.copy()
    mode.set_actuator_error(False, (0.0, 0.0, 0.0))
    mode.apply(np.array(action), dt)
    np.testing.assert_array_equal(ta.state, before)


def test_impulsive_zero_throttle_changes_nothing():
    mode = Impulsive(WITH_MASS, True)
    ta = fake_integrator(0, [1.0, 0.2, 0.0, 0.1, 0.9, -0.05, 0.8])
    mode.bind(ta)
    before = ta.state.copy()
    mode.apply(np.array([-1.0, 0.3, -0.6, 0.1]), 0.7)
    np.testing.assert_array_equal(ta.state, before)


SMALL_NET_HIDDEN = 5


def small_network(n_inputs, n_outputs):
    return GCNet(n_inputs, n_outputs, (SMALL_NET_HIDDEN,), "tanh", "tanh")


def numpy_pre_activation(flat, n_inputs, n_outputs, state):
    """z = W2 tanh(W1 x + b1) + b2, with the flat layout of torch's parameters() order."""
    h = SMALL_NET_HIDDEN
    w1 = flat[: h * n_inputs].reshape(h, n_inputs)
    b1 = flat[h * n_inputs : h * n_inputs + h]
    rest = flat[h * n_inputs + h :]
    w2 = rest[: n_outputs * h].reshape(n_outputs, h)
    b2 = rest[n_outputs * h :]
    assert b2.size == n_outputs
    return w2 @ np.tanh(w1 @ np.asarray(state) + b1) + b2


@pytest.mark.parametrize("constants", [WITH_MASS, NO_MASS])
def test_integrated_policy_expressions_and_parameters(constants):
    fuel_optimal = constants.mass_flow is not None
    n_in, n_a = constants.dimension, 4 if fuel_optimal else 3
    net = small_network(n_in, n_a)
    weights = net.initial_parameters(seed=3) * 3.0
    mode = IntegratedPolicy(constants, fuel_optimal, net, weights)
    assert mode.name == "integrated" and mode.default_tolerance == 1e-12
    # Parameters: the held perturbation (n_a), the engine, the error (3), then the weights.
    assert mode.parameter_count() == n_a + 4 + net.n_parameters
    throttle, direction = mode.expressions()
    f = hy.cfunc([throttle, *direction], state_variables(n_in))

    rng = np.random.default_rng(RNG_SEED)
    for engine in (1.0, 0.0):
        state = np.concatenate([rng.uniform(-1.5, 1.5, 6), [0.7]])[:n_in]
        delta = rng.uniform(-0.5, 0.5, n_a)
        error = rng.uniform(-0.05, 0.05, 3)
        pars = np.concatenate([delta, [engine], error, weights])
        got = f(state, pars=pars)
        action = np.tanh(numpy_pre_activation(weights, n_in, n_a, state) + delta)
        tau, n = documented_control(action, fuel_optimal)
        np.testing.assert_allclose(got, [engine * tau, *(n + error)], rtol=1e-12, atol=1e-15)

    # bind: the weights go in after the n_a + 4 control parameters; apply holds
    # delta = atanh(a) - z(x) so that the control at x is a itself.
    state = [1.1, -0.3, 0.2, 0.05, 0.8, -0.1, 0.9][:n_in]
    ta = fake_integrator(mode.parameter_count(), state)
    mode.bind(ta)
    np.testing.assert_array_equal(ta.pars[n_a + 4 :], weights)
    np.testing.assert_array_equal(mode.network_parameters(), weights)
    z = numpy_pre_activation(weights, n_in, n_a, state)
    np.testing.assert_allclose(mode.mean_action(np.array(state)), np.tanh(z), rtol=1e-13)
    action = np.array([0.3, -0.7, 0.2, 0.5][:n_a])
    mode.set_actuator_error(True, (0.01, 0.03, -0.02))
    mode.apply(action, 1.0)
    np.testing.assert_allclose(np.tanh(ta.pars[:n_a] + z), action, rtol=1e-12)
    assert ta.pars[n_a] == 1.0
    np.testing.assert_array_equal(ta.pars[n_a + 1 : n_a + 4], [0.01, 0.03, -0.02])
    # With the pre-activation given, it is used instead of computing it.
    mode.set_actuator_error(False, (0.0, 0.0, 0.0))
    given = [0.25] * n_a
    mode.apply(action, 1.0, pre_activation=given)
    np.testing.assert_allclose(ta.pars[:n_a], np.arctanh(action) - 0.25, rtol=1e-13)
    assert ta.pars[n_a] == 0.0
    # Actions at the box's ends are pulled 1e-9 inside, so the perturbation stays finite.
    edge = np.array([1.0, -1.0, 1.0, -1.0][:n_a])
    mode.apply(edge, 1.0, pre_activation=[0.0] * n_a)
    np.testing.assert_allclose(ta.pars[:n_a], np.arctanh(edge * (1.0 - 1e-9)), rtol=1e-12)
    # New weights take effect in the parameters and in the per-step mean.
    new = weights * -0.5
    mode.set_network_parameters(new)
    np.testing.assert_array_equal(ta.pars[n_a + 4 :], new)
    z_new = numpy_pre_activation(new, n_in, n_a, state)
    np.testing.assert_allclose(mode.mean_action(np.array(state)), np.tanh(z_new), rtol=1e-13)
    out = np.empty(n_a)
    mode.pre_activation_function(1)(
        np.ascontiguousarray(ta.state), pars=np.ascontiguousarray(ta.pars), outputs=out
    )
    np.testing.assert_allclose(out, z_new, rtol=1e-13)


def test_integrated_policy_default_network_and_refusals():
    mode = IntegratedPolicy(WITH_MASS, True, None, None)
    assert mode.network == GCNet.for_rl(7, 4)
    np.testing.assert_array_equal(mode._initial_weights, GCNet.for_rl(7, 4).initial_parameters())
    with pytest.raises(ValueError) as excinfo:
        IntegratedPolicy(WITH_MASS, True, small_network(6, 4), None)
    assert str(excinfo.value) == (
        "the network maps 6 state inputs to 4 outputs; this environment needs 7 -> 4"
    )
    with pytest.raises(ValueError) as excinfo:
        IntegratedPolicy(WITH_MASS, True, small_network(7, 3), None)
    assert str(excinfo.value) == (
        "the network maps 7 state inputs to 3 outputs; this environment needs 7 -> 4"
    )
    with pytest.raises(ValueError) as excinfo:
        IntegratedPolicy(WITH_MASS, True, GCNet(9, 4, (5,), time_input=True), None)
    assert str(excinfo.value) == (
        "the network maps 8 state inputs and the clock to 4 outputs; this environment needs 7 -> 4"
    )
    linear = GCNet(7, 4, (5,), "tanh", "linear")
    with pytest.raises(ValueError) as excinfo:
        IntegratedPolicy(WITH_MASS, True, linear, None)
    assert str(excinfo.value) == (
        "integrated mode needs a network with a tanh output (the action box)"
    )
    with pytest.raises(ValueError):
        IntegratedPolicy(WITH_MASS, True, small_network(7, 4), np.zeros(3))


def test_make_control_mode():
    net = small_network(7, 4)
    weights = net.initial_parameters(seed=1)
    zoh = make_control_mode("zoh", WITH_MASS, True)
    impulsive = make_control_mode("impulsive", NO_MASS, False)
    integrated = make_control_mode("integrated", WITH_MASS, True, net, weights)
    assert type(zoh) is ZeroOrderHold and type(impulsive) is Impulsive
    assert type(integrated) is IntegratedPolicy and integrated.network is net
    np.testing.assert_array_equal(integrated._initial_weights, weights)
    assert (zoh.constants, zoh.fuel_optimal) == (WITH_MASS, True)
    assert (impulsive.constants, impulsive.fuel_optimal) == (NO_MASS, False)
    with pytest.raises(ValueError) as excinfo:
        make_control_mode("bang-bang", WITH_MASS, True)
    assert str(excinfo.value) == (
        "control_mode 'bang-bang' is unknown; use one of ('zoh', 'integrated', 'impulsive')"
    )
    for name in ("zoh", "impulsive"):
        for network, parameters in [(net, None), (None, weights)]:
            with pytest.raises(ValueError) as excinfo:
                make_control_mode(name, WITH_MASS, True, network, parameters)
            assert str(excinfo.value) == (
                "network and network_parameters apply to control_mode='integrated' only, "
                f"not {name!r}"
            )


# -- the uncertainty wrappers, on a stand-in environment -------------------------------------------


class StandIn(gym.Env):
    """A SpaceGC-like environment without dynamics: it records what the wrappers hand it (reset
    options, actuator errors) and advances its clock by ``step_s`` per step."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float64)

    def __init__(self, scenario, step_s=10.0, start_s=0.0, dtype=np.float64, times=None):
        self.scenario = scenario
        self.step_s = step_s
        self.times = times  # the clock after each step, if given
        self.start_s = start_s
        self.dtype = dtype
        self.resets = []
        self.actuator = []
        self.time_s = start_s

    def set_actuator_error(self, *, engine_on=True, thrust_error=(0.0, 0.0, 0.0)):
        self.actuator.append((engine_on, thrust_error))

    def observation(self):
        return np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.9], dtype=self.dtype)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets.append((seed, options))
        self.time_s = self.start_s
        return self.observation(), {"time_of_flight_s": self.time_s}

    def step(self, action):
        self.time_s = self.times.pop(0) if self.times else self.time_s + self.step_s
        return self.observation(), -1.0, False, False, {"time_of_flight_s": self.time_s}


EARTH_MARS = SCENARIOS["earth_mars"]
GTOC11 = SCENARIOS["gtoc11"]


def test_check_non_negative_period_and_probability():
    assert check_non_negative("q", 0) == 0.0 and type(check_non_negative("q", 2)) is float
    assert check_non_negative("q", "1.5") == 1.5
    for bad in (-1e-300, math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError) as excinfo:
            check_non_negative("q", bad)
        assert str(excinfo.value) == f"q must be a finite number >= 0, got {bad!r}"
    for bad in ("one", None, [1.0]):
        with pytest.raises(ValueError) as excinfo:
            check_non_negative("q", bad)
        assert str(excinfo.value) == f"q must be a number >= 0, got {bad!r}"

    assert check_period("p", None) == math.inf
    assert check_period("p", math.inf) == math.inf
    assert check_period("p", 1e-300) == 1e-300 and type(check_period("p", 3)) is float
    for bad in (0.0, -1.0, math.nan, "soon", [2.0]):
        with pytest.raises(ValueError) as excinfo:
            check_period("p", bad)
        assert str(excinfo.value) == f"p must be a positive number (or None), got {bad!r}"

    assert check_probability("pr", 0) == 0.0 and check_probability("pr", 1) == 1.0
    assert type(check_probability("pr", 1)) is float
    for bad in (-1e-12, 1.0 + 1e-12, math.nan, "half", None):
        with pytest.raises(ValueError) as excinfo:
            check_probability("pr", bad)
        assert str(excinfo.value) == f"pr must be a probability in [0, 1], got {bad!r}"


def test_scenario_of_a_foreign_environment_is_refused():
    class Foreign(gym.Env):
        pass

    assert scenario_of(StandIn(GTOC11)) is GTOC11
    with pytest.raises(TypeError) as excinfo:
        scenario_of(Foreign())
    assert str(excinfo.value) == "Foreign is not a SpaceGC environment (it has no scenario)"


def draws(rng, n=5):
    return rng.random(n)


def test_episode_generators_depend_on_seed_and_wrapper_class_only():
    a1 = InitialConditionError(StandIn(EARTH_MARS), 1.0, 1.0)
    a2 = InitialConditionError(StandIn(EARTH_MARS, step_s=3.0), 2.0, 5.0)
    b = OrbitDeterminationError(StandIn(EARTH_MARS), 1.0, 1.0, None)
    same = draws(episode_generator(a1, 7))
    np.testing.assert_array_equal(same, draws(episode_generator(a2, 7)))
    np.testing.assert_array_equal(same, draws(episode_generator(a1, np.int64(7))))
    assert not np.array_equal(same, draws(episode_generator(b, 7)))
    assert not np.array_equal(same, draws(episode_generator(a1, 8)))

    # Unseeded: spawned from the environment's np_random, which reset(seed) seeded, one draw
    # per generator: the same sequence of generators after the same seeded reset.
    def unseeded(wrapper, seed):
        wrapper.env.reset(seed=seed)
        return [draws(episode_generator(wrapper, None)) for _ in range(3)]

    first = unseeded(a1, 3)
    again = unseeded(a2, 3)
    for x, y in zip(first, again, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(first[0], first[1])
    assert not np.array_equal(first[0], unseeded(a1, 4)[0])
    assert not np.array_equal(first[0], unseeded(b, 3)[0])
    # One draw from np_random per generator.
    a1.env.reset(seed=3)
    reference = a1.env.np_random.bit_generator.state
    episode_generator(a1, None)
    a2.env.reset(seed=3)
    a2.env.np_random.integers(0, 2**63 - 1)
    assert a1.env.np_random.bit_generator.state == a2.env.np_random.bit_generator.state
    assert a1.env.np_random.bit_generator.state != reference


def test_redraw_clock():
    clock = RedrawClock(10.0)
    assert not clock.due(0.0)
    assert not clock.due(9.9)
    # A step starting within 1e-9 periods before a redraw time counts as at it.
    assert clock.due(10.0 - 1e-9 * 10.0)
    assert not clock.due(10.0)
    assert not clock.due(19.99)
    # A step that jumps over several redraw times redraws once; the grid stays at multiples.
    assert clock.due(35.0)
    assert not clock.due(39.0)
    assert clock.due(40.0)
    assert not clock.due(45.0)
    clock.restart()
    assert clock.due(10.0)
    never = RedrawClock(math.inf)
    assert not never.due(0.0) and not never.due(1e300)


def test_actuator_faults_of_several_wrappers_combine():
    base = StandIn(EARTH_MARS)
    outage = MissedThrust(base, 0.0, 1.0)
    execution = ThrustExecutionError(outage, 0.1, None)
    set_actuator_fault(outage, engine_on=False)
    assert base.actuator[-1] == (False, (0.0, 0.0, 0.0))
    set_actuator_fault(execution, thrust_error=np.array([0.01, -0.02, 0.03]))
    assert base.actuator[-1] == (False, (0.01, -0.02, 0.03))
    assert all(type(c) is float for c in base.actuator[-1][1])
    other = ThrustExecutionError(base, 0.1, None)
    set_actuator_fault(other, thrust_error=(0.001, 0.002, 0.0))
    engine, error = base.actuator[-1]
    assert engine is False
    np.testing.assert_allclose(error, [0.011, -0.018, 0.03], rtol=1e-15)
    set_actuator_fault(outage, engine_on=True)
    engine, error = base.actuator[-1]
    assert engine is True
    np.testing.assert_allclose(error, [0.011, -0.018, 0.03], rtol=1e-15)
    clear_actuator_faults(execution)
    assert base.actuator[-1] == (True, (0.0, 0.0, 0.0))
    # Forgotten: the next contribution is the only one.
    set_actuator_fault(other, thrust_error=(0.0, 0.0, 0.5))
    assert base.actuator[-1] == (True, (0.0, 0.0, 0.5))


def test_actuator_faults_need_a_spacegc_environment():
    class Plain(gym.Env):
        scenario = EARTH_MARS

    wrapper = gym.Wrapper(Plain())
    with pytest.raises(TypeError) as excinfo:
        set_actuator_fault(wrapper, engine_on=False)
    assert str(excinfo.value) == (
        "Plain has no set_actuator_error(); the thrust wrappers need a SpaceGC environment"
    )
    clear_actuator_faults(wrapper)  # nothing to clear, and no error


@pytest.mark.parametrize("given", [False, True])
def test_initial_condition_error_hands_the_perturbed_state_to_reset(given):
    base = StandIn(EARTH_MARS)
    env = InitialConditionError(base, 1e6, 20.0, mass_error_fraction=0.1)
    options = {"initial_position_m": [1e11, 2e10, 0.0], "initial_velocity_m_s": [1.0, 2e4, 3.0]}
    if given:
        options["initial_mass_kg"] = 800.0
        options["other"] = "kept"
    nominal_r = options["initial_position_m"] if given else EARTH_MARS.initial_position_m
    nominal_v = options["initial_velocity_m_s"] if given else EARTH_MARS.initial_velocity_m_s
    nominal_m = 800.0 if given else EARTH_MARS.mass_kg
    spread = []
    for seed in range(40):
        _, info = env.reset(seed=seed, options=options if given else None)
        seen_seed, passed = base.resets[-1]
        assert seen_seed == seed
        e = info["initial_condition_error"]
        assert info["time_of_flight_s"] == 0.0
        np.testing.assert_array_equal(passed["initial_position_m"], nominal_r + e["position_m"])
        np.testing.assert_array_equal(passed["initial_velocity_m_s"], nominal_v + e["velocity_m_s"])
        assert passed["initial_mass_kg"] == pytest.approx(nominal_m + e["mass_kg"], rel=1e-15)
        if given:
            assert passed["other"] == "kept"
        spread.append([*e["position_m"] / 1e6, *e["velocity_m_s"] / 20.0, e["mass_kg"] / nominal_m])
    spread = np.array(spread)
    # Each component uniform in [-1, 1] (scaled): inside, and reaching both halves.
    assert np.all(np.abs(spread) <= 0.1 + 0.9 * (np.arange(7) < 6))
    assert np.all(spread.max(axis=0) > 0.4 * np.where(np.arange(7) < 6, 1.0, 0.1))
    assert np.all(spread.min(axis=0) < -0.4 * np.where(np.arange(7) < 6, 1.0, 0.1))
    # The caller's options are not modified.
    if given:
        assert options["initial_mass_kg"] == 800.0 and options["initial_position_m"][0] == 1e11


def test_initial_condition_error_without_a_mass_state():
    base = StandIn(GTOC11)
    env = InitialConditionError(base, 1e6, 20.0)
    _, info = env.reset(seed=1)
    assert "initial_mass_kg" not in base.resets[-1][1]
    assert set(info["initial_condition_error"]) == {"position_m", "velocity_m_s"}
    assert env.scenario is GTOC11
    with pytest.raises(ValueError) as excinfo:
        InitialConditionError(base, 1.0, 1.0, mass_error_fraction=0.05)
    assert str(excinfo.value) == (
        "mass_error_fraction=0.05: scenario 'gtoc11' has no mass state (infinite Isp); use 0"
    )
    with pytest.raises(ValueError) as excinfo:
        InitialConditionError(StandIn(EARTH_MARS), 1.0, 1.0, mass_error_fraction=1.0)
    assert str(excinfo.value) == "mass_error_fraction must be below 1 (a positive mass), got 1.0"
    InitialConditionError(StandIn(EARTH_MARS), 1.0, 1.0, mass_error_fraction=0.999)
    InitialConditionError(base, 0.0, 0.0, mass_error_fraction=0.0)


def outage_schedule(draws_, p, duration, step, start=0.0):
    """The documented rule: an outage starting at a step beginning at t turns the engine off for
    every step starting before t + duration (times exact here)."""
    end, off = -math.inf, []
    for k, u in enumerate(draws_):
        t = start + k * step
        if u < p:
            end = max(end, t + duration)
        off.append(t < end)
    return off


@pytest.mark.parametrize("start", [0.0, 100.0])
def test_missed_thrust_follows_its_draws(start):
    base = StandIn(EARTH_MARS, step_s=10.0, start_s=start)
    p, duration = 0.3, 25.0
    env = MissedThrust(base, p, duration)
    with pytest.raises(RuntimeError) as excinfo:
        env.step(np.zeros(4))
    assert str(excinfo.value) == "step() called before reset()"
    env.reset(seed=4)
    assert base.actuator[-1] == (True, (0.0, 0.0, 0.0))
    # The wrapper's own generator for seed 4 (tested above): one draw per step.
    expected = outage_schedule(episode_generator(env, 4).random(40), p, duration, 10.0, start)
    missed, engine = [], []
    for _ in range(40):
        *_, info = env.step(np.zeros(4))
        missed.append(info["missed_thrust"])
        engine.append(base.actuator[-1][0])
    assert missed == expected
    assert engine == [not m for m in expected]
    assert any(expected) and not all(expected)


def missed_with_draws(step_s, duration, draws_, start_s=0.0, times=None):
    base = StandIn(EARTH_MARS, step_s=step_s, start_s=start_s, times=times)
    env = MissedThrust(base, 0.5, duration)
    env.reset(seed=0)
    env._rng = SimpleNamespace(random=iter(draws_).__next__)  # outage where the draw is < 0.5
    return [env.step(np.zeros(4))[-1]["missed_thrust"] for _ in draws_]


def test_missed_thrust_at_the_end_of_an_outage():
    # The clock is a float sum of steps: 8 steps of 0.1 end at 0.7999999999999999, a hair before
    # an outage of 0.8 ends; the step starting there has the engine back.
    assert sum([0.1] * 8) < 0.8
    assert missed_with_draws(0.1, 0.8, [0.1] + [0.9] * 9) == [True] * 8 + [False] * 2
    # 3 steps of 0.1 end at 0.30000000000000004, just after an outage of 0.3: engine back.
    assert sum([0.1] * 3) > 0.3
    assert missed_with_draws(0.1, 0.3, [0.1] + [0.9] * 4) == [True] * 3 + [False] * 2
    # A new outage during one extends it to its own start + duration.
    got = missed_with_draws(1.0, 2.0, [0.1, 0.1, 0.9, 0.9, 0.9])
    assert got == [True, True, True, False, False]
    # The clock starts at the reset's time (100 s): an outage from 100 s for 25 s.
    assert missed_with_draws(10.0, 25.0, [0.1] + [0.9] * 3, start_s=100.0) == [True] * 3 + [False]
    # A draw equal to p starts no outage (u < p: probability p for u uniform in [0, 1)).
    assert missed_with_draws(1.0, 2.0, [0.5, 0.9]) == [False, False]


@pytest.mark.parametrize(
    "duration, start, back",
    [
        # The slack is 1e-9 of the outage duration (at least of 1 s): a step starting 2.5e-10
        # durations before the end has the engine back, one starting 1.5e-9 s before the end
        # of a 0.8 s outage does not.
        (8.0, 8.0 - 2e-9, True),
        (8.0, 8.0 - 1e-8, False),
        (0.8, 0.8 - 0.5e-9, True),
        (0.8, 0.8 - 1.5e-9, False),
        # Exactly at the end minus the slack: back.
        (8.0, 8.0 - 1e-9 * 8.0, True),
    ],
)
def test_missed_thrust_time_slack(duration, start, back):
    got = missed_with_draws(1.0, duration, [0.1, 0.9], times=[start, start + 1.0])
    assert got == [True, not back]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_orbit_determination_error_is_added_in_observation_units(dtype):
    base = StandIn(EARTH_MARS, step_s=10.0, dtype=dtype)
    env = OrbitDeterminationError(base, 1e6, 20.0, period_s=25.0)
    with pytest.raises(RuntimeError) as excinfo:
        env.step(np.zeros(4))
    assert str(excinfo.value) == "step() called before reset()"
    length = EARTH_MARS.length_unit_m
    velocity = length / math.sqrt(length**3 / EARTH_MARS.mu_m3_s2)
    scale = np.array([length] * 3 + [velocity] * 3)
    true = base.observation()

    def check(observation, info):
        error = info["orbit_determination_error"]
        assert error.shape == (6,)
        assert np.all(np.abs(error[:3]) <= 1e6) and np.all(np.abs(error[3:]) <= 20.0)
        assert np.abs(error[:3]).max() > 1e3 and np.abs(error[3:]).max() > 0.02
        want = true.astype(np.float64)
        want[:6] += error / scale
        assert observation.dtype == dtype
        np.testing.assert_array_equal(observation, want.astype(dtype))
        np.testing.assert_array_equal(info["true_observation"], true)
        return error.copy()

    observation, info = env.reset(seed=2)
    errors = [check(observation, info)]
    for _ in range(6):
        observation, reward, terminated, truncated, info = env.step(np.zeros(4))
        assert (reward, terminated, truncated) == (-1.0, False, False)
        errors.append(check(observation, info))
    # Steps end at 10, 20, ..., 60 s: redrawn for the observations at 30 s and 50 s (the first
    # at or after 25 and 50).
    changed = [k for k in range(1, 7) if not np.array_equal(errors[k], errors[k - 1])]
    assert changed == [3, 5]
    # The reported error is a copy: changing it changes nothing (no redraw at 70 s).
    info["orbit_determination_error"][:] = 0.0
    observation, *_, info = env.step(np.zeros(4))
    np.testing.assert_array_equal(check(observation, info), errors[-1])
    # A new episode starts a new clock: the redraw times count from its start again.
    observation, info = env.reset(seed=2)
    np.testing.assert_array_equal(info["orbit_determination_error"], errors[0])
    again = [env.step(np.zeros(4))[-1]["orbit_determination_error"].copy() for _ in range(3)]
    assert np.array_equal(again[1], errors[0]) and not np.array_equal(again[2], errors[0])


def test_orbit_determination_error_once_per_episode():
    base = StandIn(EARTH_MARS, step_s=1e9)
    env = OrbitDeterminationError(base, 1.0, 1.0, period_s=None)
    _, info = env.reset(seed=0)
    first = info["orbit_determination_error"].copy()
    for _ in range(3):
        np.testing.assert_array_equal(env.step(np.zeros(4))[-1]["orbit_determination_error"], first)


@pytest.mark.parametrize("distribution", ["shell", "ball"])
def test_sample_thrust_error_magnitude_and_direction(distribution):
    # A generator whose normal and uniform draws are chosen: direction (3, 4, 12) / 13, u = 0.343.
    class Chosen:
        def normal(self, size):
            assert size == 3
            return np.array([3.0, 4.0, 12.0])

        def random(self):
            return 0.343

    e = sample_thrust_error(Chosen(), 0.1, distribution)
    magnitude = 0.1 * (0.7 if distribution == "ball" else 0.343)  # 0.343 = 0.7^3
    np.testing.assert_allclose(e, magnitude * np.array([3.0, 4.0, 12.0]) / 13.0, rtol=1e-14)
    # The default is the shell.
    if distribution == "shell":
        np.testing.assert_array_equal(sample_thrust_error(Chosen(), 0.1), e)


def test_thrust_execution_error_redraws_on_its_clock_and_reapplies_each_step():
    base = StandIn(EARTH_MARS, step_s=10.0, start_s=5.0)
    env = ThrustExecutionError(base, 0.1, period_s=25.0, distribution="ball")
    with pytest.raises(RuntimeError) as excinfo:
        env.step(np.zeros(4))
    assert str(excinfo.value) == "step() called before reset()"
    env.reset(seed=9)
    reference = episode_generator(env, 9)
    draws_ = [sample_thrust_error(reference, 0.1, "ball") for _ in range(3)]
    assert base.actuator[-1] == (True, tuple(draws_[0]))
    seen = []
    for _ in range(5):
        # Another wrapper may change the actuator meanwhile: the error is applied again.
        base.set_actuator_error(engine_on=True, thrust_error=(9.0, 9.0, 9.0))
        *_, info = env.step(np.zeros(4))
        seen.append(info["thrust_execution_error"])
        np.testing.assert_array_equal(base.actuator[-1][1], info["thrust_execution_error"])
    # Steps start at 5, 15, 25, 35, 45 s (the wrapper's clock starts at the reset's time):
    # redrawn at the step starting at 25 s (the next redraw is at or after 50 s).
    want = [draws_[0], draws_[0], draws_[1], draws_[1], draws_[1]]
    for got, expected in zip(seen, want, strict=True):
        np.testing.assert_array_equal(got, expected)


def test_thrust_execution_error_checks():
    base = StandIn(EARTH_MARS)
    with pytest.raises(ValueError) as excinfo:
        ThrustExecutionError(base, 1.0, None)
    assert str(excinfo.value) == (
        "thrust_error_fraction must be below 1 (an error smaller than the thrust), got 1.0"
    )
    with pytest.raises(ValueError) as excinfo:
        ThrustExecutionError(base, 0.1, None, distribution="cube")
    assert str(excinfo.value) == "distribution 'cube' is unknown; use one of ('shell', 'ball')"
    env = ThrustExecutionError(base, 0.999, None)
    assert env.distribution == "shell" and env.period_s == math.inf
    env.reset(seed=0)
    first = base.actuator[-1][1]
    for _ in range(3):
        env.step(np.zeros(4))
        assert base.actuator[-1][1] == first


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda e: MissedThrust(e, "often", 1.0), "probability_per_step must be a probability"),
        (lambda e: MissedThrust(e, 0.1, -1.0), "outage_duration_s must be a finite number >= 0"),
        (lambda e: InitialConditionError(e, -1.0, 1.0), "position_error_m must be a finite"),
        (lambda e: InitialConditionError(e, 1.0, -1.0), "velocity_error_m_s must be a finite"),
        (lambda e: InitialConditionError(e, 1.0, 1.0, -0.1), "mass_error_fraction must be a fi"),
        (lambda e: OrbitDeterminationError(e, -1.0, 1.0, None), "position_error_m must be a fi"),
        (lambda e: OrbitDeterminationError(e, 1.0, -1.0, None), "velocity_error_m_s must be a f"),
        (lambda e: OrbitDeterminationError(e, 1.0, 1.0, 0.0), "period_s must be a positive"),
        (lambda e: ThrustExecutionError(e, -0.1, None), "thrust_error_fraction must be a fini"),
        (lambda e: ThrustExecutionError(e, 0.1, -5.0), "period_s must be a positive"),
    ],
)
def test_each_parameter_is_named_in_its_error(make, message):
    with pytest.raises(ValueError) as excinfo:
        make(StandIn(EARTH_MARS))
    assert str(excinfo.value).startswith(message)


@pytest.mark.parametrize("kind", ["IC", "ZOH", "OD", "EX"])
def test_wrappers_pass_seed_and_options_on(kind):
    base = StandIn(EARTH_MARS)
    env = {
        "IC": lambda: InitialConditionError(base, 0.0, 0.0),
        "ZOH": lambda: MissedThrust(base, 0.1, 1.0),
        "OD": lambda: OrbitDeterminationError(base, 1.0, 1.0, None),
        "EX": lambda: ThrustExecutionError(base, 0.1, None),
    }[kind]()
    options = {"initial_position_m": [1e11, 0.0, 0.0], "initial_velocity_m_s": [0.0, 3e4, 0.0]}
    env.reset(seed=5, options=options)
    seed, passed = base.resets[-1]
    assert seed == 5
    assert list(passed["initial_position_m"]) == [1e11, 0.0, 0.0]
    assert list(passed["initial_velocity_m_s"]) == [0.0, 3e4, 0.0]
    *_, info = env.step(np.zeros(4))
    assert info["time_of_flight_s"] == 10.0


def test_orbit_determination_draws_are_the_wrappers_own():
    # The realisation for a seed is that of the wrapper's (seed, class) generator: position
    # errors first, then velocity errors, redrawn in the same order.
    env = OrbitDeterminationError(StandIn(EARTH_MARS, step_s=10.0), 1e6, 20.0, period_s=10.0)
    _, info = env.reset(seed=12)
    reference = episode_generator(env, 12)
    for _ in range(3):
        want = np.concatenate([reference.uniform(-1e6, 1e6, 3), reference.uniform(-20.0, 20.0, 3)])
        np.testing.assert_array_equal(info["orbit_determination_error"], want)
        *_, info = env.step(np.zeros(4))


def test_thrust_execution_clock_starts_at_the_reset_time():
    # The reset's time of flight (30 s here) is past the first redraw time (25 s): the first
    # step redraws; the next redraw is at the first step starting at or after 50 s.
    base = StandIn(EARTH_MARS, step_s=10.0, start_s=30.0)
    env = ThrustExecutionError(base, 0.1, period_s=25.0)
    env.reset(seed=1)
    reference = episode_generator(env, 1)
    draws_ = [sample_thrust_error(reference, 0.1) for _ in range(3)]
    seen = [env.step(np.zeros(4))[-1]["thrust_execution_error"] for _ in range(4)]
    for got, k in zip(seen, [1, 1, 2, 2], strict=True):  # steps start at 30, 40, 50, 60 s
        np.testing.assert_array_equal(got, draws_[k])


def test_thrust_execution_clock_without_a_reset_time():
    # An environment whose reset info has no time of flight: the clock starts at 0.
    class NoClock(StandIn):
        def reset(self, *, seed=None, options=None):
            observation, _ = super().reset(seed=seed, options=options)
            return observation, {}

    env = ThrustExecutionError(NoClock(EARTH_MARS, step_s=0.6), 0.1, period_s=1.0)
    env.reset(seed=3)
    reference = episode_generator(env, 3)
    draws_ = [sample_thrust_error(reference, 0.1) for _ in range(2)]
    seen = [env.step(np.zeros(4))[-1]["thrust_execution_error"] for _ in range(2)]
    np.testing.assert_array_equal(seen[0], draws_[0])  # the step starting at 0 s
    np.testing.assert_array_equal(seen[1], draws_[0])  # at 0.6 s: before the 1 s redraw
    missed = MissedThrust(NoClock(EARTH_MARS, step_s=0.6), 0.5, 0.9)
    missed.reset(seed=0)
    missed._rng = SimpleNamespace(random=iter([0.1, 0.9, 0.9]).__next__)
    # Outage from 0 s for 0.9 s: the steps starting at 0 and 0.6 s are off, 1.2 s on.
    assert [missed.step(np.zeros(4))[-1]["missed_thrust"] for _ in range(3)] == [True, True, False]


# -- astro: frame changes, integrals, input checks ---------------------------------------------------


def rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def frames_reference(r, v, t, omega):
    """r_in = R(w t) r, v_in = R(w t) (v + W x r), W = (0, 0, w), row by row."""
    w = np.array([0.0, 0.0, omega])
    r, v = np.atleast_2d(r), np.atleast_2d(v)
    t = np.broadcast_to(np.asarray(t, dtype=float), (len(r),))
    r_in = np.array([rot_z(omega * tk) @ rk for rk, tk in zip(r, t, strict=True)])
    v_in = np.array(
        [rot_z(omega * tk) @ (vk + np.cross(w, rk)) for rk, vk, tk in zip(r, v, t, strict=True)]
    )
    return r_in, v_in


@pytest.mark.parametrize("omega", [0.37, -1.3])
def test_frame_changes_equal_the_rotation_and_the_transport_term(omega):
    rng = np.random.default_rng(RNG_SEED)
    r, v = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    t = rng.uniform(-5.0, 5.0, 6)
    want_r, want_v = frames_reference(r, v, t, omega)
    # Arrays of states and times.
    got_r, got_v = rotating_to_inertial(r, v, t, omega)
    np.testing.assert_allclose(got_r, want_r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got_v, want_v, rtol=0, atol=1e-14)
    back_r, back_v = inertial_to_rotating(want_r, want_v, t, omega)
    np.testing.assert_allclose(back_r, r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(back_v, v, rtol=0, atol=1e-14)
    # Many states at one time.
    got_r, got_v = rotating_to_inertial(r, v, t[2], omega)
    want_r2, want_v2 = frames_reference(r, v, t[2], omega)
    np.testing.assert_allclose(got_r, want_r2, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got_v, want_v2, rtol=0, atol=1e-14)
    back_r, back_v = inertial_to_rotating(want_r2, want_v2, t[2], omega)
    np.testing.assert_allclose(back_r, r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(back_v, v, rtol=0, atol=1e-14)
    for k in range(6):
        # One state, a float time (the scalar path), a list, an int time, a 0-d array time.
        for rk, vk, tk in [
            (r[k], v[k], float(t[k])),
            (list(r[k]), list(v[k]), float(t[k])),
            (r[k], v[k], np.array(t[k])),
        ]:
            got_r, got_v = rotating_to_inertial(rk, vk, tk, omega)
            assert got_r.shape == got_v.shape == (3,)
            np.testing.assert_allclose(got_r, want_r[k], rtol=0, atol=1e-14)
            np.testing.assert_allclose(got_v, want_v[k], rtol=0, atol=1e-14)
            back_r, back_v = inertial_to_rotating(want_r[k], want_v[k], tk, omega)
            np.testing.assert_allclose(back_r, r[k], rtol=0, atol=1e-14)
            np.testing.assert_allclose(back_v, v[k], rtol=0, atol=1e-14)
    got_r, got_v = rotating_to_inertial(r[0], v[0], 2, omega)
    want = frames_reference(r[0], v[0], 2.0, omega)
    np.testing.assert_allclose(got_r, want[0][0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(got_v, want[1][0], rtol=0, atol=1e-14)


def test_frame_changes_refuse_bad_shapes_and_values():
    good = np.zeros((4, 3))
    cases = [
        (
            np.zeros(4),
            np.zeros(4),
            0.0,
            "r and v must both have shape (3,) or (N, 3), got (4,), (4,)",
        ),
        (
            good,
            np.zeros((3, 3)),
            0.0,
            "r and v must both have shape (3,) or (N, 3), got (4, 3), (3, 3)",
        ),
        (
            np.zeros((2, 4, 3)),
            np.zeros((2, 4, 3)),
            0.0,
            "r and v must both have shape (3,) or (N, 3), got (2, 4, 3), (2, 4, 3)",
        ),
        (
            good,
            good,
            np.zeros((4, 1)),
            "t must be a scalar or of shape (N,), got (4, 1) for r (4, 3)",
        ),
        (good, good, np.zeros(3), "t must be a scalar or of shape (N,), got (3,) for r (4, 3)"),
        (
            np.zeros(3),
            np.zeros(3),
            np.zeros(3),
            "t must be a scalar or of shape (N,), got (3,) for r (3,)",
        ),
    ]
    for r, v, t, message in cases:
        for function in (rotating_to_inertial, inertial_to_rotating):
            with pytest.raises(ValueError) as excinfo:
                function(r, v, t, 0.5)
            assert str(excinfo.value) == message
    with pytest.raises(ValueError) as excinfo:
        rotating_to_inertial([1.0, math.nan, 0.0], [0.0, 0.0, 0.0], 1.0, 0.5)
    assert str(excinfo.value) == "r_rot must be finite, got [1.0, nan, 0.0]"
    with pytest.raises(ValueError) as excinfo:
        rotating_to_inertial([1.0, 0.0, 0.0], [0.0, math.inf, 0.0], 1.0, 0.5)
    assert str(excinfo.value) == "v_rot must be finite, got [0.0, inf, 0.0]"


def test_orbital_energy_and_jacobi_integral_formulas():
    rng = np.random.default_rng(RNG_SEED)
    r, v = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    mu, omega = 2.5, 0.4
    energy = 0.5 * np.sum(v**2, axis=1) - mu / np.linalg.norm(r, axis=1)
    w_cross_r = np.cross([0.0, 0.0, omega], r)
    jacobi = energy - 0.5 * np.sum(w_cross_r**2, axis=1)
    np.testing.assert_allclose(orbital_energy(r, v, mu), energy, rtol=1e-14)
    np.testing.assert_allclose(jacobi_integral(r, v, mu, omega), jacobi, rtol=1e-14)
    for k in range(5):
        e = orbital_energy(r[k], v[k], mu)
        c = jacobi_integral(list(r[k]), list(v[k]), mu, omega)
        assert type(e) is float and type(c) is float
        assert e == pytest.approx(energy[k], rel=1e-14)
        assert c == pytest.approx(jacobi[k], rel=1e-14)


def test_astro_input_checks_name_the_bad_input():
    def message(call):
        with pytest.raises(ValueError) as excinfo:
            call()
        return str(excinfo.value)

    r, v = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    assert message(lambda: propagate_kepler(np.ones(4), v, 1.0, 1.0)) == (
        "r0 must have shape (3,), got (4,)"
    )
    assert message(lambda: propagate_kepler(r, 5.0, 1.0, 1.0)) == "v0 must be a 3-vector, got 5.0"
    assert message(lambda: propagate_kepler(r, [1.0, 2.0], 1.0, 1.0)) == (
        "v0 must be a 3-vector, got [1.0, 2.0]"
    )
    assert message(lambda: propagate_kepler(np.array([1.0, np.nan, 0.0]), v, 1.0, 1.0)) == (
        "r0 must be finite, got [1.0, nan, 0.0]"
    )
    assert message(lambda: propagate_kepler(r, [0, 0, math.inf], 1.0, 1.0)) == (
        "v0 must be finite, got [0.0, 0.0, inf]"
    )
    for mu in (0.0, -1.0, math.nan, math.inf):
        assert message(lambda mu=mu: propagate_kepler(r, v, 1.0, mu)) == (
            f"mu must be finite and > 0, got {float(mu)}"
        )
    assert message(lambda: propagate_kepler(r, v, math.nan, 1.0)) == "dt must be finite, got nan"
    assert message(lambda: propagate_kepler([0, 0, 0], v, 1.0, 1.0)) == "r0 must be non-zero"
    assert message(lambda: propagate_kepler_many(r, v, np.zeros((2, 2)), 1.0)) == (
        "dts must be 1-D, got shape (2, 2)"
    )
    assert message(lambda: propagate_kepler_many(r, v, [0.0, math.inf], 1.0)) == (
        "dts must be finite"
    )
    assert message(lambda: propagate_kepler_many(r, v, [1.0], 0.0)) == (
        "mu must be finite and > 0, got 0.0"
    )
    assert message(lambda: propagate_kepler_many(np.ones(2), v, [1.0], 1.0)) == (
        "r0 must have shape (3,), got (2,)"
    )
    assert message(lambda: propagate_kepler_many(r, np.ones(2), [1.0], 1.0)) == (
        "v0 must have shape (3,), got (2,)"
    )
    r2 = [0.0, 1.0, 0.0]
    assert message(lambda: solve_lambert(r, r2, math.inf, 1.0)) == "tof must be finite, got inf"
    assert message(lambda: solve_lambert(r, r2, 0.0, 1.0)) == "tof must be > 0, got 0.0"
    assert message(lambda: solve_lambert(r, r2, 1.0, -2.0)) == "mu must be finite and > 0, got -2.0"
    assert message(lambda: solve_lambert(np.ones(2), r2, 1.0, 1.0)) == (
        "r1 must have shape (3,), got (2,)"
    )
    assert message(lambda: solve_lambert(r, np.ones(2), 1.0, 1.0)) == (
        "r2 must have shape (3,), got (2,)"
    )
    assert message(lambda: solve_lambert(r, r2, 1.0, 1.0, plane_normal=[0, 0, 0])) == (
        "plane_normal must be non-zero"
    )
    assert message(lambda: solve_lambert(r, r2, 1.0, 1.0, plane_normal=np.ones(2))) == (
        "plane_normal must have shape (3,), got (2,)"
    )
    for bad in (-1, 1.5):
        assert message(lambda bad=bad: solve_lambert(r, r2, 1.0, 1.0, max_revolutions=bad)) == (
            f"max_revolutions must be a non-negative integer, got {bad}"
        )


def test_propagation_returns_arrays_and_the_same_state_for_zero_time():
    r, v = propagate_kepler([1, 0, 0], [0, 1, 0], 0.0, 1)
    assert type(r) is np.ndarray and type(v) is np.ndarray
    np.testing.assert_array_equal(r, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(v, [0.0, 1.0, 0.0])
    # A circular orbit (mu = 4, radius 2, speed sqrt(2)): a quarter period is pi / 2 * sqrt(2).
    quarter = 0.5 * math.pi * math.sqrt(8.0 / 4.0)
    r, v = propagate_kepler([2, 0, 0], [0, math.sqrt(2.0), 0], quarter, 4)
    np.testing.assert_allclose(r, [0.0, 2.0, 0.0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, [-math.sqrt(2.0), 0.0, 0.0], rtol=0, atol=1e-14)
    # Many times: one time, an empty list, and a hyperbola (the scalar path) are the scalar
    # propagation bit for bit; an ellipse (the compiled path) agrees to 1e-12.
    for r0, v0, times in [
        ([1.0, 0.1, 0.0], [0.0, 1.1, 0.1], [0.7]),
        ([1.0, 0.1, 0.0], [0.0, 1.6, 0.1], [0.3, -0.4, 2.0]),
        ([1.0, 0.1, 0.0], [0.0, 1.1, 0.1], [0.3, -0.4, 2.0, 7.5]),
    ]:
        rs, vs = propagate_kepler_many(r0, v0, times, 1.0)
        assert rs.shape == vs.shape == (len(times), 3)
        for k, t in enumerate(times):
            r1, v1 = propagate_kepler(r0, v0, t, 1.0)
            if len(times) < 4:
                np.testing.assert_array_equal(rs[k], r1)
                np.testing.assert_array_equal(vs[k], v1)
            else:
                np.testing.assert_allclose(rs[k], r1, rtol=1e-12)
                np.testing.assert_allclose(vs[k], v1, rtol=1e-12)
    rs, vs = propagate_kepler_many([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [], 1.0)
    assert rs.shape == vs.shape == (0, 3)


def test_lambert_sense_of_motion_and_plane_normal():
    r1, r2 = [1.0, 0.0, 0.0], [0.0, 1.5, 0.3]
    ((v1, v2),) = solve_lambert(r1, r2, 2.0, 1.0)
    assert np.cross(r1, v1)[2] > 0.0  # prograde by default
    ((w1, w2),) = solve_lambert(r1, r2, 2.0, 1.0, prograde=False)
    assert np.cross(r1, w1)[2] < 0.0
    # A plane normal overrides prograde, and only its direction counts.
    ((p1, p2),) = solve_lambert(r1, r2, 2.0, 1.0, prograde=True, plane_normal=[0.0, 0.0, -7.0])
    np.testing.assert_allclose(p1, w1, rtol=1e-14)
    np.testing.assert_allclose(p2, w2, rtol=1e-14)
    ((p1, p2),) = solve_lambert(r1, r2, 2.0, 1.0, prograde=False, plane_normal=(0, 0, 1))
    np.testing.assert_allclose(p1, v1, rtol=1e-14)
    np.testing.assert_allclose(p2, v2, rtol=1e-14)
    # Each arc reaches r2 with its v2 after the time of flight (a Taylor integration).
    for a, b in [(v1, v2), (w1, w2)]:
        end_r, end_v = two_body_integration(r1, a, 2.0)
        np.testing.assert_allclose(end_r, r2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(end_v, b, rtol=0, atol=1e-12)
    # Revolutions: 1 + 2 n arcs when the time allows n; max_revolutions may be a whole float.
    many = solve_lambert(r1, r2, 30.0, 1.0, max_revolutions=1.0)
    assert len(many) == 3
    for a, b in many:
        assert type(a) is np.ndarray and type(b) is np.ndarray
        end_r, end_v = two_body_integration(r1, a, 30.0)
        np.testing.assert_allclose(end_r, r2, rtol=0, atol=1e-10)
        np.testing.assert_allclose(end_v, b, rtol=0, atol=1e-10)


def two_body_integration(r, v, duration):
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    r3 = hy.sum([x * x, y * y, z * z]) ** -1.5
    ta = hy.taylor_adaptive(
        [(x, vx), (y, vy), (z, vz), (vx, -x * r3), (vy, -y * r3), (vz, -z * r3)],
        [*r, *v],
        compact_mode=True,
    )
    ta.propagate_until(duration)
    return ta.state[:3].copy(), ta.state[3:].copy()
