"""Tests of spacegc_envs.astro against independent references.

References: heyoka Taylor integrations of the two-body problem (inertial and rotating
frame), lamberthub's Izzo (2015) and Gooding (1990) Lambert solvers, and closed forms
(Barker's equation for a parabola, circular orbits).
"""

from __future__ import annotations

import math

import heyoka as hy
import lamberthub
import numpy as np
import pytest

from spacegc_envs.astro import (
    LambertDegenerateError,
    inertial_to_rotating,
    jacobi_integral,
    lambert_delta_v,
    orbital_energy,
    propagate_kepler,
    propagate_kepler_many,
    rotating_to_inertial,
    solve_lambert,
)

MU = 1.0
OMEGA = 0.7  # rotating-frame rate for the frame tests


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


# --------------------------------------------------------------------------------------
# heyoka references
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def inertial_ta():
    """Taylor integrator of the inertial two-body problem (mu = 1, default tol = eps)."""
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    r3 = (x**2 + y**2 + z**2) ** -1.5
    sys = [(x, vx), (y, vy), (z, vz), (vx, -MU * x * r3), (vy, -MU * y * r3), (vz, -MU * z * r3)]
    return hy.taylor_adaptive(sys, [1.0, 0, 0, 0, 1.0, 0], compact_mode=True)


@pytest.fixture(scope="module")
def rotating_ta():
    """Two-body problem in a frame rotating at OMEGA about +z (Coriolis + centrifugal)."""
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    r3 = (x**2 + y**2 + z**2) ** -1.5
    w = OMEGA
    # v' = -mu r / r^3 - 2 W x v - W x (W x r), W = (0, 0, w)
    sys = [
        (x, vx),
        (y, vy),
        (z, vz),
        (vx, -MU * x * r3 + 2.0 * w * vy + w * w * x),
        (vy, -MU * y * r3 - 2.0 * w * vx + w * w * y),
        (vz, -MU * z * r3),
    ]
    return hy.taylor_adaptive(sys, [1.0, 0, 0, 0, 1.0, 0], compact_mode=True)


def _hy_propagate(ta, r, v, dt):
    ta.time = 0.0
    ta.state[:3] = r
    ta.state[3:] = v
    outcome = ta.propagate_until(dt)[0]
    assert outcome == hy.taylor_outcome.time_limit
    return ta.state[:3].copy(), ta.state[3:].copy()


def _random_conic(rng, e_lo, e_hi):
    """A state on a randomly oriented conic with e in [e_lo, e_hi), away from asymptotes."""
    e = rng.uniform(e_lo, e_hi)
    rp = rng.uniform(0.5, 2.0)
    p = rp * (1.0 + e)
    nu_max = 0.9 * math.acos(-1.0 / e) if e > 1.0 else math.pi
    nu = rng.uniform(-nu_max, nu_max)
    r = p / (1.0 + e * math.cos(nu))
    rv = np.array([r * math.cos(nu), r * math.sin(nu), 0.0])
    vv = np.array([-math.sin(nu), e + math.cos(nu), 0.0]) * math.sqrt(MU / p)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q @ rv, q @ vv, e


# --------------------------------------------------------------------------------------
# Kepler propagation
# --------------------------------------------------------------------------------------

CONICS = {
    "circular": (0.0, 1e-12),
    "elliptic": (0.01, 0.95),
    "near_parabolic_elliptic": (1.0 - 1e-6, 1.0 - 1e-9),
    "near_parabolic_hyperbolic": (1.0 + 1e-9, 1.0 + 1e-6),
    "hyperbolic": (1.05, 6.0),
}


@pytest.mark.parametrize("kind", list(CONICS))
def test_kepler_matches_heyoka(inertial_ta, kind):
    rng = np.random.default_rng(list(CONICS).index(kind))
    e_lo, e_hi = CONICS[kind]
    worst_r = worst_v = 0.0
    for i in range(40):
        r0, v0, _ = _random_conic(rng, e_lo, e_hi)
        # Both signs, from a fraction of a time unit to ~3 periods of an a = 1 orbit.
        dt = (-1.0) ** i * 10 ** rng.uniform(-1.5, 1.3)
        r, v = propagate_kepler(r0, v0, dt, MU)
        rh, vh = _hy_propagate(inertial_ta, r0, v0, dt)
        assert r.shape == (3,) and v.shape == (3,)
        worst_r = max(worst_r, _rel(r, rh))
        worst_v = max(worst_v, _rel(v, vh))
    # Measured: ~3e-14 (elliptic, several revolutions) and below 5e-15 otherwise.
    assert worst_r < 1e-12, worst_r
    assert worst_v < 1e-12, worst_v


