"""Tests for the mutants that survived the measured mutation runs of the physics core
(``dynamics.py``, ``envs/control_modes.py``, ``envs/events.py``, ``astro.py``, the uncertainty
wrappers; docs/mutation.md), after ``tests/test_mutation_gaps_core.py``.

Expected values are computed here from the module docs or from independent sources (numpy
formulas, textbook values, conserved quantities), never read back from the code under test.
"""

from __future__ import annotations

import math

import gymnasium as gym
import heyoka as hy
import lamberthub
import numpy as np
import pytest

from spacegc_envs.astro import (
    LambertDegenerateError,
    inertial_to_rotating,
    jacobi_integral,
    lambert_delta_v,
    lambert_delta_v_both_senses,
    orbital_energy,
    propagate_kepler,
    propagate_kepler_many,
    rotating_to_inertial,
    solve_lambert,
)
from spacegc_envs.dynamics import NonDimensionalConstants, make_integrator, state_variables
from spacegc_envs.wrappers._common import set_actuator_fault


def textbook_rhs(omega, c_t, c_m, state, throttle, direction):
    """The dynamics module doc's equations, with numpy cross products."""
    r, v = np.asarray(state[:3]), np.asarray(state[3:6])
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


# -- dynamics.make_integrator ---------------------------------------------------------------------


@pytest.mark.parametrize("given", ["throttle", "direction"])
def test_make_integrator_with_half_a_control_is_zero_order_hold(given):
    # The control is zero-order hold unless both the throttle and the direction are given.
    constants = NonDimensionalConstants(0.3, 0.02, 0.01)
    if given == "throttle":
        ta = make_integrator(constants, throttle=hy.expression(0.5))
    else:
        ta = make_integrator(constants, direction=tuple(hy.expression(c) for c in (0, 0, 1.0)))
    assert len(ta.pars) == 4
    state = [1.5, 0.2, -0.1, 0.1, 0.7, 0.05, 0.8]
    pars = [0.6, 0.0, 1.0, 0.0]
    rhs = hy.cfunc([f for _, f in ta.sys], state_variables(7))
    np.testing.assert_allclose(
        rhs(state, pars=pars),
        textbook_rhs(0.3, 0.02, 0.01, state, 0.6, [0.0, 1.0, 0.0]),
        rtol=1e-13,
    )


@pytest.mark.parametrize("compact_mode", [False, True])
def test_batch_integrator_compact_mode_is_passed_on(compact_mode):
    constants = NonDimensionalConstants(0.0, 0.02, None)
    ta = make_integrator(constants, batch_size=2, compact_mode=compact_mode)
    assert type(ta).__name__ == "taylor_adaptive_batch_dbl"
    assert ta.compact_mode is compact_mode


# -- astro: Kepler propagation on the hyperbolic (perifocal) path ----------------------------------


def two_body_reference(r0, v0, dt, mu):
    """The state after ``dt`` from heyoka's Taylor integrator (tol = eps, high accuracy)."""
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    k = -hy.par[0] * hy.sum([x * x, y * y, z * z]) ** -1.5
    ta = hy.taylor_adaptive(
        [(x, vx), (y, vy), (z, vz), (vx, k * x), (vy, k * y), (vz, k * z)],
        [*r0, *v0],
        pars=[mu],
        high_accuracy=True,
    )
    ta.propagate_until(dt)
    return ta.state[:3].copy(), ta.state[3:].copy()


def time_to_periapsis(r0, v0, mu):
    """From the hyperbolic Kepler equation: N = e sinh H - H = sqrt(mu / (-a)^3) (t - t_p),
    with cosh H = (1 + r / (-a)) / e and sinh H of the sign of r . v."""
    r0, v0 = np.asarray(r0), np.asarray(v0)
    r = np.linalg.norm(r0)
    a = 1.0 / (2.0 / r - v0 @ v0 / mu)  # negative
    e = np.linalg.norm(((v0 @ v0 - mu / r) * r0 - (r0 @ v0) * v0) / mu)
    h = math.copysign(math.acosh((1.0 - r / a) / e), r0 @ v0)
    return -(e * math.sinh(h) - h) / math.sqrt(mu / (-a) ** 3)


