"""Not a test (pytest does not collect it): how far each astro mutant's results are from the
original code's, for docs/mutation.md's "no measurable difference" survivors.

For each mutant named on stdin, the largest relative difference from the unmutated code over a
fixed benchmark of 542 calls (Kepler propagation of every kind of conic, in canonical and SI units,
nearly radial hyperbolas, propagate_kepler_many, Lambert arcs up to 3 revolutions, short and
nearly collinear arcs, lambert_delta_v, the frame changes and integrals), and any call whose
outcome (a result or an exception) changed. Run it from mutmut's mutants directory after a run:

    cd /tmp/spacegc-envs-mutants && mutmut results --all true | grep astro | grep survived \
        | cut -d: -f1 | python /path/to/repo/tests/mutation_astro_difference.py
"""

import math
import sys

import numpy as np

sys.path.insert(0, ".")
from mutmut.mutation.trampoline import set_mutant_under_test

from spacegc_envs import astro

rng = np.random.default_rng(7)
cases = []


def conic(e_lo, e_hi, mu=1.0, scale=1.0):
    # random 3D conic: periapsis q, eccentricity e
    e = rng.uniform(e_lo, e_hi)
    q = rng.uniform(0.5, 2.0) * scale
    nu = rng.uniform(-2.5, 2.5) if e >= 1 else rng.uniform(-math.pi, math.pi)
    if e > 1:
        nu = rng.uniform(-0.9, 0.9) * math.acos(-1 / e)
    p = q * (1 + e)
    r = p / (1 + e * math.cos(nu))
    rp = np.array([r * math.cos(nu), r * math.sin(nu), 0.0])
    vp = math.sqrt(mu / p) * np.array([-math.sin(nu), e + math.cos(nu), 0.0])
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ rp, Q @ vp


for mu, scale in [(1.0, 1.0), (3.986004418e14, 7e6)]:
    T = 2 * math.pi * math.sqrt(scale**3 / mu)
    for lo, hi in [
        (0, 0.1),
        (0.1, 0.8),
        (0.8, 0.99),
        (0.99, 0.99999),
        (0.99999, 1.00001),
        (1.00001, 1.01),
        (1.01, 2),
        (2, 30),
    ]:
        for _ in range(6):
            r, v = conic(lo, hi, mu, scale)
            for dt in (
                rng.uniform(-3, 3) * T,
                rng.uniform(-50, 50) * T,
                rng.uniform(-0.01, 0.01) * T,
            ):
                cases.append(("kepler", (r, v, dt, mu)))
    # near-radial hyperbolas (3D), through periapsis, long times
    for _ in range(12):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        r0 = Q @ np.array([rng.uniform(5, 50), 0, 0]) * scale
        vinf2 = 10 ** rng.uniform(-2, 1)
        speed = math.sqrt(vinf2 + 2 / (np.linalg.norm(r0) / scale)) * math.sqrt(mu / scale)
        ang = rng.uniform(1e-4, 0.08)
        v0 = Q @ np.array([-math.cos(ang), math.sin(ang), 0]) * speed
        for dt in (
            rng.uniform(0.1, 3) * np.linalg.norm(r0) / speed,
            -rng.uniform(0.1, 3) * np.linalg.norm(r0) / speed,
            1e6 * T,
            rng.uniform(1, 2) * np.linalg.norm(r0) / speed,
        ):
            cases.append(("kepler", (r0, v0, dt, mu)))
    for _ in range(10):
        r, v = conic(0.0, 0.79, mu, scale)
        cases.append(("many", (r, v, np.linspace(-2 * T, 3 * T, 7), mu)))
    for _ in range(4):
        r, v = conic(0.8, 3.0, mu, scale)
        cases.append(("many", (r, v, np.linspace(-0.2 * T, 0.3 * T, 5), mu)))
for _ in range(80):
    r1 = rng.normal(size=3)
    r2 = rng.normal(size=3)
    r1 *= rng.uniform(0.3, 3) / np.linalg.norm(r1)
    r2 *= rng.uniform(0.3, 3) / np.linalg.norm(r2)
    tof = 10 ** rng.uniform(-2, 1.7)
    cases.append(
        ("lambert", (r1, r2, tof, 1.0, dict(prograde=bool(rng.integers(2)), max_revolutions=3)))
    )
