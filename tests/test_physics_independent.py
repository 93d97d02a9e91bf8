"""Physics checked against references written here from the scenario's own fields.

Nothing below takes a number from the code under test (``NonDimensionalConstants``, the coast
rule's functions, ``astro``'s frame changes): thrust, mass flow, frame rotation and the coast rule
are written out from ``Scenario`` fields and the documented formulas, so that a fault in any of
them (a sign, an axis, a factor g0, a Coriolis or centrifugal term) makes a test fail.

The audit's gaps (issue 16):

* impulsive mode: each impulse component on its own, with its sign, and the mass from Isp, g0;
* the mass flow of a zero-order-hold step from Isp and g0 (the rocket equation);
* the Coriolis and centrifugal terms: the same trajectory flown in an inertial frame by scipy and
  mapped into the rotating frame (GTOC11, Psyche), with a check that a flipped Coriolis sign or a
  dropped centrifugal term would be seen;
* integrated mode with perturbed (non-mean) actions against scipy, in all four environments.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import spacegc_envs  # noqa: F401

G0 = 9.80665  # standard gravity, m/s^2 (the definition of Isp in seconds)
# The g0 each scenario converts Isp with: standard gravity for the interplanetary transfers, the
# rounded 9.8 for the two landings (the papers' value, with which their optimal final masses
# reproduce). Written here so that the tests below do not take it from the code.
SCENARIO_G0 = {"gtoc11": G0, "earth_mars": G0, "psyche": 9.8, "67p": 9.8}
EPS = 0.05  # the coast rule's eps (spacegc_envs.control module doc)
ALL_ENVS = ["SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0", "SpaceGC/67P-v0"]
MASS_ENVS = ["SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0", "SpaceGC/67P-v0"]


def g0_of(scenario):
    return SCENARIO_G0[scenario.name]


def test_scenario_g0_fields_are_the_documented_ones():
    from spacegc_envs.scenarios import get_scenario

    for name, g0 in SCENARIO_G0.items():
        assert get_scenario(name).g0_m_s2 == g0, name


def coast_rule(d):
    """(phi, n) of the documented coast rule for a direction part d."""
    d = np.asarray(d, dtype=float)
    q = float(d @ d)
    return q**2 / (q**2 + EPS**4), d / (q**2 + EPS**4) ** 0.25


def commanded(action, fuel_optimal):
    """(tau, d) of an action as the control module's table documents it."""
    action = np.asarray(action, dtype=float)
    if fuel_optimal:
        return (action[0] + 1.0) / 2.0, action[1:]
    return 1.0, action


def si_units(scenario):
    """(length, time, velocity) units in SI, from the scenario's fields."""
    length = scenario.length_unit_m
    time = math.sqrt(length**3 / scenario.mu_m3_s2)
    return length, time, length / time


def rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def state_si(env):
    """The environment's state (float64) in SI: r [m], v [m/s], m [kg] (m0 without a mass)."""
    s = env.unwrapped.scenario
    length, _, velocity = si_units(s)
    x = np.array(env.unwrapped._state, dtype=float)
    mass = x[6] * s.mass_kg if len(x) == 7 else s.mass_kg
    return x[:3] * length, x[3:6] * velocity, mass


# ------------------------------------------------------------------------------------------
# (a) impulsive mode
# ------------------------------------------------------------------------------------------
IMPULSIVE_CASES = [
    ("SpaceGC/GTOC11-v0", axis, sign) for axis in range(3) for sign in (1.0, -1.0)
] + [
    (env_id, axis, sign)
    for env_id in ("SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0")
    for axis in range(3)
    for sign in (1.0, -1.0)
]


def impulsive_action(fuel_optimal, axis, sign, throttle_action=1.0):
    d = np.zeros(3)
    d[axis] = sign
    return np.array([throttle_action, *d]) if fuel_optimal else d