def test_kepler_fast_near_radial_flybys(inertial_ta):
    # States far out near the asymptote, propagated through periapsis: r0 and v0 nearly
    # parallel make the Lagrange coefficients ill-conditioned (the perifocal path is used).
    rng = np.random.default_rng(21)
    worst = 0.0
    for _ in range(40):
        e = 10 ** rng.uniform(math.log10(1.1), 3.0)
        rp = rng.uniform(0.05, 2.0)
        p = rp * (1.0 + e)
        nu = rng.choice([-1.0, 1.0]) * math.acos(-1.0 / e) * rng.uniform(0.95, 0.9995)
        r = p / (1.0 + e * math.cos(nu))
        r0 = np.array([r * math.cos(nu), r * math.sin(nu), 0.0])
        v0 = np.array([-math.sin(nu), e + math.cos(nu), 0.0]) * math.sqrt(MU / p)
        dt = -np.sign(nu) * r / np.linalg.norm(v0) * rng.uniform(0.5, 1.5)  # inbound
        r1, v1 = propagate_kepler(r0, v0, dt, MU)
        rh, vh = _hy_propagate(inertial_ta, r0, v0, dt)
        worst = max(worst, _rel(r1, rh), _rel(v1, vh))
    assert worst < 1e-12, worst  # measured 1.5e-13 (3e-11 with Lagrange coefficients only)


