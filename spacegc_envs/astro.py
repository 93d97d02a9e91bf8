"""Two-body astrodynamics helpers: Kepler propagation, Lambert's problem, rotating frames.

Everything here is plain ``math`` on Python floats (plus ``numpy`` for the array-valued
frame helpers).  The scalar routines are called once per episode end from the reward code,
so they avoid small numpy operations, whose per-call overhead (about a microsecond each)
would dominate the arithmetic.

Conventions
-----------
* Units are whatever the caller uses: every function takes the gravitational parameter
  ``mu`` (length**3 / time**2) and works in any consistent set (SI, canonical AU/TU, ...).
* Vectors are Cartesian, shape ``(3,)``; outputs are ``numpy`` float64 arrays.
* "Prograde" means angular momentum with a positive ``z`` component, as in Izzo (2015),
  PyKEP and lamberthub.
* Rotating frames turn at a constant rate ``omega`` about ``+z`` and coincide with the
  inertial frame at ``t = 0``.

Kepler propagation
------------------
Universal-variable formulation with the universal functions ``U0..U3`` of Battin (1999,
*An Introduction to the Mathematics and Methods of Astrodynamics*, ch. 4.5; they are
``chi**k * c_k(alpha chi**2)`` in terms of Stumpff's ``c_k``, cf. Vallado, *Fundamentals of
Astrodynamics and Applications*, algorithm 8).  Writing the Lagrange coefficients with
``U1, U2`` instead of the textbook ``g = dt - chi**3 c3 / sqrt(mu)`` removes the
cancellation that formula suffers over long arcs, so no reduction of ``dt`` modulo the
period is needed.  The universal Kepler equation is solved with the Laguerre iteration
(Conway 1986, "An improved algorithm due to Laguerre for the solution of Kepler's
equation"), kept inside a bracket (the equation is monotonic in ``chi``, its derivative
being ``|r| > 0``) with bisection as the fallback, to a relative step of 1e-15 or the
rounding floor of the equation.  On fast, nearly radial hyperbolic flybys the Lagrange
coefficients become much larger than the result (``r0`` and ``v0`` nearly parallel) and
cancel; there the state is instead rebuilt on the perifocal basis from the hyperbolic
anomaly (the classical hyperbolic Kepler equation, e.g. Battin ch. 4), which keeps such
arcs at the accuracy of a Taylor integrator.  Measured against heyoka (tol = eps): ~3e-14
relative on multi-revolution ellipses, below 5e-15 on near-parabolic and hyperbolic arcs.
The one geometry no formulation conditions well is a nearly rectilinear hyperbola passing
(almost) through the centre; there a result that fails an energy-consistency check raises
``RuntimeError`` rather than being returned.

Lambert's problem
-----------------
Izzo, D. (2015), "Revisiting Lambert's problem", *Celest. Mech. Dyn. Astr.* 121, 1-15:
the non-dimensional ``x``-``T(x)`` formulation, Householder (4th order) iterations,
Battin's hypergeometric series near the parabola (``|x - 1|`` small), Lagrange's
expression a little further out and Lancaster's elsewhere.  Compared with the reference
PyKEP code this implementation (i) iterates to the rounding floor instead of 1e-5 / 1e-8,
(ii) sums the hypergeometric series to full precision, (iii) uses the exact identities
``y - lambda x = (1 - lambda**2) / (y + lambda x)`` and ``atan2``/``asinh`` forms so that
short transfers (``lambda -> 1``, e.g. a target a few kilometres away) do not lose digits,
(iv) starts long zero-revolution flights from the paper's ``(T00 / T)**(2/3) - 1`` and
keeps the (monotonic) zero-revolution iteration bracketed, with bisection as fallback.
Agreement with lamberthub's Izzo and Gooding solvers is ~1e-14 relative on velocities
(zero and multiple revolutions); for lambda -> 1 those lose digits while this does not
(checked against heyoka integrations of the arc).

Collinear geometries (transfer angle 0 or pi) leave the transfer plane undefined.  The
solver then takes the plane that contains ``r1`` and is normal to (the component
orthogonal to ``r1`` of) the plane hint: ``plane_normal`` when given, else ``+z`` for
prograde and ``-z`` for retrograde, and it takes the transfer angle to be 0 or pi (never
2 pi).  When no such plane exists (the hint is parallel to ``r1``), or when ``r1 == r2``
(zero chord), or when the hint is exactly in the transfer plane so that the sense of
motion is undefined, :class:`LambertDegenerateError` (a ``ValueError``) is raised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "LambertDegenerateError",
    "inertial_to_rotating",
    "jacobi_integral",
    "lambert_delta_v",
    "lambert_delta_v_both_senses",
    "orbital_energy",
    "propagate_kepler",
    "propagate_kepler_many",
    "rotating_to_inertial",
    "solve_lambert",
]

ArrayLike3 = Sequence[float] | np.ndarray

# |r1 x r2| <= _COLLINEAR_SIN * |r1| |r2| counts as collinear.  Below about this level the
# plane computed from the cross product has a direction error eps / sin(theta) that exceeds
# the error made by taking the plane from the hint (about sin(theta)); 1e-10 favours the
# geometric plane and is far below anything a real transfer needs.
_COLLINEAR_SIN = 1e-10
# |h_hat . hint_hat| below this means the hint does not tell the two senses of motion apart.
_AMBIGUOUS_SENSE = 1e-14


class LambertDegenerateError(ValueError):
    """Lambert geometry for which the transfer plane or sense of motion is undefined."""


# --------------------------------------------------------------------------------------
# input checking
# --------------------------------------------------------------------------------------


def _vec3(a: ArrayLike3, name: str) -> tuple[float, float, float]:
    """Return ``a`` as three finite Python floats (fast path for numpy arrays)."""
    if isinstance(a, np.ndarray):
        if a.shape != (3,):
            raise ValueError(f"{name} must have shape (3,), got {a.shape}")
        x, y, z = a.tolist()
    else:
        try:
            x, y, z = a
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a 3-vector, got {a!r}") from None
        x, y, z = float(x), float(y), float(z)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {[x, y, z]}")
    return x, y, z


def _check_mu(mu: float) -> float:
    mu = float(mu)
    if not (math.isfinite(mu) and mu > 0.0):
        raise ValueError(f"mu must be finite and > 0, got {mu}")
    return mu


# --------------------------------------------------------------------------------------
# Kepler propagation (universal variables)
# --------------------------------------------------------------------------------------

# Series coefficients of the Stumpff functions c2(z) = sum (-z)^k / (2k+2)! and
# c3(z) = sum (-z)^k / (2k+3)!, highest order first for Horner; ten terms give full double
# precision for |z| < 1.
_C2 = tuple((-1.0) ** k / math.factorial(2 * k + 2) for k in range(9, -1, -1))
_C3 = tuple((-1.0) ** k / math.factorial(2 * k + 3) for k in range(9, -1, -1))


def _ufuncs(chi: float, alpha: float) -> tuple[float, float, float, float]:
    """Universal functions U0..U3 of (chi, alpha = 1/a) (Battin 1999, sec. 4.5).

    Raises OverflowError for hyperbolic arguments beyond the float range.
    """
    z = alpha * chi * chi
    if -1.0 < z < 1.0:
        # Series: no cancellation near the parabola and for small arcs.
        c2 = 0.0
        for k in _C2:
            c2 = c2 * z + k
        c3 = 0.0
        for k in _C3:
            c3 = c3 * z + k
        chi2 = chi * chi
        return 1.0 - z * c2, chi * (1.0 - z * c3), chi2 * c2, chi2 * chi * c3
    if z > 0.0:
        sa = math.sqrt(alpha)
        y = sa * chi
        sh = math.sin(0.5 * y)
        u1 = math.sin(y) / sa
        # 2 sin^2(y/2) instead of 1 - cos(y): exact near whole revolutions too.
        return math.cos(y), u1, 2.0 * sh * sh / alpha, (chi - u1) / alpha
    sa = math.sqrt(-alpha)
    y = sa * chi
    sh = math.sinh(0.5 * y)
    u1 = math.sinh(y) / sa
    return math.cosh(y), u1, -2.0 * sh * sh / alpha, (u1 - chi) / (-alpha)


def _kepler_chi(r0: float, sig0: float, alpha: float, smu: float, dt: float) -> tuple:
    """Solve the universal Kepler equation for chi; return (chi, U0, U1, U2, U3).

    F(chi) = r0 U1 + sig0 U2 + U3 - sqrt(mu) dt, with F' = |r| > 0 (so F is monotonic and
    the root is bracketed by 0 and the current iterates) and F'' = sig0 U0 + (1 - alpha r0) U1.
    """
    target = smu * dt
    # Starting guesses (Vallado alg. 8): exact for circular orbits, the hyperbolic one from
    # the asymptotic form; the bracket below makes poor guesses merely slower.
    if alpha * r0 > 1e-6:
        chi = smu * dt * alpha
    elif alpha * r0 < -1e-6:
        a = 1.0 / alpha
        sgn = 1.0 if dt > 0.0 else -1.0
        den = sig0 * smu + sgn * math.sqrt(-smu * smu * a) * (1.0 - r0 * alpha)
        arg = (-2.0 * smu * smu * alpha * dt) / den if den != 0.0 else -1.0
        chi = sgn * math.sqrt(-a) * math.log(arg) if arg > 1.0 else target / r0
    else:
        # Near-parabolic: the smaller of the linear and cubic (Barker-like) estimates.
        lin = target / r0
        cub = math.copysign(abs(6.0 * target) ** (1.0 / 3.0), target)
        chi = lin if abs(lin) < abs(cub) else cub
    lo, hi = (0.0, math.inf) if dt > 0.0 else (-math.inf, 0.0)
    if not lo < chi < hi:
        chi = target / r0
    prev_step = math.inf
    for _ in range(100):
        try:
            u0, u1, u2, u3 = _ufuncs(chi, alpha)
            f = r0 * u1 + sig0 * u2 + u3 - target
        except OverflowError:
            f = math.inf if chi > 0.0 else -math.inf
        if not math.isfinite(f):
            # Hyperbolic overshoot: the true root is much closer to zero.
            if chi > 0.0:
                hi = chi
            else:
                lo = chi
            chi = 0.5 * (lo + hi) if math.isfinite(lo) and math.isfinite(hi) else 0.5 * chi
            continue
        # |F| at the level of its own rounding error: chi cannot be improved (this is
        # reached first when the terms of F cancel, e.g. on fast near-radial hyperbolas).
        scale = abs(r0 * u1) + abs(sig0 * u2) + abs(u3)
        if abs(f) <= 4e-16 * (scale + abs(target)) and scale < 1e12 * abs(target):
            # (The second condition rejects spurious 'roots' among astronomically large,
            # cancelling terms far out on a hyperbola.)
            return chi, u0, u1, u2, u3
        if f < 0.0:
            lo = chi
        else:
            hi = chi
        df = r0 * u0 + sig0 * u1 + u2
        ratio = (f + target) / target
        if alpha < 0.0 and ratio > 2.0:
            # Far beyond the root on a hyperbola, where F grows like exp(sqrt(-alpha) chi):
            # Laguerre would creep back by about 1/sqrt(-alpha) per step, whereas Newton on
            # log(F + sqrt(mu) dt), nearly linear there, jumps close to the root.
            new = chi - math.log(ratio) * (f + target) / df
            if not lo < new < hi:
                new = 0.5 * (lo + hi)
            chi = new
            continue
        d2f = sig0 * u0 + (1.0 - alpha * r0) * u1
        # Laguerre step with n = 5 (Conway 1986); df > 0 fixes the sign of the root.
        step = 5.0 * f / (df + math.sqrt(abs(16.0 * df * df - 20.0 * f * d2f)))
        astep = abs(step)
        if astep <= 1e-15 * abs(chi) or (astep <= 1e-8 * abs(chi) and astep >= prev_step):
            # Converged, or at the rounding floor (in the cubic regime the steps can only
            # stop shrinking because of rounding): chi is within |step| of the root, and
            # the U's already evaluated at chi are kept for consistency.
            return chi, u0, u1, u2, u3
        prev_step = astep
        new = chi - step
        if not lo < new < hi:
            new = 0.5 * (lo + hi) if math.isfinite(lo) and math.isfinite(hi) else chi - 0.5 * step
        chi = new
    if math.isfinite(lo) and math.isfinite(hi) and hi - lo <= 1e-8 * max(abs(lo), abs(hi)):
        # Only reached on hopelessly ill-conditioned arcs (rectilinear hyperbolas grazing
        # the centre), where rounding noise in F exceeds the slope times any step: the
        # bracket still pins chi down as well as the data allow.
        chi = 0.5 * (lo + hi)
        return (chi, *_ufuncs(chi, alpha))
    raise RuntimeError(
        f"Kepler iteration did not converge (r0={r0}, alpha={alpha}, dt={dt}, chi={chi})"
    )


def _propagate_hyperbolic(
    r0v: tuple, v0v: tuple, dt: float, mu: float, alpha: float, em1_min: float
):
    """Hyperbolic propagation through the perifocal frame and the hyperbolic anomaly H.

    Used instead of the Lagrange coefficients when those are ill-conditioned: on fast,
    nearly radial flybys r0 and v0 are almost parallel, |f r0| and |g v0| exceed |r| by
    orders of magnitude and their cancellation (and that among the terms of the Kepler
    equation in chi) loses digits.  Expressing r(H) on the (P, Q) basis does not cancel.
    Returns None when e^2 - 1 < em1_min: close to the parabola the hyperbolic Kepler
    equation is itself ill-conditioned near periapsis and universal variables are better.
    """
    x, y, z = r0v
    vx, vy, vz = v0v
    hx, hy, hz = _cross(r0v, v0v)
    h2 = hx * hx + hy * hy + hz * hz
    r0 = math.sqrt(x * x + y * y + z * z)
    p = h2 / mu
    em1 = -alpha * p  # e^2 - 1, without the cancellation of 1 - e^2 from |e_vec|
    if em1 < em1_min or h2 == 0.0:
        return None
    e = math.sqrt(1.0 + em1)
    # Eccentricity vector (v x h) / mu - r_hat: its direction is the periapsis axis P.
    ex, ey, ez = _cross(v0v, (hx, hy, hz))
    ex, ey, ez = ex / mu - x / r0, ey / mu - y / r0, ez / mu - z / r0
    px, py, pz = _unit(ex, ey, ez)
    qx, qy, qz = _unit(*_cross((hx, hy, hz), (px, py, pz)))
    a_abs = -1.0 / alpha
    sa = math.sqrt(-alpha)
    # e sinh H0 = (r . v) / sqrt(mu |a|); mean anomaly N = e sinh H - H.
    esh0 = (x * vx + y * vy + z * vz) / math.sqrt(mu * a_abs)
    h0 = math.asinh(esh0 / e)
    n_target = esh0 - h0 + math.sqrt(mu) * sa * sa * sa * dt
    # Laguerre (n = 5) on F(H) = e sinh H - H - N, F' = e cosh H - 1 = r / |a| > 0.
    hh = math.asinh(n_target / e)
    prev = math.inf
    for _ in range(100):
        sh, ch = math.sinh(hh), math.cosh(hh)
        f = e * sh - hh - n_target
        df = e * ch - 1.0
        if abs(f) <= 4e-16 * (abs(e * sh) + abs(hh) + abs(n_target)):
            break
        step = 5.0 * f / (df + math.sqrt(abs(16.0 * df * df - 20.0 * f * e * sh)))
        astep = abs(step)
        if astep <= 1e-15 * max(1.0, abs(hh)) or (astep <= 1e-8 and astep >= prev):
            break
        prev = astep
        hh -= step
    else:
        return None
    b = math.sqrt(p * a_abs)
    cr = a_abs * (e - ch)
    cq = b * sh
    rad = a_abs * (e * ch - 1.0)
    k = math.sqrt(mu * a_abs) / rad
    cvp = -k * sh
    cvq = k * math.sqrt(em1) * ch
    return (
        (cr * px + cq * qx, cr * py + cq * qy, cr * pz + cq * qz),
        (cvp * px + cvq * qx, cvp * py + cvq * qy, cvp * pz + cvq * qz),
    )


def _propagate(r0v: tuple, v0v: tuple, dt: float, mu: float) -> tuple:
    x, y, z = r0v
    vx, vy, vz = v0v
    r0 = math.sqrt(x * x + y * y + z * z)
    if r0 == 0.0:
        raise ValueError("r0 must be non-zero")
    if dt == 0.0:
        return r0v, v0v
    smu = math.sqrt(mu)
    v2 = vx * vx + vy * vy + vz * vz
    alpha = 2.0 / r0 - v2 / mu  # 1/a: > 0 ellipse, 0 parabola, < 0 hyperbola
    sig0 = (x * vx + y * vy + z * vz) / smu
    if alpha < 0.0:
        hx, hy, hz = _cross(r0v, v0v)
        if hx * hx + hy * hy + hz * hz < 0.01 * r0 * r0 * v2:
            # Flight-path angle within ~6 deg of radial: the Lagrange coefficients are
            # ill-conditioned (see _propagate_hyperbolic), so go through the elements.
            out = _propagate_hyperbolic(r0v, v0v, dt, mu, alpha, 1e-3)
            if out is not None:
                return out
    try:
        _, u0, u1, u2, _ = _kepler_chi(r0, sig0, alpha, smu, dt)
    except RuntimeError:
        out = _propagate_hyperbolic(r0v, v0v, dt, mu, alpha, 1e-10) if alpha < 0.0 else None
        if out is None:
            raise
        return out
    r = r0 * u0 + sig0 * u1 + u2
    f = 1.0 - u2 / r0
    g = (r0 * u1 + sig0 * u2) / smu
    fd = -smu * u1 / (r * r0)
    gd = 1.0 - u2 / r
    rv = (f * x + g * vx, f * y + g * vy, f * z + g * vz)
    vv = (fd * x + gd * vx, fd * y + gd * vy, fd * z + gd * vz)
    if alpha < 0.0 and abs(f) * r0 + abs(g) * math.sqrt(v2) > 30.0 * r:
        # Lagrange coefficients much larger than the result: cancellation (see above).
        out = _propagate_hyperbolic(r0v, v0v, dt, mu, alpha, 1e-10)
        if out is not None:
            return out
        # Nearly rectilinear hyperbola through (almost) the centre: e ~ 1, so neither
        # formulation is conditioned.  Return the result only if it is at least consistent.
        rn = math.sqrt(rv[0] ** 2 + rv[1] ** 2 + rv[2] ** 2)
        e1 = 0.5 * (vv[0] ** 2 + vv[1] ** 2 + vv[2] ** 2) - mu / rn
        e0 = 0.5 * v2 - mu / r0
        if not abs(e1 - e0) <= 1e-8 * (0.5 * v2 + mu / r0):
            raise RuntimeError(
                "Kepler propagation ill-conditioned: nearly rectilinear hyperbolic arc "
                f"through the centre (r0={r0v}, v0={v0v}, dt={dt})"
            )
    return rv, vv


def propagate_kepler(
    r0: ArrayLike3, v0: ArrayLike3, dt: float, mu: float
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate a two-body state by ``dt`` (any sign, any conic).

    Parameters
    ----------
    r0, v0 : position and velocity at the initial time, shape (3,).
    dt : time of flight (negative propagates backwards).
    mu : gravitational parameter, > 0.

    Returns
    -------
    (r, v) : numpy float arrays of shape (3,).
    """
    mu = _check_mu(mu)
    dt = float(dt)
    if not math.isfinite(dt):
        raise ValueError(f"dt must be finite, got {dt}")
    r, v = _propagate(_vec3(r0, "r0"), _vec3(v0, "v0"), dt, mu)
    return np.array(r), np.array(v)