def expected_impulse(scenario, action, fuel_optimal):
    """(delta-v vector [m/s], mass after [kg]) of an impulse at the initial mass, from the
    scenario's fields and the coast rule: dv = T tau phi dt / m0 n (the documented thrust
    T tau phi n, abs(n) = phi^(1/4)), paid for as T tau phi (the documented mass flow):
    m1 = m0 exp(-(T tau phi dt / m0) / (Isp g0))."""
    tau, d = commanded(action, fuel_optimal)
    phi, n = coast_rule(d)
    dt = min(scenario.action_interval_s, scenario.time_of_flight_limit_s)
    dv = scenario.thrust_newton * tau * phi * dt / scenario.mass_kg
    mass = scenario.mass_kg
    if math.isfinite(scenario.isp_s):
        mass = scenario.mass_kg * math.exp(-dv / (scenario.isp_s * g0_of(scenario)))
    return dv * n, mass


@pytest.mark.parametrize(("env_id", "axis", "sign"), IMPULSIVE_CASES)
def test_impulse_changes_only_its_own_velocity_component_with_its_sign(env_id, axis, sign):
    env = gym.make(env_id, control_mode="impulsive")
    u = env.unwrapped
    fuel = u.scenario.objective == "mass"
    env.reset(seed=0)
    r0, v0, _ = state_si(env)
    action = impulsive_action(fuel, axis, sign)
    dv, mass = expected_impulse(u.scenario, action, fuel)
    # The impulse itself, before the coast: read between setting up the step and integrating it.
    u._begin_step(action)
    r1, v1, m1 = state_si(env)
    np.testing.assert_array_equal(r1, r0)
    change = v1 - v0
    assert np.sign(change[axis]) == sign
    np.testing.assert_allclose(change[axis], dv[axis], rtol=1e-12)
    others = [k for k in range(3) if k != axis]
    # Exactly zero: any leak into another axis is a fault (v0 is large, so compare the change).
    assert np.all(np.abs(change[others]) <= 1e-15 * np.linalg.norm(v0)), change
    np.testing.assert_allclose(m1, mass, rtol=1e-13)


@pytest.mark.parametrize(("env_id", "axis", "sign"), IMPULSIVE_CASES)
def test_impulsive_step_is_a_coast_from_the_kicked_state(env_id, axis, sign):
    """After the step, every component is what gravity alone makes of the kicked state: the same
    environment coasting (zero direction or zero throttle) from r0, v0 + dv, m1."""
    kicked = gym.make(env_id, control_mode="impulsive")
    coast = gym.make(env_id, control_mode="impulsive")
    s = kicked.unwrapped.scenario
    fuel = s.objective == "mass"
    kicked.reset(seed=0)
    r0, v0, _ = state_si(kicked)
    action = impulsive_action(fuel, axis, sign)
    dv, mass = expected_impulse(s, action, fuel)
    kicked.step(action)
    options = {"initial_position_m": r0, "initial_velocity_m_s": v0 + dv}
    if fuel:
        options["initial_mass_kg"] = mass
    coast.reset(seed=0, options=options)
    coast.step(np.array([-1.0, 0.0, 0.0, 0.0]) if fuel else np.zeros(3))
    a, b = kicked.unwrapped._state, coast.unwrapped._state
    np.testing.assert_allclose(a[:3], b[:3], rtol=0, atol=1e-12 * np.abs(b[:3]).max())
    np.testing.assert_allclose(a[3:6], b[3:6], rtol=0, atol=1e-12 * np.abs(b[3:6]).max())
    if fuel:
        np.testing.assert_allclose(a[6], b[6], rtol=1e-14)
    # And the kick mattered: a plain coast from v0 ends elsewhere.
    coast.reset(seed=0)
    coast.step(np.array([-1.0, 0.0, 0.0, 0.0]) if fuel else np.zeros(3))
    assert np.abs(coast.unwrapped._state[3:6] - a[3:6]).max() > 1e-6 * np.abs(a[3:6]).max()


