"""Tests for the mutants of ``spacegc_envs/astro.py`` left by the measured mutation runs
(docs/mutation.md, issue 16): the safety paths of the universal Kepler solver (``_kepler_chi``)
and the Lambert solver (Izzo 2015: ``_lambert``, ``_householder``, ``_tof``, ``_dtdx``,
``_hyp2f1b``, ``_x_minus_sin``, ``solve_lambert``).

Expected values come from closed forms written out here (the hyperbolic and the rectilinear Kepler
equations, Lagrange's and Lancaster's times of flight, series of textbook functions), from
lamberthub's Izzo and Gooding solvers, or from conserved quantities; never from the code under
test.
"""

from __future__ import annotations

import functools
import math
import re

import lamberthub
import numpy as np
import pytest

from spacegc_envs.astro import LambertDegenerateError, propagate_kepler, solve_lambert

# -- _kepler_chi: the overflow handler -------------------------------------------------------------


def _hyperbola_from_periapsis(q, vp, dt, mu=1.0):
    """State at ``dt`` on the hyperbola with periapsis (q, 0, 0), velocity (0, vp, 0) there, from
    the hyperbolic Kepler equation e sinh H - H = sqrt(mu / |a|^3) dt (Battin ch. 4)."""
    alpha = 2.0 / q - vp * vp / mu
    a = -1.0 / alpha
    e = q * vp * vp / mu - 1.0
    n = math.sqrt(mu / a**3) * dt
    h = math.asinh(n / e)
    for _ in range(100):  # Newton: far from periapsis the function is convex and well scaled
        step = (e * math.sinh(h) - h - n) / (e * math.cosh(h) - 1.0)
        h -= step
        if abs(step) <= 1e-16 * abs(h):
            break
    b = a * math.sqrt(e * e - 1.0)
    r = np.array([a * (e - math.cosh(h)), b * math.sinh(h), 0.0])
    k = math.sqrt(mu * a) / (a * (e * math.cosh(h) - 1.0))
    v = np.array([-k * math.sinh(h), k * math.sqrt(e * e - 1.0) * math.cosh(h), 0.0])
    return r, v


@pytest.mark.parametrize(
    ("excess", "dt"),
    [(3e-7, 1e18), (3e-7, -1e18), (3e-7, 1e20), (1e-7, 1e20)],
)
def test_near_parabolic_hyperbola_far_out_matches_the_hyperbolic_kepler_equation(excess, dt):
    # v^2 = 2 / q + excess: alpha r0 = -excess is in the near-parabolic starter's range, whose cubic
    # (Barker-like) guess lies far beyond the root for such long times: sinh overflows there, and
    # the overflow handler must shrink the bracket back (in both time directions).
    vp = math.sqrt(2.0 + excess)
    r, v = propagate_kepler([1.0, 0.0, 0.0], [0.0, vp, 0.0], dt, 1.0)
    r_want, v_want = _hyperbola_from_periapsis(1.0, vp, dt)
    np.testing.assert_allclose(r, r_want, rtol=1e-12, atol=1e-12 * np.linalg.norm(r_want))
    np.testing.assert_allclose(v, v_want, rtol=1e-12, atol=1e-12 * np.linalg.norm(v_want))


# -- _kepler_chi: the bracket-collapse fallback after 100 iterations -------------------------------


def _rectilinear_radius_and_radial_speed(r0, vr0, dt, mu=1.0):
    """Radius and radial speed at ``dt`` on the rectilinear hyperbola (h = 0) through (r0, vr0):
    r = A (cosh H - 1), sqrt(mu / A^3) (t - t_p) = sinh H - H, A = mu / (2 E)."""
    energy = 0.5 * vr0 * vr0 - mu / r0
    a = mu / (2.0 * energy)
    h0 = math.copysign(math.acosh(r0 / a + 1.0), vr0)
    m = math.sinh(h0) - h0 + math.sqrt(mu / a**3) * dt
    h = math.asinh(m)
    for _ in range(100):
        step = (math.sinh(h) - h - m) / (math.cosh(h) - 1.0)
        h -= step
        if abs(step) <= 1e-16 * abs(h):
            break
    r = a * (math.cosh(h) - 1.0)
    return r, math.copysign(math.sqrt(2.0 * (energy + mu / r)), h)