def propagate_kepler_many(
    r0: ArrayLike3, v0: ArrayLike3, dts: Sequence[float] | np.ndarray, mu: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`propagate_kepler` from one state to each time in ``dts`` (1-D).

    Returns ``(R, V)`` of shape ``(n, 3)``. Ellipses with e < 0.8 go through heyoka's compiled
    Lagrange propagator, all times in one call (60 times: 7 us instead of 450 us); they agree
    with :func:`propagate_kepler` to 1e-12 relative over a few revolutions, not bit for bit.
    Every other orbit takes the scalar path, time by time.
    """
    mu = _check_mu(mu)
    rv, vv = _vec3(r0, "r0"), _vec3(v0, "v0")
    dts = np.asarray(dts, dtype=float)
    if dts.ndim != 1:
        raise ValueError(f"dts must be 1-D, got shape {dts.shape}")
    if not np.all(np.isfinite(dts)):
        raise ValueError("dts must be finite")
    if dts.size > 1:
        compiled = _propagate_compiled_many(rv, vv, dts, mu)
        if compiled is not None:
            return compiled
    out_r = np.empty((dts.size, 3))
    out_v = np.empty((dts.size, 3))
    for i, dt in enumerate(dts.tolist()):
        out_r[i], out_v[i] = _propagate(rv, vv, dt, mu)
    return out_r, out_v


# Eccentricity below which propagate_kepler_many uses heyoka's compiled Lagrange propagator. Its
# Kepler equation in the eccentric-anomaly difference loses digits as e -> 1; against the scalar
# path, over |dt| <= 20 time units (a few revolutions), the largest relative difference measured
# grows from 2e-14 (e < 0.1) to 4e-13 (0.7 < e < 0.8) and 3e-11 (0.9 < e < 1).
_COMPILED_MAX_ECCENTRICITY = 0.8
_LAGRANGE_CFUNC: list = []


def _lagrange_cfunc():
    """heyoka's Lagrange (F & G) propagator for ellipses, compiled once per process (0.1 s):
    inputs ``(x, y, z, vx, vy, vz, dt, mu)``, outputs the propagated position and velocity."""
    if not _LAGRANGE_CFUNC:
        import heyoka as hy

        variables = hy.make_vars("x", "y", "z", "vx", "vy", "vz", "dt", "mu")
        position, velocity = hy.model.lagrange_prop(
            pos0=variables[:3], vel0=variables[3:6], mu=variables[7], tm=variables[6]
        )
        _LAGRANGE_CFUNC.append(hy.cfunc(position + velocity, variables))
    return _LAGRANGE_CFUNC[0]


def _propagate_compiled_many(
    rv: tuple, vv: tuple, dts: np.ndarray, mu: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """All ``dts`` at once through :func:`_lagrange_cfunc` (7 us for 60 times against 450 us in
    the scalar loop), or ``None`` outside its domain (e >= :data:`_COMPILED_MAX_ECCENTRICITY`,
    unbound or degenerate states), which is left to :func:`_propagate`."""
    x, y, z = rv
    vx, vy, vz = vv
    r0 = math.sqrt(x * x + y * y + z * z)
    v2 = vx * vx + vy * vy + vz * vz
    if r0 == 0.0 or not 2.0 / r0 - v2 / mu > 0.0:
        return None
    hx, hy, hz = _cross(rv, vv)
    ex, ey, ez = _cross(vv, (hx, hy, hz))
    ex, ey, ez = ex / mu - x / r0, ey / mu - y / r0, ez / mu - z / r0
    if not math.sqrt(ex * ex + ey * ey + ez * ez) < _COMPILED_MAX_ECCENTRICITY:
        return None
    inputs = np.empty((8, dts.size))
    inputs[:6] = np.array((x, y, z, vx, vy, vz))[:, None]
    inputs[6] = dts
    inputs[7] = mu
    out = _lagrange_cfunc()(inputs)
    return out[:3].T.copy(), out[3:].T.copy()


# --------------------------------------------------------------------------------------
# Lambert's problem (Izzo 2015)
# --------------------------------------------------------------------------------------


def _hyp2f1b(s1: float) -> float:
    """2F1(3, 1; 5/2; s1), |s1| < 1, summed until the terms no longer change the sum."""
    res = 1.0
    term = 1.0
    j = 0
    while True:
        term *= (3.0 + j) * (1.0 + j) / (2.5 + j) * s1 / (j + 1.0)
        new = res + term
        if new == res:
            return res
        res = new
        j += 1
        if j > 400:  # |s1| < 0.1 in practice, so ~16 terms; this is only a guard.
            return res


def _x_minus_sin(a: float, hyperbolic: bool) -> float:
    """a - sin(a) (or sinh(a) - a), accurate also for small a."""
    if abs(a) < 1.5:
        # Series a^3/3! -+ a^5/5! ...: the closed form would cancel for small a.
        a2 = a * a
        term = a * a2 / 6.0
        res = term
        k = 3
        sgn = 1.0 if hyperbolic else -1.0
        while True:
            term *= sgn * a2 / ((k + 1) * (k + 2))
            new = res + term
            if new == res:
                return res
            res = new
            k += 2
    return math.sinh(a) - a if hyperbolic else a - math.sin(a)


class _LambertGeom:
    """Non-dimensional Izzo quantities shared by the T(x) evaluations."""

    __slots__ = ("lam", "lam2", "lam3", "oml2")

    def __init__(self, lam: float, oml2: float) -> None:
        self.lam = lam
        self.oml2 = oml2  # 1 - lambda^2 = c / s, kept exact
        self.lam2 = lam * lam
        self.lam3 = self.lam2 * lam


def _y_of_x(g: _LambertGeom, x: float) -> float:
    # y = sqrt(1 - lambda^2 (1 - x^2)) = sqrt(c/s + lambda^2 x^2): no cancellation.
    return math.sqrt(g.oml2 + g.lam2 * x * x)


def _tof(g: _LambertGeom, x: float, y: float, n: int) -> float:
    """Non-dimensional time of flight T(x) for n complete revolutions."""
    lam = g.lam
    dist = abs(x - 1.0)
    # E = x^2 - 1 computed as (x - 1)(x + 1): exact factors, no cancellation near x = 1.
    e = (x - 1.0) * (x + 1.0)
    # eta = y - lambda x: via (1 - lambda^2) / (y + lambda x) when it would cancel.
    lx = lam * x
    eta = g.oml2 / (y + lx) if lx > 0.0 else y - lx
    if dist < 0.2:
        s1 = 0.5 * (1.0 - lam - x * eta)
        if dist < 0.01 or abs(s1) < 0.1:
            # Battin's series (Izzo eq. 20).
            q = 4.0 / 3.0 * _hyp2f1b(s1)
            t = 0.5 * (eta * eta * eta * q + 4.0 * lam * eta)
            if n:
                t += n * math.pi / abs(e) ** 1.5
            return t
        # Lagrange's expression; here lambda is far from 1 (else s1 would be small), so the
        # difference of the two (a - sin a) terms does not cancel.
        a = 1.0 / (-e)
        sq = math.sqrt(abs(e))
        if a > 0.0:
            alfa = 2.0 * math.atan2(sq, x)
            beta = 2.0 * math.asin(math.sqrt(g.lam2) * sq)
            if lam < 0.0:
                beta = -beta
            return (
                a
                * math.sqrt(a)
                * (_x_minus_sin(alfa, False) - _x_minus_sin(beta, False) + 2.0 * math.pi * n)
                * 0.5
            )
        alfa = 2.0 * math.asinh(sq)
        beta = 2.0 * math.asinh(math.sqrt(g.lam2) * sq)
        if lam < 0.0:
            beta = -beta
        return -a * math.sqrt(-a) * (_x_minus_sin(alfa, True) - _x_minus_sin(beta, True)) * 0.5
    # Lancaster's expression (Izzo eq. 18) with psi from atan2/asinh, accurate at any angle.
    sq = math.sqrt(abs(e))
    if e < 0.0:
        psi = math.atan2(sq * eta, x * y + lam * (-e)) + n * math.pi
    else:
        psi = math.asinh(sq * eta)
    # x - lambda y = (1 - lambda^2)(1 + E (1 + lambda^2)) / (x + lambda y) when it cancels.
    ly = lam * y
    xmly = g.oml2 * (1.0 + e * (1.0 + g.lam2)) / (x + ly) if x * lam > 0.0 else x - ly
    return (xmly - psi / sq) / e


def _dtdx(g: _LambertGeom, x: float, y: float, t: float) -> tuple[float, float, float]:
    """First three derivatives of T(x) (Izzo eq. 22)."""
    umx2 = (1.0 - x) * (1.0 + x)
    if umx2 == 0.0:
        umx2 = 1e-300  # x == 1 exactly: derivatives blow up, the step then goes to ~0
    lam2, lam3 = g.lam2, g.lam3
    y2 = y * y
    y3 = y2 * y
    dt = (3.0 * t * x - 2.0 + 2.0 * lam3 * x / y) / umx2
    ddt = (3.0 * t + 5.0 * x * dt + 2.0 * g.oml2 * lam3 / y3) / umx2
    dddt = (7.0 * x * ddt + 8.0 * dt - 6.0 * g.oml2 * lam2 * lam3 * x / (y3 * y2)) / umx2
    return dt, ddt, dddt


def _householder(g: _LambertGeom, t_target: float, x: float, n: int) -> float:
    """Solve T(x) = t_target with Householder's 4th-order iteration from x.

    For n = 0, T(x) decreases monotonically on (-1, inf), so the root is kept bracketed
    and a step leaving the bracket is replaced by bisection (this matters for very long
    times of flight, x -> -1, where the derivatives are huge).
    """
    lo, hi = -1.0, (math.inf if n == 0 else 1.0)
    prev = math.inf
    for _ in range(60):
        y = _y_of_x(g, x)
        t = _tof(g, x, y, n)
        delta = t - t_target
        if n == 0:
            if delta > 0.0:
                lo = max(lo, x)
            else:
                hi = min(hi, x)
        d1, d2, d3 = _dtdx(g, x, y, t)
        d12 = d1 * d1
        den = d1 * (d12 - delta * d2) + d3 * delta * delta / 6.0
        step = delta * (d12 - delta * d2 * 0.5) / den if den != 0.0 else 0.0
        new = x - step
        tol = 1e-14 * max(1.0, abs(new))
        if abs(step) <= tol:
            return new
        if not lo < new < hi:
            if hi < math.inf:
                new = 0.5 * (lo + hi)
            else:
                new = lo + 1.0 if lo < 0.0 else 2.0 * lo + 1.0
            if hi - lo <= 2e-14 * max(1.0, abs(new)):
                return new  # the bracket itself has collapsed onto the root
            prev = math.inf  # a bisection step: no convergence information
            x = new
            continue
        astep = abs(step)
        x = new
        # Two Householder steps in a row no longer shrinking: the rounding floor.
        if astep <= 1e2 * tol and astep >= prev:
            return x
        prev = astep
    if prev <= 1e-9 * max(1.0, abs(x)):
        return x
    raise RuntimeError(f"Lambert Householder iteration did not converge (x={x}, n={n})")


def _t_min(g: _LambertGeom, n: int) -> float:
    """Minimum T of the n-revolution family (Halley iterations on dT/dx = 0, from x = 0)."""
    x = 0.0
    y = _y_of_x(g, x)
    t = _tof(g, x, y, n)
    for _ in range(30):
        d1, d2, d3 = _dtdx(g, x, y, t)
        den = d2 * d2 - d1 * d3 * 0.5
        if den == 0.0:
            break
        new = x - d1 * d2 / den
        new = min(max(new, -1.0 + 1e-12), 1.0 - 1e-12)
        step = abs(new - x)
        x = new
        y = _y_of_x(g, x)
        t = _tof(g, x, y, n)
        if step < 1e-13:
            break
    return t


def _unit(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


def _cross(a: tuple, b: tuple) -> tuple[float, float, float]:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _lambert(
    r1: tuple, r2: tuple, tof: float, mu: float, hint: tuple, max_revs: int, plane_given: bool
) -> list[tuple[tuple, tuple]]:
    """Core solver on float tuples; ``hint`` is the desired angular-momentum direction."""
    x1, y1, z1 = r1
    x2, y2, z2 = r2
    n1 = math.sqrt(x1 * x1 + y1 * y1 + z1 * z1)
    n2 = math.sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    if n1 == 0.0:
        raise ValueError("r1 must be non-zero")
    if n2 == 0.0:
        raise ValueError("r2 must be non-zero")
    cx, cy, cz = x2 - x1, y2 - y1, z2 - z1
    c = math.sqrt(cx * cx + cy * cy + cz * cz)
    s = 0.5 * (n1 + n2 + c)
    if c <= 1e-15 * s:
        raise LambertDegenerateError(
            f"r1 and r2 coincide (chord {c}): the transfer plane and orbit are undefined"
        )
    ir1 = (x1 / n1, y1 / n1, z1 / n1)
    ir2 = (x2 / n2, y2 / n2, z2 / n2)
    hx, hy, hz = _cross(ir1, ir2)
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    oml2 = c / s
    lam = math.sqrt(max(0.0, 1.0 - oml2))
    if hn > _COLLINEAR_SIN:
        ih = (hx / hn, hy / hn, hz / hn)
        proj = ih[0] * hint[0] + ih[1] * hint[1] + ih[2] * hint[2]
        if abs(proj) <= _AMBIGUOUS_SENSE:
            what = "plane_normal" if plane_given else "the z axis (prograde flag)"
            raise LambertDegenerateError(
                f"{what} lies in the transfer plane: the sense of motion is undefined; "
                "pass a plane_normal with a component along r1 x r2"
            )
        if proj < 0.0:
            # Long way round (transfer angle > pi): angular momentum along -r1 x r2.
            ih = (-ih[0], -ih[1], -ih[2])
            lam = -lam
    else:
        # Collinear: the plane containing r1 whose normal is the hint made orthogonal to r1.
        d = hint[0] * ir1[0] + hint[1] * ir1[1] + hint[2] * ir1[2]
        px, py, pz = hint[0] - d * ir1[0], hint[1] - d * ir1[1], hint[2] - d * ir1[2]
        pn = math.sqrt(px * px + py * py + pz * pz)
        if pn <= 1e-8:
            raise LambertDegenerateError(
                "r1 and r2 are collinear and the plane hint (plane_normal, or +-z) is "
                "parallel to r1: the transfer plane is undefined"
            )
        ih = (px / pn, py / pn, pz / pn)
    it1 = _cross(ih, ir1)
    it2 = _unit(*_cross(ih, ir2))
    g = _LambertGeom(lam, oml2)
    t_nd = math.sqrt(2.0 * mu / (s * s * s)) * tof

    # Maximum number of revolutions for which a solution exists.
    sq_oml2 = math.sqrt(oml2)
    t00 = math.atan2(sq_oml2, lam) + lam * sq_oml2  # T(x = 0, n = 0) = acos(lam) + ...
    n_max = min(int(t_nd // math.pi), max_revs)
    if n_max > 0 and t_nd < t00 + n_max * math.pi and _t_min(g, n_max) > t_nd:
        n_max -= 1

    # Zero-revolution initial guess (Izzo eq. 30, with the PyKEP form of the middle branch).
    t1 = 2.0 / 3.0 * (1.0 - g.lam3)
    if t_nd >= t00:
        # Izzo's eq. 30 (T ~ (1 + x)^-3/2 as x -> -1); PyKEP's -(T - T00) / (T - T00 + 4)
        # starts far too close to -1 for long flights.
        x0 = (t00 / t_nd) ** (2.0 / 3.0) - 1.0
    elif t_nd <= t1:
        x0 = t1 * (t1 - t_nd) / (0.4 * (1.0 - g.lam2 * g.lam3) * t_nd) + 1.0
    else:
        x0 = (t_nd / t00) ** (math.log(2.0) / math.log(t1 / t00)) - 1.0
    xs = [_householder(g, t_nd, x0, 0)]
    for n in range(1, n_max + 1):
        tmp = ((n * math.pi + math.pi) / (8.0 * t_nd)) ** (2.0 / 3.0)
        xs.append(_householder(g, t_nd, (tmp - 1.0) / (tmp + 1.0), n))  # left branch
        tmp = ((8.0 * t_nd) / (n * math.pi)) ** (2.0 / 3.0)
        xs.append(_householder(g, t_nd, (tmp - 1.0) / (tmp + 1.0), n))  # right branch

    # Velocities (Izzo eq. 31, 32).
    gamma = math.sqrt(0.5 * mu * s)
    rho = (n1 - n2) / c
    # sigma = sqrt(1 - rho^2) from (c - n1 + n2)(c + n1 - n2) / c^2: exact near rho = +-1.
    sigma = math.sqrt(max(0.0, (c - n1 + n2) * (c + n1 - n2))) / c
    out = []
    for x in xs:
        y = _y_of_x(g, x)
        lx = lam * x
        ly = lam * y
        e = (x - 1.0) * (x + 1.0)
        # lambda y - x and y + lambda x without cancellation (see _tof).
        lymx = -g.oml2 * (1.0 + e * (1.0 + g.lam2)) / (x + ly) if x * lam > 0.0 else ly - x
        ypl = y + lx if lx >= 0.0 else g.oml2 / (y - lx)
        vr1 = gamma * (lymx - rho * (ly + x)) / n1
        vr2 = -gamma * (lymx + rho * (ly + x)) / n2
        vt = gamma * sigma * ypl
        vt1 = vt / n1
        vt2 = vt / n2
        out.append(
            (
                (
                    vr1 * ir1[0] + vt1 * it1[0],
                    vr1 * ir1[1] + vt1 * it1[1],
                    vr1 * ir1[2] + vt1 * it1[2],
                ),
                (
                    vr2 * ir2[0] + vt2 * it2[0],
                    vr2 * ir2[1] + vt2 * it2[1],
                    vr2 * ir2[2] + vt2 * it2[2],
                ),
            )
        )
    return out


def _lambert_args(r1, r2, tof, mu, plane_normal):
    mu = _check_mu(mu)
    tof = float(tof)
    if not math.isfinite(tof):
        raise ValueError(f"tof must be finite, got {tof}")
    if tof <= 0.0:
        raise ValueError(f"tof must be > 0, got {tof}")
    r1v = _vec3(r1, "r1")
    r2v = _vec3(r2, "r2")
    if plane_normal is not None:
        pn = _vec3(plane_normal, "plane_normal")
        if pn == (0.0, 0.0, 0.0):
            raise ValueError("plane_normal must be non-zero")
        pn = _unit(*pn)
    else:
        pn = None
    return r1v, r2v, tof, mu, pn


def solve_lambert(
    r1: ArrayLike3,
    r2: ArrayLike3,
    tof: float,
    mu: float,
    *,
    prograde: bool = True,
    max_revolutions: int = 0,
    plane_normal: ArrayLike3 | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Solve Lambert's problem with Izzo's (2015) algorithm.

    Parameters
    ----------
    r1, r2 : initial and final positions, shape (3,), non-zero.
    tof : time of flight, > 0.
    mu : gravitational parameter, > 0.
    prograde : angular momentum with ``h_z > 0`` if True, ``h_z < 0`` otherwise.
    max_revolutions : largest number of complete revolutions to return solutions for.
    plane_normal : optional desired angular-momentum direction.  When given it overrides
        ``prograde``: the arc whose angular momentum has a positive component along it
        is returned.  It also fixes the plane when r1 and r2 are collinear (see module doc).

    Returns
    -------
    list of ``(v1, v2)`` numpy arrays: first the zero-revolution arc, then for each
    ``n = 1 .. N`` (``N`` the smaller of ``max_revolutions`` and the largest feasible
    count) the left branch (smaller Izzo ``x``, PyKEP's order) and then the right branch
    (larger ``x``, lamberthub's ``low_path=True``).

    Raises
    ------
    ValueError for bad inputs, :class:`LambertDegenerateError` for undefined geometry.
    """
    r1v, r2v, tof, mu, pn = _lambert_args(r1, r2, tof, mu, plane_normal)
    if int(max_revolutions) != max_revolutions or max_revolutions < 0:
        raise ValueError(f"max_revolutions must be a non-negative integer, got {max_revolutions}")
    if pn is None:
        hint = (0.0, 0.0, 1.0) if prograde else (0.0, 0.0, -1.0)
    else:
        hint = pn
    sols = _lambert(r1v, r2v, tof, mu, hint, int(max_revolutions), pn is not None)
    return [(np.array(a), np.array(b)) for a, b in sols]


def lambert_delta_v(
    r1: ArrayLike3,
    v1: ArrayLike3,
    r2: ArrayLike3,
    v2: ArrayLike3,
    tof: float,
    mu: float,
    *,
    plane_normal: ArrayLike3 | None = None,
) -> tuple[float, float]:
    """Impulse magnitudes ``(|dv1|, |dv2|)`` of the zero-revolution Lambert rendezvous.

    The arc goes from state ``(r1, v1)`` to state ``(r2, v2)`` in ``tof``: ``dv1`` is
    applied at departure, ``dv2`` matches ``v2`` on arrival.  With ``plane_normal`` the
    arc's angular momentum is along it; without, both senses of motion (short and long
    way round, i.e. prograde and retrograde whenever ``h_z != 0``) are tried and the one
    with the smaller ``dv1 + dv2`` is returned.  For collinear ``r1, r2`` and no
    ``plane_normal`` the candidate planes are normal to ``+-z`` or, when ``r1`` is along
    ``z``, to ``+-(r1 x v1)``.
    """
    r1v, r2v, tof, mu, pn = _lambert_args(r1, r2, tof, mu, plane_normal)
    if pn is not None:
        return _lambert_cost(r1v, _vec3(v1, "v1"), r2v, _vec3(v2, "v2"), tof, mu, pn, True)
    a, b = lambert_delta_v_both_senses(r1, v1, r2, v2, tof, mu)
    return a if a[0] + a[1] <= b[0] + b[1] else b


def lambert_delta_v_both_senses(
    r1: ArrayLike3, v1: ArrayLike3, r2: ArrayLike3, v2: ArrayLike3, tof: float, mu: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(dv1, dv2)`` of both senses of motion of the zero-revolution Lambert rendezvous (the
    candidates :func:`lambert_delta_v` chooses from without a ``plane_normal``), so that a
    caller can rank them by its own cost."""
    r1v, r2v, tof, mu, _ = _lambert_args(r1, r2, tof, mu, None)
    v1v, v2v = _vec3(v1, "v1"), _vec3(v2, "v2")
    h = _cross(r1v, r2v)
    hn = math.sqrt(h[0] ** 2 + h[1] ** 2 + h[2] ** 2)
    n1 = math.sqrt(r1v[0] ** 2 + r1v[1] ** 2 + r1v[2] ** 2)
    n2 = math.sqrt(r2v[0] ** 2 + r2v[1] ** 2 + r2v[2] ** 2)
    if n1 == 0.0 or n2 == 0.0:
        raise ValueError("r1 must be non-zero" if n1 == 0.0 else "r2 must be non-zero")
    if hn > _COLLINEAR_SIN * n1 * n2:
        # The two senses of motion are +-(r1 x r2): no ambiguity even for polar planes.
        hint = (h[0] / hn, h[1] / hn, h[2] / hn)
    elif math.hypot(r1v[0], r1v[1]) > 1e-8 * n1:
        hint = (0.0, 0.0, 1.0)
    else:
        hv = _cross(r1v, v1v)
        if hv == (0.0, 0.0, 0.0):
            raise LambertDegenerateError(
                "r1, r2 collinear along z and v1 radial: pass plane_normal"
            )
        hint = _unit(*hv)
    opposite = (-hint[0], -hint[1], -hint[2])
    return (
        _lambert_cost(r1v, v1v, r2v, v2v, tof, mu, hint, False),
        _lambert_cost(r1v, v1v, r2v, v2v, tof, mu, opposite, False),
    )


def _lambert_cost(r1v, v1v, r2v, v2v, tof, mu, hint, given) -> tuple[float, float]:
    (a, b) = _lambert(r1v, r2v, tof, mu, hint, 0, given)[0]
    d1 = math.sqrt((a[0] - v1v[0]) ** 2 + (a[1] - v1v[1]) ** 2 + (a[2] - v1v[2]) ** 2)
    d2 = math.sqrt((b[0] - v2v[0]) ** 2 + (b[1] - v2v[1]) ** 2 + (b[2] - v2v[2]) ** 2)
    return d1, d2


# --------------------------------------------------------------------------------------
# rotating frame, integrals
# --------------------------------------------------------------------------------------


def _frame_args(r, v, t):
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    if r.shape[-1:] != (3,) or r.ndim > 2 or r.shape != v.shape:
        raise ValueError(f"r and v must both have shape (3,) or (N, 3), got {r.shape}, {v.shape}")
    t = np.asarray(t, dtype=float)
    if t.ndim > 1 or (t.ndim == 1 and (r.ndim != 2 or t.shape[0] != r.shape[0])):
        raise ValueError(f"t must be a scalar or of shape (N,), got {t.shape} for r {r.shape}")
    return r, v, t


def _rotz(x: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    out[..., 0] = c * x[..., 0] - s * x[..., 1]
    out[..., 1] = s * x[..., 0] + c * x[..., 1]
    out[..., 2] = x[..., 2]
    return out


def rotating_to_inertial(
    r_rot: np.ndarray, v_rot: np.ndarray, t: float | np.ndarray, omega: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rotating-frame state to inertial: ``r = R(wt) r_rot``, ``v = R(wt)(v_rot + W x r_rot)``.

    ``W = (0, 0, omega)``; ``R(a)`` is the rotation by ``a`` about ``+z``.  ``r_rot, v_rot``
    of shape (3,) or (N, 3), ``t`` scalar or (N,).
    """
    if isinstance(t, float | int) and len(r_rot) == 3 and np.ndim(r_rot) == 1:
        # One state: plain floats, 10x cheaper than the array path (reward code calls this).
        (x, y, z), (vx, vy, vz) = _vec3(r_rot, "r_rot"), _vec3(v_rot, "v_rot")
        c, s = math.cos(omega * t), math.sin(omega * t)
        wx, wy = vx - omega * y, vy + omega * x
        return (
            np.array((c * x - s * y, s * x + c * y, z)),
            np.array((c * wx - s * wy, s * wx + c * wy, vz)),
        )
    r, v, t = _frame_args(r_rot, v_rot, t)
    ang = omega * t
    c, s = np.cos(ang), np.sin(ang)
    w = np.empty_like(v)
    w[..., 0] = v[..., 0] - omega * r[..., 1]
    w[..., 1] = v[..., 1] + omega * r[..., 0]
    w[..., 2] = v[..., 2]
    return _rotz(r, c, s), _rotz(w, c, s)


def inertial_to_rotating(
    r_in: np.ndarray, v_in: np.ndarray, t: float | np.ndarray, omega: float
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`rotating_to_inertial`.

    ``r_rot = R(-wt) r_in``, ``v_rot = R(-wt) v_in - W x r_rot``; same shapes as there.
    """
    r, v, t = _frame_args(r_in, v_in, t)
    ang = omega * t
    c, s = np.cos(ang), -np.sin(ang)
    rr = _rotz(r, c, s)
    vr = _rotz(v, c, s)
    vr[..., 0] += omega * rr[..., 1]
    vr[..., 1] -= omega * rr[..., 0]
    return rr, vr


def orbital_energy(r: np.ndarray, v: np.ndarray, mu: float) -> float | np.ndarray:
    """Specific two-body energy ``|v|^2 / 2 - mu / |r|`` (negative for bound orbits).

    Accepts (3,) or (N, 3) arrays (returns a float or an (N,) array).
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    e = 0.5 * np.sum(v * v, axis=-1) - mu / np.linalg.norm(r, axis=-1)
    return float(e) if e.ndim == 0 else e


def jacobi_integral(
    r_rot: np.ndarray, v_rot: np.ndarray, mu: float, omega: float
) -> float | np.ndarray:
    """Jacobi integral of the rotating-frame two-body problem, energy-like sign convention.

    ``C = |v|^2 / 2 - mu / |r| - |W x r|^2 / 2`` with ``W = (0, 0, omega)``, i.e. kinetic
    energy plus the effective (gravity + centrifugal) potential, in the rotating frame.
    It is conserved by the unforced motion and equals ``E - omega . h`` (inertial energy
    minus omega times the inertial angular momentum's z component).  The CR3BP
    "Jacobi constant" in its usual normalisation is ``-2 C``.
    Accepts (3,) or (N, 3) arrays.
    """
    r = np.asarray(r_rot, dtype=float)
    v = np.asarray(v_rot, dtype=float)
    rho2 = r[..., 0] ** 2 + r[..., 1] ** 2
    c = 0.5 * np.sum(v * v, axis=-1) - mu / np.linalg.norm(r, axis=-1) - 0.5 * omega**2 * rho2
    return float(c) if c.ndim == 0 else c