@pytest.mark.parametrize(
    ("r0", "v0", "dt", "mu", "rtol"),
    [
        # Fast, nearly radial hyperbolic flyby with |h| = 1 exactly (20 * 0.05 rounds to 1.0).
        ((20.0, 0.0, 0.0), (-3.0, 0.05, 0.0), 12.0, 1.0, 1e-14),
        # The same kind of flyby in SI units (mu of the Earth): the semi-latus rectum is h^2 / mu.
        ((7e6, 1e5, 0.0), (2e4, 300.0, 0.0), 2000.0, 3.986004418e14, 1e-14),
        # Nearly radial and nearly parabolic (v^2 = (2 / r)(1 + 1e-8)): through periapsis the
        # hyperbolic Kepler equation is ill-conditioned and universal variables are used.
        ((10.0, 0.0, 0.0), (-math.sqrt(0.2 * (1 + 1e-8) - 0.03**2), 0.03, 0.0), 20.0, 1.0, 1e-12),
        # Far out (hyperbolic mean anomaly 2.7e10): the first Laguerre step is already tiny.
        ((20.0, 0.0, 0.0), (-3.0, 0.05, 0.0), 1e9, 1.0, 1e-14),
        # 1e-9 after periapsis, where sinh H is 1e-8: the iteration must still converge.
        ((20.0, 0.0, 0.0), (-3.0, 0.05, 0.0), "periapsis + 1e-9", 1.0, 1e-12),
        # Nearly radial flybys of the Earth out of every coordinate plane (SI): the
        # eccentricity vector's z component and Laguerre's iteration to its rounding floor.
        (
            (-136344089.48573884, 118721602.96527344, -243433292.7421851),
            (1058.3322740562512, -1127.8508882491337, 1978.4745467923735),
            -118225.94840283248,
            3.986004418e14,
            1e-14,
        ),
        (
            (-136344089.48573884, 118721602.96527344, -243433292.7421851),
            (1058.3322740562512, -1127.8508882491337, 1978.4745467923735),
            97704.27259990628,
            3.986004418e14,
            1e-14,
        ),
        (
            (-111404622.1260923, 30730741.136657488, 10761323.180885851),
            (19138.61315618268, -5280.668447919518, -1888.9839282926912),
            5623.960264792853,
            3.986004418e14,
            5e-13,
        ),
        (
            (-156793227.93708125, -857559.7051335647, -99955846.55652474),
            (15142.986490121519, -99.31670358433198, 9692.353562080687),
            13502.199352983802,
            3.986004418e14,
            2e-13,
        ),
    ],
)
def test_near_radial_hyperbolic_arcs_match_a_taylor_integration(r0, v0, dt, mu, rtol):
    if dt == "periapsis + 1e-9":
        dt = time_to_periapsis(r0, v0, mu) + 1e-9
    want_r, want_v = two_body_reference(r0, v0, dt, mu)
    r, v = propagate_kepler(r0, v0, dt, mu)
    assert np.max(np.abs(r - want_r)) <= rtol * np.linalg.norm(want_r)
    assert np.max(np.abs(v - want_v)) <= rtol * np.linalg.norm(want_v)


# -- astro: frame changes and integrals keep float64 for any input dtype ---------------------------