@pytest.mark.parametrize(
    ("x0", "vx0", "vy0", "dt"),
    [
        (4.0, -650.0, -1e-8, 75000.0),
        (1.6, -724.0, -1e-5, 30.0),
        (2.4, -794.0, 6e-6, 21000.0),
        (4.75, 378.0, 4e-7, -400000.0),
        (0.6, 1218.0, -1.5e-5, -96.0),
    ],
)
def test_nearly_rectilinear_hyperbolas_through_the_centre_turn_back(x0, vx0, vy0, dt):
    # Fast, almost radial arcs through (nearly) the centre: |h| <= 1e-5, periapsis ~1e-15 and
    # e^2 - 1 too small for the perifocal path, so the universal Kepler iteration meets rounding
    # noise and ends in its bracket-collapse fallback. The body swings round the centre by ~180 deg
    # (2 asin(1 / e)) and leaves along +x; radius and radial speed are those of the rectilinear
    # Kepler equation.
    r, v = propagate_kepler([x0, 0.0, 0.0], [vx0, vy0, 0.0], dt, 1.0)
    rn = float(np.linalg.norm(r))
    r_want, vr_want = _rectilinear_radius_and_radial_speed(x0, vx0, dt)
    assert rn == pytest.approx(r_want, rel=1e-12)
    assert float(np.dot(r, v)) / rn == pytest.approx(vr_want, rel=1e-12)
    assert r[0] / rn > 0.99


# -- _kepler_chi: Newton on log F far beyond the root of a hyperbola, and its bisection ------------


def _hyperbolic_kepler_state(r0, v0, dt, mu):
    """The state after ``dt`` on the hyperbola through (r0, v0), from its elements and the
    hyperbolic Kepler equation e sinh H - H = sqrt(mu / |a|^3) (t - t_p) (Battin ch. 4): numpy
    cross products, Newton's method on H, nothing of the code under test."""
    r0, v0 = np.asarray(r0, dtype=float), np.asarray(v0, dtype=float)
    r = np.linalg.norm(r0)
    h = np.cross(r0, v0)
    a = -1.0 / (2.0 / r - v0 @ v0 / mu)  # |a|
    root = math.sqrt(h @ h / mu / a)  # sqrt(e^2 - 1) = sqrt(p / |a|): no cancellation near e = 1
    e = math.sqrt(1.0 + root * root)
    e_vec = np.cross(v0, h) / mu - r0 / r
    p_hat = e_vec / np.linalg.norm(e_vec)
    q_hat = np.cross(h, p_hat) / np.linalg.norm(h)
    h0 = math.asinh((r0 @ v0) / (e * math.sqrt(mu * a)))  # e sinh H = r . v / sqrt(mu |a|)
    n = e * math.sinh(h0) - h0 + math.sqrt(mu / a**3) * dt
    hh = math.asinh(n / e)
    for _ in range(200):
        step = (e * math.sinh(hh) - hh - n) / (e * math.cosh(hh) - 1.0)
        hh -= step
        if abs(step) <= 1e-16 * max(1.0, abs(hh)):
            break
    r_out = a * (e - math.cosh(hh)) * p_hat + a * root * math.sinh(hh) * q_hat
    k = math.sqrt(mu * a) / (a * (e * math.cosh(hh) - 1.0))
    v_out = -k * math.sinh(hh) * p_hat + k * root * math.cosh(hh) * q_hat
    return r_out, v_out


@pytest.mark.parametrize(
    ("r0", "v0", "dt"),
    [
        # e = 1.91 and 3.33 (canonical units), long arcs: the convergence test must stop at a
        # relative step of 1e-15 (measured 8e-16 from the closed form; 6e-13 when it stops early).
        (
            (0.23083203998504806, -1.7110465061610396, 0.0),
            (0.673035648998719, 1.390063366606274, 0.0),
            -33121.96333866405,
        ),
        (
            (1.5700314689872028, 0.6745253943883766, 0.0),
            (-0.1498098241801136, 1.6138987599049959, 0.0),
            25340.615963288426,
        ),
    ],
)
def test_hyperbolic_arcs_match_the_hyperbolic_kepler_equation(r0, v0, dt):
    want_r, want_v = _hyperbolic_kepler_state(r0, v0, dt, 1.0)
    r, v = propagate_kepler(r0, v0, dt, 1.0)
    assert np.max(np.abs(r - want_r)) <= 1e-14 * np.linalg.norm(want_r)
    assert np.max(np.abs(v - want_v)) <= 1e-14 * np.linalg.norm(want_v)


