"""Tests for faults that the mutation run (docs/mutation.md) showed the other tests miss: the
action box exactly at its round-off tolerance, the error messages, float32 actions, the throttle
clip, the heyoka expressions of the coast rule, the values of the terminal rewards, and the
targets' residuals, input types, orbit checks and angle reduction.

Expected values are computed here, from the formulas in the module docs (numpy, or by hand), not
read back from the code under test."""

from __future__ import annotations

import math

import heyoka as hy
import numpy as np
import pytest

from spacegc_envs.control import (
    action_to_control,
    actions_to_controls,
    checked_action_values,
    checked_actions,
    control_expressions,
)
from spacegc_envs.rewards import lambert_penalty, time_optimal_terminal_reward
from spacegc_envs.targets import FixedTarget, KeplerTarget

# The documented constants (spacegc_envs.control's module doc), written out rather than imported.
EPS = 0.05
EDGE = 1.0 + 1e-6  # the largest accepted magnitude of an action component


def coast_rule(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi = q^2 / (q^2 + eps^4), n = d / (q^2 + eps^4)^(1/4), q = abs(d)^2, for d of shape (3, m)."""
    d = np.asarray(direction, dtype=np.float64)
    q = np.sum(d**2, axis=0)
    s = q**2 + EPS**4
    return q**2 / s, d / s**0.25


def expected_control(action, fuel_optimal: bool) -> tuple[np.ndarray, np.ndarray]:
    """(tau phi, n) of actions (m, dim) in float64 by the module doc's table and coast rule."""
    a = np.atleast_2d(np.asarray(action, dtype=np.float64))
    if fuel_optimal:
        tau = np.minimum(np.maximum((a[:, 0] + 1.0) / 2.0, 0.0), 1.0)
        d = a[:, 1:4].T
    else:
        tau = np.ones(a.shape[0])
        d = a[:, 0:3].T
    phi, n = coast_rule(d)
    return tau * phi, n


# -- checked_action_values / action_to_control ---------------------------------------------------


@pytest.mark.parametrize("index", [0, 1, 2, 3])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_component_exactly_at_the_tolerance_is_accepted_and_one_ulp_beyond_is_refused(
    index, sign
):
    action = [0.25, -0.5, 0.5, 0.1]
    action[index] = sign * EDGE
    assert checked_action_values(action) == action
    action[index] = sign * np.nextafter(EDGE, 2.0)
    with pytest.raises(ValueError):
        checked_action_values(action)


@pytest.mark.parametrize(
    "action, shown",
    [
        ([0.0, 1.5, 0.0], "[0.0, 1.5, 0.0]"),
        (np.array([-1.25, 0.0, 0.5]), "[-1.25, 0.0, 0.5]"),
        ([0.0, float("nan"), 0.0], "[0.0, nan, 0.0]"),
    ],
)
def test_a_refused_action_is_named_in_the_message(action, shown):
    with pytest.raises(ValueError) as excinfo:
        checked_action_values(action)
    assert str(excinfo.value) == f"action {shown} has a component outside [-1, 1] or not finite"


def test_a_float32_action_gives_python_floats_and_float64_arithmetic():
    # Gymnasium's Box actions are float32: their values must be widened, not computed in float32.
    action = np.array([0.3, -0.7, 0.2, 0.01], dtype=np.float32)
    values = checked_action_values(action)
    assert [type(v) for v in values] == [float] * 4
    assert values == [float(x) for x in action]
    for fuel_optimal in (True, False):
        throttle, direction = action_to_control(action[: 4 if fuel_optimal else 3], fuel_optimal)
        want_throttle, want_n = expected_control(
            action[: 4 if fuel_optimal else 3].astype(np.float64), fuel_optimal
        )
        assert type(throttle) is float
        # float32 arithmetic would be off by ~1e-8 relative.
        assert throttle == pytest.approx(want_throttle[0], rel=1e-14)
        np.testing.assert_allclose(direction, want_n[:, 0], rtol=1e-14)


@pytest.mark.parametrize("direction", [(0.6, 0.0, 0.8), (0.0, -1.0, 0.0), (0.1, 0.2, -0.05)])
def test_the_throttle_is_clipped_exactly_at_the_ends_of_the_tolerance(direction):
    phi = coast_rule(np.array(direction)[:, None])[0][0]
    # a0 = 1 + 1e-6 is accepted and means tau = 1 (not 1 + 5e-7); a0 = -(1 + 1e-6) is tau = 0.
    throttle, _ = action_to_control([EDGE, *direction], True)
    assert throttle == pytest.approx(phi, rel=1e-14)
    throttle, _ = action_to_control([-EDGE, *direction], True)
    assert throttle == 0.0
    throttles, _ = actions_to_controls(
        checked_actions([[EDGE, *direction], [-EDGE, *direction], [0.0, *direction]]), True
    )
    np.testing.assert_allclose(throttles, [phi, 0.0, 0.5 * phi], rtol=1e-14, atol=0.0)
    assert throttles[1] == 0.0


# -- checked_actions / actions_to_controls --------------------------------------------------------


@pytest.mark.parametrize("column", [0, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_lanes_exactly_at_the_tolerance_are_accepted_and_one_ulp_beyond_is_refused(column, sign):
    actions = np.zeros((3, 3))
    actions[1, column] = sign * EDGE
    np.testing.assert_array_equal(checked_actions(actions), actions)
    actions[1, column] = sign * np.nextafter(EDGE, 2.0)
    with pytest.raises(ValueError):
        checked_actions(actions)


def test_the_message_names_the_first_bad_lane_and_its_action():
    actions = np.zeros((5, 3))
    actions[2] = [0.0, 0.5, -2.0]
    actions[4] = [np.inf, 0.0, 0.0]
    with pytest.raises(ValueError) as excinfo:
        checked_actions(actions)
    assert str(excinfo.value) == (
        "action [0.0, 0.5, -2.0] of lane 2 has a component outside [-1, 1] or not finite"
    )
    actions[2] = 0.0
    with pytest.raises(ValueError) as excinfo:
        checked_actions(actions)
    assert str(excinfo.value) == (
        "action [inf, 0.0, 0.0] of lane 4 has a component outside [-1, 1] or not finite"
    )


@pytest.mark.parametrize("fuel_optimal", [True, False])
def test_float32_lanes_are_widened_and_equal_the_single_action_mapping_bit_for_bit(fuel_optimal):
    rng = np.random.default_rng(11)
    dim = 4 if fuel_optimal else 3
    actions = rng.uniform(-1.0, 1.0, size=(6, dim)).astype(np.float32)
    actions[0, -3:] = [1e-4, 0.0, -2e-4]  # near the coast
    checked = checked_actions(actions)
    assert checked.dtype == np.float64
    np.testing.assert_array_equal(checked, actions.astype(np.float64))
    throttles, directions = actions_to_controls(checked, fuel_optimal)
    for lane in range(actions.shape[0]):
        throttle, direction = action_to_control(actions[lane], fuel_optimal)
        assert throttles[lane] == throttle
        assert tuple(directions[:, lane]) == direction
    want_throttle, want_n = expected_control(actions.astype(np.float64), fuel_optimal)
    np.testing.assert_allclose(throttles, want_throttle, rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(directions, want_n, rtol=1e-14, atol=1e-300)


# -- control_expressions: the coast rule inside heyoka (integrated mode) --------------------------
# Integrated mode builds these expressions once per integrator template and caches the compiled
# integrator, so the environment tests reach this function only in a fresh process; this test
# builds and evaluates them itself.


def _sample_outputs(dim: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    points = rng.uniform(-0.999, 0.999, size=(dim, 40))
    points[-3:, 0] = 0.0  # a zero direction: a coast
    points[-3:, 1] = [1e-7, 0.0, 0.0]
    points[-3:, 2] = [0.03, -0.02, 0.01]  # below eps
    points[-3:, 3] = [0.6, 0.0, 0.8]
    if dim == 4:
        points[0, 4] = -0.999  # throttle near 0
        points[0, 5] = 0.999
    return points


@pytest.mark.parametrize("fuel_optimal", [True, False])
def test_control_expressions_evaluate_to_the_coast_rule(fuel_optimal):
    dim = 4 if fuel_optimal else 3
    variables = list(hy.make_vars(*[f"a{k}" for k in range(dim)]))
    throttle, direction = control_expressions(variables, fuel_optimal)
    assert len(direction) == 3
    evaluate = hy.cfunc([throttle, *direction], variables)
    points = _sample_outputs(dim)
    got = evaluate(points)
    want_throttle, want_n = expected_control(points.T, fuel_optimal)
    np.testing.assert_allclose(got[0], want_throttle, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(got[1:], want_n, rtol=1e-13, atol=1e-300)
    # And the same numbers as the zero-order-hold mapping of the same actions.
    for k in range(points.shape[1]):
        t, n = action_to_control(points[:, k].tolist(), fuel_optimal)
        assert got[0, k] == pytest.approx(t, rel=1e-13, abs=1e-300)
        np.testing.assert_allclose(got[1:, k], n, rtol=1e-13, atol=1e-300)


# -- rewards ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "e_r, e_v, c_r, c_v, want",
    [
        # Inside both radii: no penalty.
        (50.0, 0.2, 100.0, 1.0, 0.0),
        (0.0, 0.0, 100.0, 1.0, 0.0),
        # e_r / c_r = 2, (e_v / c_v) / (e_r / c_r) = 8 / 2 = 4: -log 2 - log 4.
        (2000.0, 4.0, 1000.0, 0.5, -math.log(8.0)),
        # Position inside, velocity ratio 3 with e_r = c_r / 10: (3 / 0.1) = 30.
        (10.0, 0.3, 100.0, 0.1, -math.log(30.0)),
        # Position outside only: e_r / c_r = 5, velocity ratio 0.5 / 5 < 1.
        (500.0, 0.05, 100.0, 0.1, -math.log(5.0)),
        # Below a metre: e_r = 0.25 m, e_v = c_v: 1 / (0.25 / 1000) = 4000.
        (0.25, 0.01, 1000.0, 0.01, -math.log(4000.0)),
        # At zero position error the ratio uses 1e-300 m: finite, not a division by zero.
        (0.0, 2.0, 10.0, 1.0, -(math.log(20.0) + 300.0 * math.log(10.0))),
    ],
)
def test_time_optimal_terminal_reward_values(e_r, e_v, c_r, c_v, want):
    got = time_optimal_terminal_reward(e_r, e_v, c_r, c_v)
    assert got == pytest.approx(want, rel=1e-12, abs=0.0)


@pytest.mark.parametrize(
    "ratio, factor",
    [
        (0.0, 1.0),  # mass underflowed to 0: dv_max infinite
        (0.5, 1.0),
        (1.0, 1.0),
        (1.5, 1.0 + math.log(1.5)),
        (1.99, 1.0 + math.log(1.99)),
        (4.0, 1.0 + 2.0 * math.log(2.0)),
    ],
)
def test_lambert_penalty_values(ratio, factor):
    dv, thrust, duration = 120.0, 2.5, 3600.0
    # dv_max = T dt / m, so m = ratio T dt / dv gives dv / dv_max = ratio.
    mass = ratio * thrust * duration / dv
    assert lambert_penalty(dv, mass, thrust, duration) == pytest.approx(factor * dv, rel=1e-13)


# -- targets ------------------------------------------------------------------------------------

# Offsets with integer norms (3-4-12-13 and 2-3-6-7), so the residuals are known by hand.
DR = np.array([3.0, -4.0, 12.0]) * 1e-3  # |DR| = 0.013
DV = np.array([2.0, -3.0, 6.0]) * 1e-4  # |DV| = 0.0007


def _targets():
    return [
        FixedTarget([1.3, -0.2, 0.05], [0.01, 0.02, -0.03]),
        KeplerTarget([1.0, 0.1, -0.02], [-0.05, 1.1, 0.03]),
    ]


@pytest.mark.parametrize("target", _targets(), ids=["fixed", "kepler"])
def test_errors_are_the_distances_to_the_target_state(target):
    scales = np.array([1.0, 0.5, 2.0, 0.25])
    times = np.array([0.0, 0.7, -1.9, 3.2])
    states = np.empty((7, times.size))
    for k, (t, c) in enumerate(zip(times, scales, strict=True)):
        r, v = target.state_at(float(t))
        states[:, k] = [*(r + c * DR), *(v + c * DV), 0.9]
        position_error, velocity_error = target.errors(states[:, k].tolist(), float(t))
        assert position_error == pytest.approx(c * 0.013, rel=1e-10)
        assert velocity_error == pytest.approx(c * 0.0007, rel=1e-10)
    many_r, many_v = target.errors_many(states, times)
    np.testing.assert_allclose(many_r, scales * 0.013, rtol=1e-10)
    np.testing.assert_allclose(many_v, scales * 0.0007, rtol=1e-10)
    # Bit for bit with the scalar path (its docstring).
    for k, t in enumerate(times):
        assert (many_r[k], many_v[k]) == target.errors(states[:, k].tolist(), float(t))


def test_targets_of_integer_or_float32_coordinates_hold_float64_states():
    r32 = np.array([1.0, 0.1, -0.02], dtype=np.float32)
    v32 = np.array([-0.05, 1.1, 0.03], dtype=np.float32)
    fixed = FixedTarget([1, 2, 3], [0, 0, 1])
    for array in fixed.state_at(0.0):
        assert array.dtype == np.float64
    fixed = FixedTarget(r32, v32)
    np.testing.assert_array_equal(fixed.state_at(0.0)[0], r32.astype(np.float64))
    assert fixed.state_at(0.0)[0].dtype == fixed.state_at(0.0)[1].dtype == np.float64
    # The elements of a float32 state are computed in float64, as for the same numbers in float64.
    narrow = KeplerTarget(r32, v32)
    wide = KeplerTarget(r32.astype(np.float64), v32.astype(np.float64))
    for name in ("semi_major_axis", "eccentricity", "mean_motion", "mean_anomaly_0"):
        assert getattr(narrow, name) == getattr(wide, name), name
    np.testing.assert_array_equal(narrow.p_hat, wide.p_hat)
    np.testing.assert_array_equal(narrow.q_hat, wide.q_hat)


def test_kepler_target_refuses_circular_and_parabolic_orbits_and_accepts_small_ellipses():
    with pytest.raises(ValueError, match="ellipse"):
        KeplerTarget([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])  # circular: e = 0, no periapsis
    with pytest.raises(ValueError, match="ellipse"):
        KeplerTarget([2.0, 0.0, 0.0], [0.0, 1.0, 0.0])  # parabolic: v^2 = 2 / r exactly
    # At an apsis (v perpendicular to r, mu = 1): 1 / a = 2 / r - v^2, e = abs(r v^2 - 1).
    target = KeplerTarget([0.4, 0.0, 0.0], [0.0, 1.7, 0.0])
    assert target.semi_major_axis == pytest.approx(1.0 / (2.0 / 0.4 - 1.7**2), rel=1e-14)
    assert target.eccentricity == pytest.approx(0.4 * 1.7**2 - 1.0, rel=1e-13)


def test_states_at_many_of_float32_times_equals_state_at_bit_for_bit():
    target = KeplerTarget([1.0, 0.1, -0.02], [-0.05, 1.1, 0.03])
    times = np.linspace(-7.0, 9.0, 23).astype(np.float32)
    positions, velocities = target.states_at_many(times)
    for t, r_many, v_many in zip(times, positions, velocities, strict=True):
        r, v = target.state_at(float(t))
        np.testing.assert_array_equal(r_many, r)
        np.testing.assert_array_equal(v_many, v)


def _time_of_mean_anomaly(target, angle):
    """A float time t with M0 + n t == angle exactly (searched within 64 ulps), or None."""
    t = (angle - target.mean_anomaly_0) / target.mean_motion
    candidates = [t]
    up = down = t
    for _ in range(64):
        up, down = float(np.nextafter(up, np.inf)), float(np.nextafter(down, -np.inf))
        candidates += [up, down]
    for candidate in candidates:
        if target.mean_anomaly_0 + target.mean_motion * candidate == angle:
            return candidate
    return None


def test_states_at_many_reduces_the_angle_as_math_remainder_does_at_ties():
    # Starting at apoapsis, M0 = pi exactly; M = 3 pi and 7 pi are ties that math.remainder
    # rounds to -pi (odd quotient), M = pi itself (t = 0) to +pi.
    target = KeplerTarget([1.5, 0.0, 0.0], [0.0, 0.7, 0.05])
    assert target.mean_anomaly_0 == math.pi
    times = [0.0]
    for k in (3, 7):
        t = _time_of_mean_anomaly(target, k * math.pi)
        assert t is not None
        assert math.remainder(target.mean_anomaly_0 + target.mean_motion * t, 2 * math.pi) < 0
        times.append(t)
    times.append(1.25)  # and one that is not a tie
    positions, velocities = target.states_at_many(np.array(times))
    for t, r_many, v_many in zip(times, positions, velocities, strict=True):
        r, v = target.state_at(t)
        np.testing.assert_array_equal(r_many, r)
        np.testing.assert_array_equal(v_many, v)
    errors_r, errors_v = target.errors_many(np.zeros((6, len(times))), np.array(times))
    for k, t in enumerate(times):
        assert (errors_r[k], errors_v[k]) == target.errors([0.0] * 6, t)


@pytest.mark.parametrize("e", [0.5, 0.95, 0.99, 0.9999])
def test_a_high_eccentricity_target_keeps_keplers_time_law(e):
    # Periapsis r = 1 at t = 0 (mu = 1): v = sqrt(1 + e), a = 1 / (1 - e), n = a^-1.5, M0 = 0.
    target = KeplerTarget([1.0, 0.0, 0.0], [0.0, math.sqrt(1.0 + e), 0.0])
    a = 1.0 / (1.0 - e)
    n = a**-1.5
    # A whole orbit, and mean anomalies near 0, where Newton's method is worst conditioned.
    times = np.concatenate(
        [np.linspace(-math.pi / n, math.pi / n, 201), np.linspace(-0.01 / n, 0.01 / n, 101)]
    )
    positions, velocities = target.states_at_many(times)
    for t, r_many, v_many in zip(times, positions, velocities, strict=True):
        r, v = target.state_at(float(t))
        np.testing.assert_array_equal(r_many, r)
        np.testing.assert_array_equal(v_many, v)
        # The eccentric anomaly of the state: r = a (1 - e cos E), r . v = sqrt(a) e sin E.
        big_e = math.atan2(float(r @ v) / (e * math.sqrt(a)), (1.0 - np.linalg.norm(r) / a) / e)
        mean = big_e - e * math.sin(big_e)
        assert math.remainder(mean - n * t, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