def rotation_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("dtype", [np.int64, np.float32])
def test_frame_changes_of_integer_and_float32_arrays_are_float64(dtype):
    # The module doc: r = R(wt) r_rot, v = R(wt)(v_rot + W x r_rot); its inverse.
    omega = 0.37
    r = np.array([[3, -2, 1], [1, 4, -5]]).astype(dtype)
    v = np.array([[-1, 2, 2], [3, 0, -1]]).astype(dtype)
    t = np.array([0.5, -2.25]).astype(np.float32 if dtype is np.float32 else np.int64)
    r64, v64, t64 = r.astype(np.float64), v.astype(np.float64), t.astype(np.float64)
    w = np.array([0.0, 0.0, omega])
    want_r = np.stack([rotation_z(omega * t64[i]) @ r64[i] for i in range(2)])
    want_v = np.stack(
        [rotation_z(omega * t64[i]) @ (v64[i] + np.cross(w, r64[i])) for i in range(2)]
    )
    got_r, got_v = rotating_to_inertial(r, v, t, omega)
    assert got_r.dtype == np.float64 and got_v.dtype == np.float64
    np.testing.assert_allclose(got_r, want_r, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(got_v, want_v, rtol=1e-15, atol=1e-15)
    # The inverse, from integer / float32 inertial states.
    back_r, back_v = inertial_to_rotating(r, v, t, omega)
    want_br = np.stack([rotation_z(-omega * t64[i]) @ r64[i] for i in range(2)])
    want_bv = np.stack(
        [rotation_z(-omega * t64[i]) @ v64[i] - np.cross(w, want_br[i]) for i in range(2)]
    )
    assert back_r.dtype == np.float64 and back_v.dtype == np.float64
    np.testing.assert_allclose(back_r, want_br, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(back_v, want_bv, rtol=1e-15, atol=1e-15)


def test_integrals_of_float32_states_are_computed_in_float64():
    r = np.array([1.1, -0.3, 0.2], dtype=np.float32)
    v = np.array([0.1, 0.9, -0.05], dtype=np.float32)
    r64, v64 = r.astype(np.float64), v.astype(np.float64)
    mu, omega = 1.0, 0.37
    energy = 0.5 * (v64 @ v64) - mu / math.sqrt(r64 @ r64)
    jacobi = energy - 0.5 * omega**2 * (r64[0] ** 2 + r64[1] ** 2)
    assert orbital_energy(r, v, mu) == pytest.approx(energy, rel=1e-15)
    assert jacobi_integral(r, v, mu, omega) == pytest.approx(jacobi, rel=1e-15)


# -- astro.lambert_delta_v -------------------------------------------------------------------------


def test_lambert_delta_v_takes_the_cheaper_sense_of_lamberthubs_two_arcs():
    # lamberthub's Izzo solver (an independent implementation) gives both senses of motion;
    # without a plane_normal the cheaper total dv1 + dv2 is returned, as a pair.
    rng = np.random.default_rng(3)
    discriminating = 0
    for _ in range(30):
        r1, r2, v1, v2 = (rng.normal(size=3) for _ in range(4))
        tof = 10 ** rng.uniform(-0.5, 0.8)
        costs = []
        for prograde in (True, False):
            w1, w2 = lamberthub.izzo2015(
                1.0, r1, r2, tof, prograde=prograde, rtol=1e-14, atol=1e-14, maxiter=200
            )
            costs.append((np.linalg.norm(w1 - v1), np.linalg.norm(v2 - w2)))
        a, b = costs
        want = a if a[0] + a[1] <= b[0] + b[1] else b
        np.testing.assert_allclose(lambert_delta_v(r1, v1, r2, v2, tof, 1.0), want, rtol=1e-9)
        # Cases where ranking by one component alone would choose the other arc.
        other = b if want is a else a
        discriminating += (2 * want[1] > other[0] + other[1]) or (2 * want[0] > sum(other))
    assert discriminating >= 3


def test_lambert_delta_v_with_a_plane_normal_names_its_inputs():
    r1, r2 = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    with pytest.raises(ValueError) as excinfo:
        lambert_delta_v(r1, (1.0, 2.0), r2, (0.0, 0.0, 0.0), 1.0, 1.0, plane_normal=(0, 0, 1.0))
    assert str(excinfo.value) == "v1 must be a 3-vector, got (1.0, 2.0)"
    with pytest.raises(ValueError) as excinfo:
        lambert_delta_v(r1, (0.0, 0.0, 0.0), r2, (1.0,), 1.0, 1.0, plane_normal=(0, 0, 1.0))
    assert str(excinfo.value) == "v2 must be a 3-vector, got (1.0,)"
    # A plane_normal in the transfer plane (here the x-y plane) leaves the sense undefined,
    # and the message names plane_normal, not the prograde flag.
    with pytest.raises(LambertDegenerateError) as excinfo:
        lambert_delta_v(r1, (0, 1.0, 0), r2, (-1.0, 0, 0), 1.0, 1.0, plane_normal=(1.0, 1.0, 0))
    assert str(excinfo.value).startswith("plane_normal lies in the transfer plane")


# -- astro.propagate_kepler_many: which propagator takes which orbit --------------------------------


def heyoka_lagrange_propagation(r0, v0, dts, mu):
    """heyoka's Lagrange (F and G) propagator, compiled here (the module doc: ellipses with
    e < 0.8 go through it)."""
    variables = hy.make_vars("x0", "y0", "z0", "u0", "v0", "w0", "tm", "k")
    position, velocity = hy.model.lagrange_prop(
        pos0=variables[:3], vel0=variables[3:6], mu=variables[7], tm=variables[6]
    )
    function = hy.cfunc(position + velocity, variables)
    inputs = np.empty((8, len(dts)))
    inputs[:6] = np.array([*r0, *v0])[:, None]
    inputs[6] = dts
    inputs[7] = mu
    out = function(inputs)
    return out[:3].T, out[3:].T


def eccentricity(r0, v0, mu):
    r0, v0 = np.asarray(r0), np.asarray(v0)
    e = ((v0 @ v0 - mu / np.linalg.norm(r0)) * r0 - (r0 @ v0) * v0) / mu
    return float(np.linalg.norm(e))


ELLIPSES_BELOW_0_8 = [
    # |r0| = 1 exactly, a = 2.1 (1 / a below 1).
    ((1.0, 0.0, 0.0), (0.0, 1.2, 0.3), [0.7, -2.5, 9.0], 1.0),
    # Apoapsis inside |r0| = 1 (2 |r0| < v^2 although bound).
    ((0.5, 0.0, 0.0), (0.0, 1.2, 0.0), [0.3, 4.0], 1.0),
    # In the x-y plane (vz = 0), vy below 1.
    ((2.2, 0.0, 0.0), (0.1, 0.6, 0.0), [1.0, -3.0, 11.0], 1.0),
    # A low Earth orbit out of every coordinate plane, in SI units.
    ((6.1e6, -2.3e6, 1.4e6), (2.1e3, 6.9e3, 3.3e3), [600.0, -4000.0, 20000.0], 3.986004418e14),
]


@pytest.mark.parametrize(("r0", "v0", "dts", "mu"), ELLIPSES_BELOW_0_8)
def test_ellipses_below_e_0_8_go_through_heyokas_lagrange_propagator(r0, v0, dts, mu):
    assert eccentricity(r0, v0, mu) < 0.8
    want_r, want_v = heyoka_lagrange_propagation(r0, v0, dts, mu)
    got_r, got_v = propagate_kepler_many(r0, v0, dts, mu)
    np.testing.assert_array_equal(got_r, want_r)
    np.testing.assert_array_equal(got_v, want_v)
    # Two times are enough for the compiled path (one time is the scalar path's).
    got_r, got_v = propagate_kepler_many(r0, v0, dts[:2], mu)
    np.testing.assert_array_equal(got_r, want_r[:2])
    np.testing.assert_array_equal(got_v, want_v[:2])


@pytest.mark.parametrize(
    ("r0", "v0", "mu"),
    [
        ((1.0, 0.0, 0.0), (0.0, 1.36, 0.0), 1.0),  # e = 0.8496
        ((1.0, 0.2, 0.1), (0.3, 1.5, -0.2), 1.0),  # hyperbolic
        ((6.1e6, -2.3e6, 1.4e6), (3.1e3, 9.9e3, 4.3e3), 3.986004418e14),  # e = 0.97
    ],
)
def test_other_orbits_take_the_scalar_path_time_by_time(r0, v0, mu):
    assert eccentricity(r0, v0, mu) >= 0.8
    dts = [0.5, -0.25, 2.0] if mu == 1.0 else [600.0, -900.0, 3000.0]
    got_r, got_v = propagate_kepler_many(r0, v0, dts, mu)
    for i, dt in enumerate(dts):
        want_r, want_v = propagate_kepler(r0, v0, dt, mu)
        np.testing.assert_array_equal(got_r[i], want_r)
        np.testing.assert_array_equal(got_v[i], want_v)


# -- astro.lambert_delta_v_both_senses -------------------------------------------------------------

# Quarter arcs of circular orbits (mu = 1, |r| = 1): (r1, v1, r2, v2) with tof = pi / 2, in
# planes normal to each axis, so that r1, r2 and r1 x r2 lie along the coordinate axes.
QUARTER_ARCS = [
    ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),  # y-z plane, h = +x
    ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (-1.0, 0.0, 0.0)),  # x-z plane, h = -y
    ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # x-y, h = +z
    ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, -1.0, 0.0), (-1.0, 0.0, 0.0)),  # x-y, h = -z
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)),  # x-y, h = +z
]