@functools.lru_cache(maxsize=1)
def _two_body_integrator():
    import heyoka as hy

    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    k = -hy.par[0] * hy.sum([x * x, y * y, z * z]) ** -1.5
    return hy.taylor_adaptive(
        [(x, vx), (y, vy), (z, vz), (vx, k * x), (vy, k * y), (vz, k * z)],
        [0.0] * 6,
        pars=[1.0],
        high_accuracy=True,
        compact_mode=True,  # compiles in a fraction of the default's time; one per module
    )


def _taylor_two_body(r0, v0, dt, mu):
    """The state after ``dt`` from heyoka's Taylor integrator (tol = eps, high accuracy)."""
    ta = _two_body_integrator()
    ta.time = 0.0
    ta.state[:] = [*r0, *v0]
    ta.pars[0] = mu
    ta.propagate_until(dt)
    return ta.state[:3].copy(), ta.state[3:].copy()


@pytest.mark.parametrize(
    ("r0", "v0", "dt"),
    [
        # Nearly parabolic Earth flybys (SI, e - 1 = 5.6e-6 and 4.0e-6), where the closed form
        # loses digits: the starter lands far beyond the root, the solver takes Newton steps on
        # log F and bisects when one leaves the bracket (measured 3e-16 from heyoka; 4e-12 and
        # 6e-12 with the bisection point moved out of the bracket).
        (
            (-2129461.2037356887, 3026019.9486985854, -7937658.867416183),
            (-7640.27032939698, -5589.519212079413, 1188.302012117882),
            16077.192815013492,
        ),
        (
            (-1183110.5783755782, 6487769.636437174, -2374887.3404938327),
            (-8624.351999774472, -4919.428317896146, -3892.8043218688567),
            -13804.418385183148,
        ),
    ],
)
def test_nearly_parabolic_flybys_match_a_taylor_integration(r0, v0, dt):
    mu = 3.986004418e14
    want_r, want_v = _taylor_two_body(r0, v0, dt, mu)
    r, v = propagate_kepler(r0, v0, dt, mu)
    assert np.max(np.abs(r - want_r)) <= 1e-13 * np.linalg.norm(want_r)
    assert np.max(np.abs(v - want_v)) <= 1e-13 * np.linalg.norm(want_v)


# -- Lambert: the errors name the input and the plane hint ----------------------------------------

_SENSE = ": the sense of motion is undefined; pass a plane_normal with a component along r1 x r2"
_NO_PLANE = (
    "r1 and r2 are collinear and the plane hint (plane_normal, or +-z) is parallel to r1: the "
    "transfer plane is undefined"
)


@pytest.mark.parametrize(
    ("r1", "r2", "kwargs", "error", "message"),
    [
        ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), {}, ValueError, "r1 must be non-zero"),
        ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), {}, ValueError, "r2 must be non-zero"),
        # The hint lies in the transfer plane (the x-y plane): the plane normal, or +-z for a
        # transfer plane that contains the z axis.
        (
            (1.0, 0.0, 0.0),
            (0.0, 1.0, 0.0),
            {"plane_normal": (1.0, 1.0, 0.0)},
            LambertDegenerateError,
            "plane_normal lies in the transfer plane" + _SENSE,
        ),
        (
            (1.0, 0.0, 0.0),
            (0.0, 0.0, 1.0),
            {},
            LambertDegenerateError,
            "the z axis (prograde flag) lies in the transfer plane" + _SENSE,
        ),
        (
            (1.0, 0.0, 0.0),
            (0.0, 0.0, 1.0),
            {"prograde": False},
            LambertDegenerateError,
            "the z axis (prograde flag) lies in the transfer plane" + _SENSE,
        ),
        # Collinear positions and a hint along r1: no plane contains r1 normal to the hint.
        (
            (1.0, 0.0, 0.0),
            (-2.0, 0.0, 0.0),
            {"plane_normal": (3.0, 0.0, 0.0)},
            LambertDegenerateError,
            _NO_PLANE,
        ),
        ((0.0, 0.0, 1.0), (0.0, 0.0, -2.0), {}, LambertDegenerateError, _NO_PLANE),
    ],
)
def test_lambert_errors_name_the_input_and_the_plane_hint(r1, r2, kwargs, error, message):
    with pytest.raises(error, match="^" + re.escape(message) + "$"):
        solve_lambert(r1, r2, 1.0, 1.0, **kwargs)