for _ in range(10):  # short arcs, lambda -> 1, and near-collinear
    r1 = rng.normal(size=3)
    r1 /= np.linalg.norm(r1)
    r2 = r1 + rng.normal(size=3) * 10 ** rng.uniform(-7, -2)
    cases.append(("lambert", (r1, r2, 10 ** rng.uniform(-1, 1.5), 1.0, dict(max_revolutions=2))))
    r2 = -r1 * rng.uniform(0.5, 2) + rng.normal(size=3) * 1e-9
    cases.append(
        (
            "lambert",
            (r1, r2, 10 ** rng.uniform(-0.5, 1.5), 1.0, dict(plane_normal=rng.normal(size=3))),
        )
    )
for _ in range(20):
    r1, r2, v1, v2 = (rng.normal(size=3) for _ in range(4))
    cases.append(("dv", (r1, v1, r2, v2, 10 ** rng.uniform(-1, 1), 1.0)))
for _ in range(5):
    r = rng.normal(size=(4, 3))
    v = rng.normal(size=(4, 3))
    t = rng.normal(size=4)
    cases.append(("frames", (r, v, t, rng.normal())))
    cases.append(("frames", (r[0], v[0], float(t[0]), rng.normal())))


def run(kind, args):
    if kind == "kepler":
        return np.concatenate(astro.propagate_kepler(*args))
    if kind == "many":
        return np.concatenate([a.ravel() for a in astro.propagate_kepler_many(*args)])
    if kind == "lambert":
        *a, kw = args
        return np.concatenate(
            [np.concatenate(s) for s in astro.solve_lambert(*a, **kw)]
            + [np.array([len(astro.solve_lambert(*a, **kw))])]
        )
    if kind == "dv":
        return np.array(astro.lambert_delta_v(*args))
    if kind == "frames":
        a = astro.rotating_to_inertial(*args)
        b = astro.inertial_to_rotating(*args)
        r, v = args[0], args[1]
        return np.concatenate(
            [
                np.ravel(x)
                for x in (
                    *a,
                    *b,
                    np.atleast_1d(astro.jacobi_integral(r, v, 1.0, args[3])),
                    np.atleast_1d(astro.orbital_energy(r, v, 1.0)),
                )
            ]
        )


def evaluate():
    out = []
    for kind, args in cases:
        try:
            out.append(run(kind, args))
        except Exception as e:
            out.append(type(e).__name__ + ":" + str(e)[:60])
    return out


set_mutant_under_test("")
base = evaluate()
nerr = sum(isinstance(b, str) for b in base)
print(f"# {len(cases)} cases, {nerr} raise in the original", flush=True)
for name in sys.stdin.read().split():
    name = name.rstrip(":")
    astro._LAGRANGE_CFUNC.clear()
    set_mutant_under_test(name)
    got = evaluate()
    set_mutant_under_test("")
    worst, where, other = 0.0, None, []
    for i, (b, g) in enumerate(zip(base, got, strict=True)):
        if isinstance(b, str) or isinstance(g, str):
            if (b if isinstance(b, str) else "ok") != (g if isinstance(g, str) else "ok"):
                other.append(
                    (
                        cases[i][0],
                        b if isinstance(b, str) else "ok",
                        g if isinstance(g, str) else "ok",
                    )
                )
            continue
        if b.shape != g.shape:
            other.append((cases[i][0], "shape"))
            continue
        d = (
            np.max(np.abs(g - b) / np.maximum(np.abs(b), np.max(np.abs(b)) * 1e-3 + 1e-300))
            if b.size
            else 0.0
        )
        if not np.isfinite(d):
            d = math.inf
        if d > worst:
            worst, where = d, cases[i][0]
    print(
        f"{name} worst_rel={worst:.2e} ({where}) changed_outcomes={len(other)} {other[:2]}",
        flush=True,
    )