@pytest.mark.parametrize(("r1", "v1", "r2", "v2"), QUARTER_ARCS)
def test_both_senses_of_a_circular_quarter_arc(r1, v1, r2, v2):
    # The sense of r1 x r2 is the circular coast itself (no impulse); the other sense needs some.
    coast, other = lambert_delta_v_both_senses(r1, v1, r2, v2, math.pi / 2, 1.0)
    assert coast[0] < 1e-12 and coast[1] < 1e-12
    assert other[0] > 0.5 and other[1] > 0.5
    assert lambert_delta_v(r1, v1, r2, v2, math.pi / 2, 1.0) == coast


def test_both_senses_name_their_bad_inputs():
    r1, v1, r2, v2 = QUARTER_ARCS[0]
    for args, message in [
        ((r1, (1.0, 2.0), r2, v2), "v1 must be a 3-vector, got (1.0, 2.0)"),
        ((r1, v1, r2, (1.0,)), "v2 must be a 3-vector, got (1.0,)"),
        (((0.0, 0.0, 0.0), v1, r2, v2), "r1 must be non-zero"),
        ((r1, v1, (0.0, 0.0, 0.0), v2), "r2 must be non-zero"),
    ]:
        with pytest.raises(ValueError) as excinfo:
            lambert_delta_v_both_senses(*args, math.pi / 2, 1.0)
        assert type(excinfo.value) is ValueError
        assert str(excinfo.value) == message