def test_a_chord_below_1e_15_of_the_semi_perimeter_counts_as_coincident_at_any_scale():
    # SI lengths: s = 7e6 m, chord 2e-9 m < 1e-15 s (a relative test, not an absolute one).
    r1 = (7e6, 0.0, 0.0)
    r2 = (7e6, 2e-9, 0.0)
    with pytest.raises(LambertDegenerateError, match=r"^r1 and r2 coincide \(chord 2e-09\)"):
        solve_lambert(r1, r2, 100.0, 3.986004418e14)


@pytest.mark.parametrize("prograde", [True, False])
def test_collinear_positions_7e_9_rad_from_the_z_axis_have_no_plane(prograde):
    # The hint +-z made orthogonal to r1 has norm sin(7e-9) <= 1e-8: taken as parallel (module
    # doc), whatever the sense asked for.
    r1 = (7e-9, 0.0, 1.0)
    r2 = (-1.4e-8, 0.0, -2.0)
    with pytest.raises(LambertDegenerateError, match="^" + re.escape(_NO_PLANE) + "$"):
        solve_lambert(r1, r2, 1.0, 1.0, prograde=prograde)


# -- Lambert: collinear positions take the plane of the hint made orthogonal to r1 -----------------


@pytest.mark.parametrize(
    ("direction", "kwargs", "hint"),
    [
        ((1.0, 2.0, 2.0), {"plane_normal": (0.3, -0.5, 0.8)}, (0.3, -0.5, 0.8)),
        ((2.0, -1.0, 2.0), {"plane_normal": (-1.0, 0.25, 0.5)}, (-1.0, 0.25, 0.5)),
        ((1.0, 2.0, 2.0), {}, (0.0, 0.0, 1.0)),
        ((-2.0, 1.0, 2.0), {"prograde": False}, (0.0, 0.0, -1.0)),
    ],
)
def test_a_collinear_half_circle_lies_in_the_plane_of_the_hint(direction, kwargs, hint):
    # r2 = -r1 with |r1| = |r2| = R and tof = pi sqrt(R^3 / mu): the circular half orbit, in the
    # plane containing r1 whose normal is the hint's component orthogonal to r1 (module doc).
    # v1 = sqrt(mu / R) n x r1_hat, v2 = -v1. Every r1 here has a component along the hint.
    radius, mu = 1.5, 2.0
    r1_hat = np.array(direction) / np.linalg.norm(direction)
    hint = np.array(hint)
    normal = hint - (hint @ r1_hat) * r1_hat
    normal /= np.linalg.norm(normal)
    ((v1, v2),) = solve_lambert(
        radius * r1_hat, -radius * r1_hat, math.pi * math.sqrt(radius**3 / mu), mu, **kwargs
    )
    want = math.sqrt(mu / radius) * np.cross(normal, r1_hat)
    np.testing.assert_allclose(v1, want, rtol=0, atol=1e-13)
    np.testing.assert_allclose(v2, -want, rtol=0, atol=1e-13)


# -- Lambert: long multi-revolution flights and near-parabolic arcs, against lamberthub ------------