def test_kepler_exact_parabola():
    # Periapsis radius q = 1 (p = 2): Barker's equation t = sqrt(p^3/mu)/2 (D + D^3/3) with
    # D = tan(nu/2).  At nu = 90 deg, D = 1: r = p = 2 along +y, v = sqrt(mu/p)(-1, 1, 0).
    r0 = np.array([1.0, 0.0, 0.0])
    v0 = np.array([0.0, math.sqrt(2.0), 0.0])
    t = 0.5 * math.sqrt(8.0) * (1.0 + 1.0 / 3.0)
    r, v = propagate_kepler(r0, v0, t, MU)
    np.testing.assert_allclose(r, [0.0, 2.0, 0.0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, [-math.sqrt(0.5), math.sqrt(0.5), 0.0], rtol=0, atol=1e-14)
    r, v = propagate_kepler(r0, v0, -t, MU)
    np.testing.assert_allclose(r, [0.0, -2.0, 0.0], rtol=0, atol=1e-14)


def test_kepler_circular_closed_form():
    r0 = np.array([2.0, 0.0, 0.0])
    vc = math.sqrt(MU / 2.0)
    n = vc / 2.0  # mean motion
    for t in (0.3, 7.0, -50.0, 1234.5):
        r, v = propagate_kepler(r0, [0.0, vc, 0.0], t, MU)
        ang = n * t
        # Tolerance ~ eps times the angle travelled: the phase itself is only that exact.
        tol = 4e-16 * max(1.0, abs(ang)) * 2.0
        np.testing.assert_allclose(r, [2 * math.cos(ang), 2 * math.sin(ang), 0.0], atol=tol)
        np.testing.assert_allclose(v, [-vc * math.sin(ang), vc * math.cos(ang), 0.0], atol=tol)


@pytest.mark.parametrize("kind", ["elliptic", "near_parabolic_hyperbolic", "hyperbolic"])
def test_kepler_invariants_and_round_trip(kind):
    rng = np.random.default_rng(7)
    for _ in range(30):
        r0, v0, _ = _random_conic(rng, *CONICS[kind])
        dt = rng.uniform(-20.0, 20.0)
        r, v = propagate_kepler(r0, v0, dt, MU)
        e0, e1 = orbital_energy(r0, v0, MU), orbital_energy(r, v, MU)
        assert abs(e1 - e0) <= 1e-13 * (abs(e0) + np.dot(v0, v0)), (e0, e1)
        h0, h1 = np.cross(r0, v0), np.cross(r, v)
        # 4e-13 is about 1,800 ulp. The Lagrange coefficients come from heyoka's JIT-compiled
        # function, whose rounding follows the host CPU: measured 1.04e-13 (470 ulp) on one
        # hyperbolic arc on one AMD EPYC machine, below 1e-13 on the one before. A wrong
        # propagation is off by far more.
        assert _rel(h1, h0) < 4e-13
        rb, vb = propagate_kepler(r, v, -dt, MU)
        assert _rel(rb, r0) < 1e-12 and _rel(vb, v0) < 1e-12


def test_kepler_zero_dt_and_many():
    r0, v0 = np.array([1.0, 0.2, -0.1]), np.array([0.1, 0.9, 0.3])
    r, v = propagate_kepler(r0, v0, 0.0, MU)
    np.testing.assert_array_equal(r, r0)
    np.testing.assert_array_equal(v, v0)
    dts = np.linspace(-5.0, 5.0, 11)
    rr, vv = propagate_kepler_many(r0, v0, dts, MU)
    assert rr.shape == (11, 3) and vv.shape == (11, 3)
    for i, dt in enumerate(dts):
        r, v = propagate_kepler(r0, v0, dt, MU)
        # An ellipse with e < 0.8: heyoka's compiled propagator, equal to rounding.
        np.testing.assert_allclose(rr[i], r, rtol=0, atol=1e-12 * np.linalg.norm(r))
        np.testing.assert_allclose(vv[i], v, rtol=0, atol=1e-12 * np.linalg.norm(v))


@pytest.mark.parametrize("mu", [1.0, 3.986004418e14])
def test_kepler_many_compiled_path_matches_scalar(mu):
    """The compiled path of propagate_kepler_many (ellipses with e < 0.8) against the scalar
    universal-variable solver, over random states and a few revolutions either way; every
    other orbit takes the scalar path, bit for bit."""
    rng = np.random.default_rng(7)
    length = 1.0 if mu == 1.0 else 7.0e6
    compiled = scalar = 0
    for _ in range(300):
        r0 = rng.normal(size=3)
        r0 *= rng.uniform(0.5, 3.0) * length / np.linalg.norm(r0)
        speed = rng.uniform(0.05, 1.6) * np.sqrt(mu / np.linalg.norm(r0))
        v0 = rng.normal(size=3)
        v0 *= speed / np.linalg.norm(v0)
        period = 2 * np.pi * np.sqrt(np.linalg.norm(r0) ** 3 / mu)
        dts = rng.uniform(-3.0, 3.0, 12) * period
        rr, vv = propagate_kepler_many(r0, v0, dts, mu)
        h = np.cross(r0, v0)
        e = np.linalg.norm(np.cross(v0, h) / mu - r0 / np.linalg.norm(r0))
        energy = 0.5 * v0 @ v0 - mu / np.linalg.norm(r0)
        for i, dt in enumerate(dts):
            r, v = propagate_kepler(r0, v0, dt, mu)
            if energy < 0 and e < 0.8:
                assert _rel(rr[i], r) < 1e-12 and _rel(vv[i], v) < 1e-12
                compiled += 1
            else:
                np.testing.assert_array_equal(rr[i], r)
                np.testing.assert_array_equal(vv[i], v)
                scalar += 1
    assert compiled > 1000 and scalar > 500


def test_earth_mars_arrival_state(inertial_ta):
    """Mars from the Earth-Mars scenario's departure epoch, propagated by 358.79 days.

    Canonical units: AU = 149597870691.0 m, mu_sun = 1.32712440018e20 m^3/s^2 (mu = 1),
    TU = sqrt(AU^3 / mu_sun) s.  Reference: a heyoka integration (independent of the
    universal-variable code).  We have not checked Zavoli & Federici's published table, so
    it is not asserted against; note however that the computed state is, in km and km/s,
    r = [-172682023.008, 176959468.993, 7948912.000], v = [-16.4273999993, -14.8605000007,
    0.0921490000]: round numbers to 1e-10, i.e. the departure state listed in the scenario
    is consistent with having been back-propagated from a tabulated arrival state
    [-172682023, 176959469, 7948912] km, [-16.4274, -14.8605, 0.092149] km/s.
    """
    au = 149597870691.0
    mu_sun = 1.32712440018e20
    tu = math.sqrt(au**3 / mu_sun)
    r0 = np.array([0.6049580035267025, -1.2735875745977223, -0.041541980167412354])
    v0 = np.array([0.7655476388773976, 0.4187780440110384, -0.010029635695970087])
    dt = 358.79 * 86400.0 / tu
    r, v = propagate_kepler(r0, v0, dt, 1.0)
    rh, vh = _hy_propagate(inertial_ta, r0, v0, dt)
    assert _rel(r, rh) < 1e-13 and _rel(v, vh) < 1e-13  # measured ~1.3e-15
    # Regression values (computed by this code, canonical units).
    np.testing.assert_allclose(
        r, [-1.1543080273149378, 1.1829009876645875, 0.05313519479473573], rtol=1e-13
    )
    np.testing.assert_allclose(
        v, [-0.551538357073114, -0.49893079586874484, 0.0030938376158013703], rtol=1e-13
    )
    # The round-number observation of the docstring, to 1e-9 relative.
    np.testing.assert_allclose(
        r * au / 1e3, [-172682023.0, 176959469.0, 7948912.0], rtol=1e-10, atol=0.02
    )
    np.testing.assert_allclose(v * au / tu / 1e3, [-16.4274, -14.8605, 0.092149], rtol=1e-9)


# --------------------------------------------------------------------------------------
# Lambert
# --------------------------------------------------------------------------------------


def _random_geometry(rng, tof_lo=-1.5, tof_hi=1.5):
    r1 = rng.normal(size=3)
    r2 = rng.normal(size=3)
    r1 *= rng.uniform(0.3, 3.0) / np.linalg.norm(r1)
    r2 *= rng.uniform(0.3, 3.0) / np.linalg.norm(r2)
    return r1, r2, 10 ** rng.uniform(tof_lo, tof_hi), bool(rng.integers(2))


def test_lambert_matches_lamberthub_izzo():
    rng = np.random.default_rng(11)
    worst = 0.0
    n_hyp = n_ell = 0
    for _ in range(300):
        r1, r2, tof, pro = _random_geometry(rng, -2.0, 1.5)
        ((v1, v2),) = solve_lambert(r1, r2, tof, MU, prograde=pro)
        w1, w2 = lamberthub.izzo2015(
            MU, r1, r2, tof, prograde=pro, rtol=1e-14, atol=1e-14, maxiter=200
        )
        worst = max(worst, _rel(v1, w1), _rel(v2, w2))
        if orbital_energy(r1, v1, MU) > 0:
            n_hyp += 1
        else:
            n_ell += 1
        # Sense of motion: h_z > 0 iff prograde.
        assert (np.cross(r1, v1)[2] > 0) == pro
    assert n_hyp > 50 and n_ell > 50  # both regimes are exercised
    assert worst < 1e-10, worst  # measured ~7e-15


def test_lambert_matches_lamberthub_gooding():
    # Gooding's method is a different formulation (and ~10 ms per call here), so fewer cases.
    rng = np.random.default_rng(12)
    worst = 0.0
    for _ in range(25):
        r1, r2, tof, pro = _random_geometry(rng)
        ((v1, v2),) = solve_lambert(r1, r2, tof, MU, prograde=pro)
        w1, w2 = lamberthub.gooding1990(
            MU, r1, r2, tof, prograde=pro, rtol=1e-14, atol=1e-14, maxiter=200
        )
        worst = max(worst, _rel(v1, w1), _rel(v2, w2))
    assert worst < 1e-10, worst


def test_lambert_multirev_matches_lamberthub():
    rng = np.random.default_rng(13)
    worst = 0.0
    seen = 0
    for _ in range(60):
        r1, r2, _, pro = _random_geometry(rng)
        tof = rng.uniform(8.0, 40.0)
        sols = solve_lambert(r1, r2, tof, MU, prograde=pro, max_revolutions=2)
        assert len(sols) % 2 == 1
        for m in range(1, 3):
            for low, k in ((False, 2 * m - 1), (True, 2 * m)):
                try:
                    w1, w2 = lamberthub.izzo2015(
                        MU, r1, r2, tof, M=m, prograde=pro, low_path=low,
                        rtol=1e-14, atol=1e-14, maxiter=200,
                    )  # fmt: skip
                except ValueError:  # no m-revolution solution
                    assert len(sols) <= 2 * m - 1
                    continue
                assert len(sols) > k
                v1, v2 = sols[k]
                worst = max(worst, _rel(v1, w1), _rel(v2, w2))
                seen += 1
    assert seen > 100
    assert worst < 1e-10, worst


def test_lambert_reaches_target():
    rng = np.random.default_rng(14)
    worst = 0.0
    for _ in range(200):
        r1, r2, tof, pro = _random_geometry(rng, -1.0, 1.5)
        for v1, v2 in solve_lambert(r1, r2, tof, MU, prograde=pro, max_revolutions=2):
            r, v = propagate_kepler(r1, v1, tof, MU)
            worst = max(worst, _rel(r, r2), _rel(v, v2))
    assert worst < 1e-10, worst


def test_lambert_short_arc_close_target(inertial_ta):
    # The rendezvous case: target 1e-3 .. 1e-10 (150000 km .. 15 m at 1 AU) away, short and
    # long tof (lambda -> 1).  lamberthub's solvers fail to converge or lose digits here
    # (Gooding: 3e-4 relative), so the reference is the heyoka integration of the arc.
    r1 = np.array([1.0, 0.0, 0.0])
    for off in ([2e-7, 3e-7, -1e-7], [1e-10, 0.0, 0.0], [0.0, 1e-3, 0.0], [-3e-9, 1e-8, 2e-9]):
        r2 = r1 + np.array(off)
        for tof in (1e-6, 1e-4, 0.3, 3.0):
            ((v1, v2),) = solve_lambert(r1, r2, tof, MU)
            rh, vh = _hy_propagate(inertial_ta, r1, v1, tof)
            # A few ulps of |r2| = 1 (measured <= 6e-16), however small the chord.
            assert np.linalg.norm(rh - r2) < 4e-15, (off, tof)
            assert _rel(vh, v2) < 1e-13  # measured <= 4e-15


def test_lambert_plane_normal_overrides_prograde():
    r1, r2 = np.array([1.0, 0.2, 0.1]), np.array([-0.5, 1.1, -0.2])
    pro = solve_lambert(r1, r2, 2.0, MU, prograde=True)[0]
    retro = solve_lambert(r1, r2, 2.0, MU, prograde=False)[0]
    assert _rel(retro[0], pro[0]) > 0.1  # genuinely different arcs
    for hint, ref in (([0, 0, 1.0], pro), ([0, 0, -1.0], retro), ([0.3, 0, -2.0], retro)):
        got = solve_lambert(r1, r2, 2.0, MU, prograde=True, plane_normal=hint)[0]
        np.testing.assert_array_equal(got[0], ref[0])
        assert np.dot(np.cross(r1, got[0]), hint) > 0


def test_lambert_collinear_pi_uses_hint_plane():
    r1 = np.array([1.0, 0.0, 0.0])
    r2 = np.array([-1.5, 0.0, 0.0])
    for hint in (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)):
        for tof in (2.0, 6.0):
            ((v1, _),) = solve_lambert(r1, r2, tof, MU, plane_normal=hint)
            h = np.cross(r1, v1)
            np.testing.assert_allclose(h / np.linalg.norm(h), hint, atol=1e-14)
            r, _ = propagate_kepler(r1, v1, tof, MU)
            assert _rel(r, r2) < 1e-12
    # Without a hint the z axis is used (r1, r2 in the x-y plane): prograde is +z.
    ((v1, _),) = solve_lambert(r1, r2, 2.0, MU)
    assert np.cross(r1, v1)[2] > 0 and abs(v1[2]) < 1e-15
    ((v1, _),) = solve_lambert(r1, r2, 2.0, MU, prograde=False)
    assert np.cross(r1, v1)[2] < 0