@pytest.mark.parametrize("env_id", ["SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0"])
def test_impulse_at_half_throttle_and_oblique_direction(env_id):
    env = gym.make(env_id, control_mode="impulsive")
    u = env.unwrapped
    env.reset(seed=0)
    _, v0, m0 = state_si(env)
    action = np.array([0.0, 0.3, -0.6, 0.2])  # tau = 1/2, |d| = 0.7
    dv, mass = expected_impulse(u.scenario, action, True)
    u._begin_step(action)
    _, v1, m1 = state_si(env)
    np.testing.assert_allclose(v1 - v0, dv, rtol=1e-11, atol=1e-13 * np.linalg.norm(v0))
    np.testing.assert_allclose(m1, mass, rtol=1e-13)
    assert m1 < m0


# ------------------------------------------------------------------------------------------
# (b) zero-order-hold mass flow
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", MASS_ENVS)
@pytest.mark.parametrize("throttle_action", [1.0, 0.0, -0.5])
def test_zoh_mass_flow_from_isp_and_g0(env_id, throttle_action):
    env = gym.make(env_id)
    s = env.unwrapped.scenario
    env.reset(seed=0)
    action = np.array([throttle_action, 0.0, 0.0, 1.0])
    _, _, _, _, info = env.step(action)
    dt = info["time_of_flight_s"]
    assert dt == pytest.approx(s.action_interval_s, rel=1e-12)
    tau = (throttle_action + 1.0) / 2.0
    phi = 1.0 / (1.0 + EPS**4)  # a unit direction
    expected = s.mass_kg - s.thrust_newton / (s.isp_s * g0_of(s)) * tau * phi * dt
    np.testing.assert_allclose(info["mass_kg"], expected, rtol=1e-13)
    np.testing.assert_allclose(env.unwrapped._state[6], expected / s.mass_kg, rtol=1e-13)


# ------------------------------------------------------------------------------------------
# (c) Coriolis and centrifugal terms: an inertial-frame reference
# ------------------------------------------------------------------------------------------
def inertial_rhs(scenario, tau, d, t_offset):
    """Point mass in the inertial frame, SI, the thrust direction fixed in the rotating frame
    (rotated into the inertial frame at each instant)."""
    mu, w, thrust = scenario.mu_m3_s2, scenario.rotation_rate_rad_s, scenario.thrust_newton
    phi, n = coast_rule(d)
    has_mass = math.isfinite(scenario.isp_s)
    flow = thrust * tau * phi / (scenario.isp_s * g0_of(scenario)) if has_mass else 0.0
    m_const = scenario.mass_kg

    def rhs(t, y):
        r, v = y[:3], y[3:6]
        m = y[6] if has_mass else m_const
        a = -mu * r / np.linalg.norm(r) ** 3 + thrust * tau * phi / m * (rot_z(w * t) @ n)
        out = [*v, *a]
        if has_mass:
            out.append(-flow)
        return out

    return rhs


def rotating_rhs(scenario, tau, d, coriolis=1.0, centrifugal=1.0):
    """The rotating-frame equations in SI with the two apparent terms scaled (1: textbook)."""
    mu, w, thrust = scenario.mu_m3_s2, scenario.rotation_rate_rad_s, scenario.thrust_newton
    phi, n = coast_rule(d)
    big_w = np.array([0.0, 0.0, w])
    has_mass = math.isfinite(scenario.isp_s)
    flow = thrust * tau * phi / (scenario.isp_s * g0_of(scenario)) if has_mass else 0.0

    def rhs(t, y):
        r, v = y[:3], y[3:6]
        m = y[6] if has_mass else scenario.mass_kg
        a = (
            -mu * r / np.linalg.norm(r) ** 3
            - coriolis * 2.0 * np.cross(big_w, v)
            - centrifugal * np.cross(big_w, np.cross(big_w, r))
            + thrust * tau * phi / m * n
        )
        out = [*v, *a]
        if has_mass:
            out.append(-flow)
        return out

    return rhs