@pytest.mark.parametrize(
    ("r1", "r2", "tof", "prograde", "revolutions"),
    [
        # 90 to 1500 revolutions' worth of time: far from x = 0, the Householder iterations start
        # from Izzo's guesses for each branch, and T(x) comes from the series near x = +-1.
        (
            (-0.2851702689398306, -0.8004966791293763, -0.5271460750262921),
            (0.5698215388591774, -0.1828152925958143, 0.07180631046862022),
            567.598410134971,
            True,
            2,
        ),
        (
            (0.7508448421431989, -0.04650432897222922, 0.6588394117034874),
            (0.035028309598172845, -0.9150616717654574, -0.02767097822228014),
            9374.748607676369,
            False,
            2,
        ),
        (
            (-0.26977648137449145, 0.9554380310762162, 0.11982828910738069),
            (0.9136685371826618, 0.464044659978343, 0.5405422228230549),
            1348.7573609890756,
            True,
            2,
        ),
        (
            (-0.9201992557720917, 0.376099695848204, -0.10854652670342287),
            (0.625368724750319, 0.46073261520637215, 0.7090441044646986),
            2679.096781830438,
            False,
            1,
        ),
        (
            (0.05326546119824543, 0.6380209821961869, 0.7681744703651321),
            (0.44281081805696637, 0.5657687002854908, 0.4605549480680988),
            1335.7573257074628,
            False,
            1,
        ),
        (
            (0.8874090214644323, -0.22770571638141604, 0.40081833210416506),
            (-0.08330907557733899, 0.6704935123639602, -0.06620912265478689),
            6453.8092636633555,
            False,
            1,
        ),
        (
            (0.427720246111115, 0.8120436127048953, -0.3970397488058712),
            (-1.282642476765727, -1.2446937644311957, -0.6774619413449301),
            9867.683093600559,
            False,
            3,
        ),
        (
            (0.4576979556362141, -0.7703497142329063, 0.4439300611444439),
            (-0.011636019119012323, 1.503399736286749, 0.02993361852107126),
            4441.515758941964,
            False,
            3,
        ),
        # Zero-revolution arcs with x near 1 (Lagrange's expression and Battin's series).
        (
            (0.8862978645092818, 0.1399316619062744, 2.589349221921786),
            (-0.0991330961477315, -0.08699396458565845, -1.282395943651018),
            3.885005558252225,
            False,
            0,
        ),
        (
            (-0.2190653527560626, 0.28821117043411204, -0.1308841098763898),
            (0.22319978879731917, 0.7897497199255316, -2.8014459563483913),
            2.5545909411142556,
            True,
            0,
        ),
    ],
)
def test_long_flights_and_arcs_near_x_1_match_lamberthub(r1, r2, tof, prograde, revolutions):
    r1, r2 = np.array(r1), np.array(r2)
    sols = solve_lambert(r1, r2, tof, 1.0, prograde=prograde, max_revolutions=revolutions)
    assert len(sols) == 2 * revolutions + 1  # every family exists at these times of flight
    for i, (v1, v2) in enumerate(sols):
        n = (i + 1) // 2
        w1, w2 = lamberthub.izzo2015(
            1.0, r1, r2, tof, M=n, prograde=prograde, low_path=(i % 2 == 0),
            rtol=1e-14, atol=1e-14, maxiter=200,
        )  # fmt: skip
        scale = max(np.linalg.norm(w1), np.linalg.norm(w2))
        assert np.max(np.abs(v1 - w1)) <= 1e-12 * scale, (i, v1, w1)
        assert np.max(np.abs(v2 - w2)) <= 1e-12 * scale, (i, v2, w2)


# -- _propagate: the energy check of nearly rectilinear arcs through the centre --------------------


@pytest.mark.parametrize(
    ("x0", "vx0", "vy0", "dt"),
    [(2.0, -30.0, 1e-8, 5.0), (2.0, -30.0, 0.0, 5.0), (2.0, -30.0, 1e-9, 0.07)],
)
def test_rectilinear_arcs_through_the_centre_are_returned_when_energy_is_kept(x0, vx0, vy0, dt):
    # |h| <= 2e-8: e^2 - 1 < 1e-10, so neither the perifocal path nor well-conditioned Lagrange
    # coefficients exist; the module doc's energy-consistency check (1e-8) accepts these results.
    # Measured: radius 7e-10 from the rectilinear Kepler equation, energy 2e-9. The line of
    # flight u and the offset w (u . w = 0) have no zero components.
    u, w = np.array([0.48, 0.6, 0.64]), np.array([0.8, 0.0, -0.6])
    r, v = propagate_kepler(x0 * u, vx0 * u + vy0 * w, dt, 1.0)
    rn = float(np.linalg.norm(r))
    r_want, vr_want = _rectilinear_radius_and_radial_speed(x0, vx0, dt)
    assert rn == pytest.approx(r_want, rel=1e-8)
    assert float(np.dot(r, v)) / rn == pytest.approx(vr_want, rel=1e-8)
    energy0 = 0.5 * (vx0 * vx0 + vy0 * vy0) - 1.0 / x0
    assert 0.5 * float(v @ v) - 1.0 / rn == pytest.approx(energy0, rel=1e-8)


@pytest.mark.parametrize(
    ("x0", "vx0", "vy0", "dt"),
    [(4.0, -650.0, 0.0, 75000.0), (3.0, -100.0, 1e-8, 10.0), (0.6, 1218.0, 1e-8, -96.0)],
)
def test_rectilinear_arcs_through_the_centre_that_lose_energy_are_refused(x0, vx0, vy0, dt):
    # The same geometry faster: the result fails the energy check and RuntimeError is raised
    # (module doc) instead of returning it.
    with pytest.raises(
        RuntimeError,
        match=re.escape(
            "Kepler propagation ill-conditioned: nearly rectilinear hyperbolic arc through the "
            f"centre (r0={(x0, 0.0, 0.0)}, v0={(vx0, vy0, 0.0)}, dt={dt})"
        ),
    ):
        propagate_kepler([x0, 0.0, 0.0], [vx0, vy0, 0.0], dt, 1.0)