# -- wrappers._common.set_actuator_fault -----------------------------------------------------------


class ActuatorRecorder(gym.Env):
    """A stand-in with the SpaceGC environment's ``set_actuator_error`` keywords and defaults."""

    def __init__(self):
        self.actuator = []

    def set_actuator_error(self, *, engine_on=True, thrust_error=(0.0, 0.0, 0.0)):
        self.actuator.append((engine_on, tuple(thrust_error)))


def test_float32_thrust_errors_of_two_wrappers_add_up_in_float64():
    base = ActuatorRecorder()
    first, second = gym.Wrapper(base), gym.Wrapper(base)
    a = np.array([0.1, -0.2, 0.3], dtype=np.float32)
    b = np.array([1e-8, 0.7, -0.05], dtype=np.float32)
    set_actuator_fault(first, thrust_error=a)
    set_actuator_fault(second, thrust_error=b)
    # The sum of the two float32 vectors' values, in float64 (in float32 0.1 + 1e-8 rounds).
    want = tuple(float(x) + float(y) for x, y in zip(a, b, strict=True))
    assert base.actuator[-1] == (True, want)
    assert want[0] != float(a[0] + b[0])


@pytest.mark.parametrize("scale", [1e-4, 1e4])
@pytest.mark.parametrize(("r1", "v1", "r2", "v2"), QUARTER_ARCS)
def test_both_senses_at_any_length_scale(r1, v1, r2, v2, scale):
    # Kepler's problem is scale-free: lengths x s, mu x s^3, times unchanged, speeds x s.
    s = scale
    coast, other = lambert_delta_v_both_senses(
        np.multiply(r1, s), np.multiply(v1, s), np.multiply(r2, s), np.multiply(v2, s),
        math.pi / 2, s**3,
    )  # fmt: skip
    assert coast[0] < 1e-12 * s and coast[1] < 1e-12 * s
    assert other[0] > 0.5 * s and other[1] > 0.5 * s


def test_both_senses_of_a_short_arc_out_of_the_x_y_plane_at_a_small_scale():
    # 1e-3 rad of a circular orbit of radius 1e-4 in the y-z plane (mu = 1e-12: angular rate
    # 1), far from collinear although |r1 x r2| is only 1e-11.
    s, angle = 1e-4, 1e-3
    r1, v1 = (0.0, s, 0.0), (0.0, 0.0, s)
    r2 = (0.0, s * math.cos(angle), s * math.sin(angle))
    v2 = (0.0, -s * math.sin(angle), s * math.cos(angle))
    coast, other = lambert_delta_v_both_senses(r1, v1, r2, v2, angle, s**3)
    assert coast[0] < 1e-10 * s and coast[1] < 1e-10 * s
    assert other[0] > s and other[1] > s