def fly_rotating(scenario, y0, actions, dt, **scales):
    y, out = np.array(y0, dtype=float), []
    fuel = scenario.objective == "mass"
    for k, action in enumerate(actions):
        tau, d = commanded(action, fuel)
        sol = solve_ivp(
            rotating_rhs(scenario, tau, d, **scales),
            (k * dt, (k + 1) * dt),
            y,
            method="DOP853",
            rtol=1e-13,
            atol=1e-30,
        )
        y = sol.y[:, -1]
        out.append(y.copy())
    return np.array(out)


ROTATING_CASES = [("SpaceGC/GTOC11-v0", 6), ("SpaceGC/Psyche-v0", 6)]


def rotating_frame_actions(fuel, n_steps):
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1.0, 1.0, size=(n_steps, 4 if fuel else 3))
    if fuel:
        actions[:, 0] = np.abs(actions[:, 0])  # tau in [0.5, 1]: the thrust matters
    return actions


@pytest.mark.parametrize(("env_id", "n_steps"), ROTATING_CASES)
def test_rotating_frame_matches_an_inertial_integration(env_id, n_steps):
    env = gym.make(env_id)
    s = env.unwrapped.scenario
    assert s.rotation_rate_rad_s > 0
    fuel = s.objective == "mass"
    has_mass = math.isfinite(s.isp_s)
    w = s.rotation_rate_rad_s
    big_w = np.array([0.0, 0.0, w])
    env.reset(seed=0)
    r, v, m = state_si(env)
    # Rotating -> inertial at t = 0 (R(0) = I): v_I = v + W x r.
    y = np.array([*r, *(v + np.cross(big_w, r)), *([m] if has_mass else [])])
    dt = s.action_interval_s
    actions = rotating_frame_actions(fuel, n_steps)
    env_states, reference = [], []
    for k, action in enumerate(actions):
        _, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        assert info["time_of_flight_s"] == pytest.approx((k + 1) * dt, rel=1e-12)
        tau, d = commanded(action, fuel)
        sol = solve_ivp(
            inertial_rhs(s, tau, d, 0.0),
            (k * dt, (k + 1) * dt),
            y,
            method="DOP853",
            rtol=1e-13,
            atol=1e-30,
        )
        y = sol.y[:, -1]
        # Inertial -> rotating at t: r = R(-wt) r_I, v = R(-wt) v_I - W x r.
        back = rot_z(-w * (k + 1) * dt)
        r_rot = back @ y[:3]
        v_rot = back @ y[3:6] - np.cross(big_w, r_rot)
        reference.append(np.array([*r_rot, *v_rot, *y[6:]]))
        rr, vv, mm = state_si(env)
        env_states.append(np.array([*rr, *vv, *([mm] if has_mass else [])]))
    env_states, reference = np.array(env_states), np.array(reference)
    tolerance = 1e-9
    for k in range(n_steps):
        a, b = env_states[k], reference[k]
        assert np.linalg.norm(a[:3] - b[:3]) <= tolerance * np.linalg.norm(b[:3]), k
        assert np.linalg.norm(a[3:6] - b[3:6]) <= tolerance * np.linalg.norm(b[3:6]), k
        if has_mass:
            assert abs(a[6] - b[6]) <= 1e-12 * b[6], k

    # The check discriminates: the rotating equations with a flipped Coriolis sign, or without
    # the centrifugal term, end farther from the reference than the tolerance by far.
    y0 = np.array([*state_at_reset(env)])
    for scales in ({"coriolis": -1.0}, {"centrifugal": 0.0}):
        wrong = fly_rotating(s, y0, actions, dt, **scales)[-1]
        b = reference[-1]
        off = max(
            np.linalg.norm(wrong[:3] - b[:3]) / np.linalg.norm(b[:3]),
            np.linalg.norm(wrong[3:6] - b[3:6]) / np.linalg.norm(b[3:6]),
        )
        assert off > 1e3 * tolerance, (scales, off)
    # And the textbook rotating equations, integrated by scipy, agree with the reference.
    right = fly_rotating(s, y0, actions, dt)[-1]
    assert np.linalg.norm(right[:3] - reference[-1][:3]) <= tolerance * np.linalg.norm(
        reference[-1][:3]
    )