def test_lambert_collinear_zero_angle_is_radial():
    r1 = np.array([0.0, 1.0, 0.0])
    r2 = np.array([0.0, 1.3, 0.0])
    ((v1, v2),) = solve_lambert(r1, r2, 0.4, MU)
    assert abs(v1[0]) < 1e-14 and abs(v1[2]) < 1e-14 and v1[1] > 0  # rectilinear, outwards
    r, v = propagate_kepler(r1, v1, 0.4, MU)
    assert _rel(r, r2) < 1e-12 and _rel(v, v2) < 1e-12


def test_lambert_degenerate_errors():
    # Collinear along the hint direction: no plane contains r1 with that normal.
    with pytest.raises(LambertDegenerateError, match="parallel to r1"):
        solve_lambert([0, 0, 1.0], [0, 0, -2.0], 1.0, MU)
    with pytest.raises(LambertDegenerateError, match="parallel to r1"):
        solve_lambert([1.0, 0, 0], [-2.0, 0, 0], 1.0, MU, plane_normal=[3.0, 0, 0])
    # Coincident positions.
    with pytest.raises(LambertDegenerateError, match="coincide"):
        solve_lambert([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 1.0, MU, max_revolutions=2)
    # Polar transfer plane with only a prograde flag: the sense is undefined ...
    with pytest.raises(LambertDegenerateError, match="sense of motion"):
        solve_lambert([1.0, 0, 0], [0, 0, 1.0], 1.0, MU)
    # ... but fine with a plane_normal.
    ((v1, _),) = solve_lambert([1.0, 0, 0], [0, 0, 1.0], 1.0, MU, plane_normal=[0, -1.0, 0])
    assert np.cross([1.0, 0, 0], v1)[1] < 0
    assert issubclass(LambertDegenerateError, ValueError)


def test_lambert_delta_v():
    rng = np.random.default_rng(15)
    for _ in range(20):
        r1, v1, _ = _random_conic(rng, 0.0, 0.6)
        period = 2.0 * math.pi * (-2.0 * orbital_energy(r1, v1, MU) / MU) ** -1.5
        tof = rng.uniform(0.05, 0.95) * period  # a zero-revolution coast
        r2, v2 = propagate_kepler(r1, v1, tof, MU)
        # Coasting states on one orbit: no impulse needed (short way is the coast's sense
        # unless the coast went more than half way round, then the long way is).
        dv1, dv2 = lambert_delta_v(r1, v1, r2, v2, tof, MU)
        assert dv1 < 1e-10 and dv2 < 1e-10, (dv1, dv2)
        dv1, dv2 = lambert_delta_v(r1, v1, r2, v2, tof, MU, plane_normal=np.cross(r1, v1))
        assert dv1 < 1e-10 and dv2 < 1e-10
        # Against an explicit minimum over the two senses of motion.
        v2t = v2 + rng.normal(size=3) * 0.1
        best = min(
            (
                float(np.linalg.norm(a - v1)),
                float(np.linalg.norm(v2t - b)),
            )
            for pro in (True, False)
            for a, b in solve_lambert(r1, r2, tof, MU, prograde=pro)
        )
        got = lambert_delta_v(r1, v1, r2, v2t, tof, MU)
        assert got[0] + got[1] == pytest.approx(best[0] + best[1], rel=1e-12)


# --------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------


def test_frame_round_trip_and_shapes():
    rng = np.random.default_rng(16)
    r, v = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    t = rng.uniform(-10, 10, size=50)
    ri, vi = rotating_to_inertial(r, v, t, OMEGA)
    assert ri.shape == (50, 3)
    rr, vr = inertial_to_rotating(ri, vi, t, OMEGA)
    np.testing.assert_allclose(rr, r, atol=1e-14)
    np.testing.assert_allclose(vr, v, atol=1e-14)
    # (3,) input, scalar t, agrees with the batched rows.
    a, b = rotating_to_inertial(r[3], v[3], t[3], OMEGA)
    np.testing.assert_allclose(a, ri[3], rtol=1e-15)
    np.testing.assert_allclose(b, vi[3], rtol=1e-15)
    # Explicit definition: v_in = R (v_rot + W x r_rot); at t = 0 the frames coincide.
    a, b = rotating_to_inertial([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], 0.0, OMEGA)
    np.testing.assert_allclose(a, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(b, [-2.0 * OMEGA, OMEGA, 0.0])
    a, _ = rotating_to_inertial([1.0, 0.0, 0.5], [0.0, 0.0, 0.0], math.pi / 2 / OMEGA, OMEGA)
    np.testing.assert_allclose(a, [0.0, 1.0, 0.5], atol=1e-15)
    with pytest.raises(ValueError):
        rotating_to_inertial(r, v, t[:10], OMEGA)


def test_rotating_integration_matches_kepler(rotating_ta):
    rng = np.random.default_rng(17)
    times = np.linspace(0.0, 15.0, 31)
    for _ in range(5):
        r_in, v_in, _ = _random_conic(rng, 0.0, 0.8)
        r_rot, v_rot = inertial_to_rotating(r_in, v_in, 0.0, OMEGA)
        rotating_ta.time = 0.0
        rotating_ta.state[:3] = r_rot
        rotating_ta.state[3:] = v_rot
        states = rotating_ta.propagate_grid(times)[-1]
        rk, vk = propagate_kepler_many(r_in, v_in, times, MU)
        ri, vi = rotating_to_inertial(states[:, :3], states[:, 3:], times, OMEGA)
        scale_r = np.linalg.norm(rk, axis=1)
        scale_v = np.linalg.norm(vk, axis=1)
        assert np.max(np.linalg.norm(ri - rk, axis=1) / scale_r) < 1e-11
        assert np.max(np.linalg.norm(vi - vk, axis=1) / scale_v) < 1e-11
        # Jacobi integral is conserved along the rotating-frame motion ...
        c = jacobi_integral(states[:, :3], states[:, 3:], MU, OMEGA)
        assert np.ptp(c) < 1e-13 * max(1.0, abs(c[0]))
        # ... and equals E - omega h_z (inertial energy and angular momentum).
        e = orbital_energy(r_in, v_in, MU)
        hz = np.cross(r_in, v_in)[2]
        assert c[0] == pytest.approx(e - OMEGA * hz, rel=1e-14, abs=1e-15)


def test_energy_helpers():
    assert orbital_energy([2.0, 0, 0], [0, math.sqrt(0.5), 0], MU) == pytest.approx(-0.25)
    e = orbital_energy(np.ones((4, 3)), np.zeros((4, 3)), 3.0)
    np.testing.assert_allclose(e, -3.0 / math.sqrt(3.0))
    # Jacobi integral of a point at rest in the rotating frame: -mu/r - omega^2 rho^2 / 2.
    c = jacobi_integral([3.0, 4.0, 12.0], [0.0, 0.0, 0.0], 2.0, 0.5)
    assert c == pytest.approx(-2.0 / 13.0 - 0.125 * 25.0)


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------

R1, R2 = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tof": 0.0}, "tof"),
        ({"tof": -1.0}, "tof"),
        ({"tof": math.nan}, "tof"),
        ({"tof": math.inf}, "tof"),
        ({"mu": 0.0}, "mu"),
        ({"mu": -1.0}, "mu"),
        ({"mu": math.nan}, "mu"),
        ({"r1": [0.0, 0.0, 0.0]}, "r1"),
        ({"r2": [0.0, 0.0, 0.0]}, "r2"),
        ({"r1": [1.0, math.nan, 0.0]}, "r1"),
        ({"r2": [1.0, 0.0, math.inf]}, "r2"),
        ({"r1": np.ones(4)}, "r1"),
        ({"plane_normal": [0.0, 0.0, 0.0]}, "plane_normal"),
        ({"plane_normal": [0.0, math.nan, 1.0]}, "plane_normal"),
    ],
)
def test_lambert_bad_input(kwargs, match):
    a = {"r1": R1, "r2": R2, "tof": 1.0, "mu": MU, "plane_normal": None} | kwargs
    with pytest.raises(ValueError, match=match):
        solve_lambert(a["r1"], a["r2"], a["tof"], a["mu"], plane_normal=a["plane_normal"])
    with pytest.raises(ValueError, match=match):
        lambert_delta_v(a["r1"], R2, a["r2"], R1, a["tof"], a["mu"], plane_normal=a["plane_normal"])


def test_lambert_bad_revolutions():
    with pytest.raises(ValueError, match="max_revolutions"):
        solve_lambert(R1, R2, 1.0, MU, max_revolutions=-1)
    with pytest.raises(ValueError, match="max_revolutions"):
        solve_lambert(R1, R2, 1.0, MU, max_revolutions=1.5)


@pytest.mark.parametrize(
    ("r0", "v0", "dt", "mu", "match"),
    [
        ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], 1.0, 1.0, "r0"),
        ([1.0, 0.0, 0.0], [0.0, math.nan, 0.0], 1.0, 1.0, "v0"),
        ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], math.inf, 1.0, "dt"),
        ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 1.0, 0.0, "mu"),
    ],
)
def test_kepler_bad_input(r0, v0, dt, mu, match):
    with pytest.raises(ValueError, match=match):
        propagate_kepler(r0, v0, dt, mu)