# Collinear r1, r2 (the module doc: without a plane_normal the candidate planes are normal to
# +-z, or, when r1 is along z, to +-(r1 x v1)). Half arcs of circular orbits (tof = pi |r|^1.5):
# the coast's plane costs (0, 0), the opposite sense 2 |v| at each end.
HALF = math.pi
COLLINEAR_CASES = [
    # Along x, the plane normal to +z; v1 with a z component the x-y arcs must cancel.
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.5), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), HALF,
     ((0.5, 0.0), (math.sqrt(4.25), 2.0))),
    # Along y, the same.
    ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.5), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0), HALF,
     ((0.5, 0.0), (math.sqrt(4.25), 2.0))),
    # Along z: the plane normal to r1 x v1 = +x, or +y.
    ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0), HALF,
     ((0.0, 0.0), (2.0, 2.0))),
    ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, 0.0), HALF,
     ((0.0, 0.0), (2.0, 2.0))),
    # Within 5e-9 rad of z (|r1| = 100): still "along z", so the plane normal to r1 x v1.
    ((5e-7, 0.0, 100.0), (0.0, 0.1, 0.0), (-5e-7, 0.0, -100.0), (0.0, -0.1, 0.0), 1000 * HALF,
     ((0.0, 0.0), (0.2, 0.2))),
]  # fmt: skip


@pytest.mark.parametrize(("r1", "v1", "r2", "v2", "tof", "want"), COLLINEAR_CASES)
def test_both_senses_of_collinear_positions(r1, v1, r2, v2, tof, want):
    got = lambert_delta_v_both_senses(r1, v1, r2, v2, tof, 1.0)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_collinear_along_z_with_a_radial_v1_has_no_plane():
    with pytest.raises(LambertDegenerateError) as excinfo:
        lambert_delta_v_both_senses((0, 0, 1.0), (0, 0, 0.3), (0, 0, -2.0), (0, 0, 0), 1.0, 1.0)
    assert str(excinfo.value) == "r1, r2 collinear along z and v1 radial: pass plane_normal"


# -- astro: the number of multi-revolution Lambert families (the n-revolution minimum time) --------


def lancaster_minimum_time_of_flight(r1, r2, mu, revolutions):
    """The smallest time of flight of the ``revolutions``-revolution family, from Lancaster's
    non-dimensional time of flight as Izzo (2015, eq. 18) writes it, minimised by scipy:
    T(x) = ((psi + M pi) / sqrt(1 - x^2) - x + lambda y) / (1 - x^2), y = sqrt(1 - lambda^2
    (1 - x^2)), cos psi = x y + lambda (1 - x^2); time = T / sqrt(2 mu / s^3)."""
    from scipy.optimize import minimize_scalar

    r1, r2 = np.asarray(r1), np.asarray(r2)
    c = np.linalg.norm(r2 - r1)
    s = 0.5 * (np.linalg.norm(r1) + np.linalg.norm(r2) + c)
    lam = math.sqrt(1.0 - c / s) * (1.0 if np.cross(r1, r2)[2] >= 0 else -1.0)

    def time(x):
        y = math.sqrt(1.0 - lam**2 * (1.0 - x * x))
        psi = math.acos(x * y + lam * (1.0 - x * x))
        return ((psi + revolutions * math.pi) / math.sqrt(1.0 - x * x) - x + lam * y) / (1 - x * x)

    best = minimize_scalar(time, bounds=(-0.999, 0.999), method="bounded", options={"xatol": 1e-12})
    return best.fun / math.sqrt(2.0 * mu / s**3)


@pytest.mark.parametrize("revolutions", [1, 2])
@pytest.mark.parametrize(
    ("r1", "r2"),
    [((1.0, 0.0, 0.0), (0.0, 1.5, 0.0)), ((1.0, 0.0, 0.0), (-0.5, 0.3, 0.0)),
     ((1.0, 0.2, 0.0), (1.2, 0.9, 0.1))],
)  # fmt: skip
def test_multi_revolution_families_exist_from_their_minimum_time_on(r1, r2, revolutions):
    # Just above the family's minimum time it has two arcs (left and right branch); just below,
    # none: the solver returns 2 M + 1 arcs, then 2 M - 1.
    t_min = lancaster_minimum_time_of_flight(r1, r2, 1.0, revolutions)
    above = solve_lambert(r1, r2, t_min * (1 + 1e-6), 1.0, max_revolutions=revolutions)
    below = solve_lambert(r1, r2, t_min * (1 - 1e-6), 1.0, max_revolutions=revolutions)
    assert len(above) == 2 * revolutions + 1
    assert len(below) == 2 * revolutions - 1


def test_propagate_kepler_many_from_the_centre_is_refused():
    with pytest.raises(ValueError) as excinfo:
        propagate_kepler_many((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), [1.0, 2.0], 1.0)
    assert type(excinfo.value) is ValueError
    assert str(excinfo.value) == "r0 must be non-zero"