def state_at_reset(env):
    env.reset(seed=0)
    r, v, m = state_si(env)
    has_mass = math.isfinite(env.unwrapped.scenario.isp_s)
    return [*r, *v, *([m] if has_mass else [])]


# ------------------------------------------------------------------------------------------
# (d) integrated mode with perturbed actions
# ------------------------------------------------------------------------------------------
def nondimensional_constants(scenario):
    """(omega, c_T, c_m or None) written from the scenario's fields."""
    length, time, _ = si_units(scenario)
    acceleration = length / time**2
    c_t = scenario.thrust_newton / (scenario.mass_kg * acceleration)
    c_m = None
    if math.isfinite(scenario.isp_s):
        c_m = scenario.thrust_newton / (scenario.isp_s * g0_of(scenario)) * time / scenario.mass_kg
    return scenario.rotation_rate_rad_s * time, c_t, c_m


def perturbed_closed_loop_rhs(env, delta):
    """The network in the loop with the pre-activation offset ``delta`` held (non-dimensional)."""
    u = env.unwrapped
    s = u.scenario
    net = u._control.network
    layers = net.unflatten(u.network_parameters())
    omega, c_t, c_m = nondimensional_constants(s)
    fuel = s.objective == "mass"
    big_w = np.array([0.0, 0.0, omega])
    dim = 7 if c_m is not None else 6

    def rhs(t, y):
        z = net.numpy_forward_layers(y[:dim], layers, pre_activation=True)
        out = np.tanh(z + delta)
        tau, d = commanded(out, fuel)
        phi, n = coast_rule(d)
        r, v = y[:3], y[3:6]
        m = y[6] if c_m is not None else 1.0
        a = (
            -r / np.linalg.norm(r) ** 3
            - 2 * np.cross(big_w, v)
            - np.cross(big_w, np.cross(big_w, r))
        )
        a = a + c_t * tau * phi / m * n
        result = [*v, *a]
        if c_m is not None:
            result.append(-c_m * tau * phi)
        return result

    return rhs


@pytest.mark.parametrize("env_id", ALL_ENVS)
def test_integrated_mode_with_perturbed_actions_matches_scipy(env_id):
    n_steps = 5
    env = gym.make(env_id, control_mode="integrated")
    u = env.unwrapped
    net = u._control.network
    layers = net.unflatten(u.network_parameters())
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    y = np.array(u._state, dtype=float)
    dim = len(y)
    dt = u.scenario.action_interval_s / si_units(u.scenario)[1]
    env_states, reference, max_perturbation = [], [], 0.0
    for k in range(n_steps):
        mean = u.network_action()
        action = np.clip(mean + rng.normal(0.0, 0.3, size=mean.shape), -0.95, 0.95)
        max_perturbation = max(max_perturbation, float(np.abs(action - mean).max()))
        _, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
        env_states.append(np.array(u._state, dtype=float))
        # The reference holds delta = atanh(a_i) - z(x_i), at its own x_i.
        z_i = net.numpy_forward_layers(y[:dim], layers, pre_activation=True)
        delta = np.arctanh(action) - z_i
        sol = solve_ivp(
            perturbed_closed_loop_rhs(env, delta),
            (k * dt, (k + 1) * dt),
            y,
            method="DOP853",
            rtol=1e-12,
            atol=1e-14,
        )
        y = sol.y[:, -1]
        reference.append(y.copy())
    env_states, reference = np.array(env_states), np.array(reference)
    assert max_perturbation > 0.1  # the actions are far from the mean
    scale = np.abs(reference).max(axis=0)
    np.testing.assert_allclose(env_states / scale, reference / scale, rtol=0, atol=1e-8)

    # The perturbation matters: the mean-action closed loop ends elsewhere.
    mean_env = gym.make(env_id, control_mode="integrated")
    mean_env.reset(seed=0)
    for _ in range(n_steps):
        mean_env.step(mean_env.unwrapped.network_action())
    assert np.abs(mean_env.unwrapped._state - env_states[-1]).max() / scale.max() > 1e-6
