"""Does a landing extremal stay above the body? Altitude along the trajectory.

The optimal-control problems use a point-mass gravity field and do not constrain the altitude:
the shape enters only as the environments' terminal event. A solution that dips below the surface
before reaching its target would be no landing. This module samples the altitude along a stored
solution with the package's shipped surface model (:func:`spacegc_envs.bodies.load_shipped_model`);
where that is not installed it falls back to the public mesh, when a folder of them is found
(``$SPACEGC_SHARED_MESHES``; the exact signed distance of
:class:`spacegc_envs.bodies.mesh_sdf.SignedDistance`; Psyche rotated about z so that the paper's
target lies on its surface, the root near 91 degrees, see ``docs/deviations.md``).

What to do when the unconstrained optimum would pass through the body: the check reports it
(``passes_through_body``) and the solution is then not usable as it is. The check also locates
where the environment's terminal event (for 67P the model's level set through the target)
first fires along the extremal, and whether that is within the convergence radii
(``event_converged``): an extremal that dips below the level near the end lands early.
:mod:`spacegc_envs.expert.search` runs it along whole families; the state-constrained direct
method (:class:`spacegc_envs.expert.direct.DirectTranscription`, ``min_altitude_m``) gives
feasible solutions where the extremals go below ground.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from spacegc_envs.expert.solutions import Solution

_SHARED_MESHES = {
    "67p": ("67P_raw_m.obj", "m", None),
    "psyche": ("psyche_shepard2021_km.obj", "km", 91.0),
}


def _shared_mesh_dir() -> Path | None:
    candidates = [os.environ.get("SPACEGC_SHARED_MESHES", "")]
    here = Path(__file__).resolve()
    candidates += [str(p / "shared" / "meshes") for p in here.parents]
    for c in candidates:
        if c and Path(c).is_dir():
            return Path(c)
    return None


def altitude_function(body: str):
    """(altitude(points_m) -> m, description): the shipped model, else the public mesh."""
    from spacegc_envs import bodies

    try:
        model = bodies.load_shipped_model(body)
        return model.altitude, f"shipped surface model {bodies.shipped_model_path(body).name}"
    except (FileNotFoundError, ValueError):
        pass
    folder = _shared_mesh_dir()
    if folder is None or body not in _SHARED_MESHES:
        raise FileNotFoundError(f"no surface model or public mesh found for body {body!r}")
    from spacegc_envs.bodies.mesh_sdf import SignedDistance, load_mesh_m

    filename, unit, near = _SHARED_MESHES[body]
    mesh = load_mesh_m(folder / filename, unit)
    sdf = SignedDistance(mesh)
    if near is None:
        return sdf, f"public mesh {filename} (own frame)"
    from spacegc_envs.scenarios import get_scenario

    target = np.array(get_scenario(body).target_position_m)
    angle = _rotation_putting_on_surface(sdf, target, near)
    rotated = SignedDistance(load_mesh_m(folder / filename, unit, rotation_z_deg=angle))
    return rotated, f"public mesh {filename} rotated {angle:.3f} deg about z"


def _rotation_putting_on_surface(altitude, target: np.ndarray, near_deg: float) -> float:
    """The angle (deg) nearest ``near_deg`` of a rotation about +z putting ``target`` on the
    surface: altitude(Rz(-theta) target) = 0, scanned every degree and refined by Brent."""
    from scipy.optimize import brentq

    def rotated(theta_deg: np.ndarray) -> np.ndarray:
        th = np.radians(-np.atleast_1d(theta_deg))
        c, s = np.cos(th), np.sin(th)
        pts = np.stack([c * target[0] - s * target[1], s * target[0] + c * target[1]], axis=1)
        pts = np.column_stack([pts, np.full(len(th), target[2])])
        return np.asarray(altitude(pts), dtype=float)

    grid = np.arange(0.0, 361.0, 1.0)
    g = rotated(grid)
    roots = [
        brentq(lambda t: float(rotated(t)[0]), a, b, xtol=1e-10)
        for a, b, fa, fb in zip(grid[:-1], grid[1:], g[:-1], g[1:], strict=True)
        if fa * fb < 0
    ]
    if not roots:
        raise ValueError("no rotation about z puts the target on the surface")
    return min(roots, key=lambda r: abs((r - near_deg + 180.0) % 360.0 - 180.0))


def model_digest(body: str) -> str | None:
    """The first 16 hex digits of the shipped model file's SHA-256 (None without one)."""
    import hashlib

    from spacegc_envs import bodies

    try:
        path = bodies.shipped_model_path(body)
    except (FileNotFoundError, ValueError):
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def event_level_m(body: str, altitude=None) -> float:
    """The altitude (m) of the scenario's terminal event: its ``altitude_m``, or (``None``) the
    model's altitude at the target, i.e. the level set through the target as in the environment
    (:func:`spacegc_envs.envs.events.build_terminal_events`)."""
    from spacegc_envs.scenarios import get_scenario

    scenario = get_scenario(body)
    if isinstance(scenario.event.altitude_m, float):
        return float(scenario.event.altitude_m)
    if altitude is None:
        altitude = altitude_function(body)[0]
    return float(np.asarray(altitude(np.array([scenario.target_position_m]))).ravel()[0])


def revolutions(z: np.ndarray) -> float:
    """Turns of the trajectory about the body's z axis, in the body frame (unwrapped azimuth)."""
    azimuth = np.unwrap(np.arctan2(z[:, 1], z[:, 0]))
    return float(abs(azimuth[-1] - azimuth[0]) / (2.0 * np.pi))


def check_extremal(
    problem, costates0: np.ndarray, tf: float, epsilon: float, samples: int = 8001, altitude=None
) -> dict:
    """Altitude along an extremal (from x0 and its initial costates) and where the terminal event
    first fires: the first crossing of the event level, at ``samples`` equally spaced times and
    then refined (Brent) on the propagated extremal.

    Returns the minimum altitude over the whole flight (``min_altitude_m``, the end included) and
    before its last 1 % (``min_altitude_approach_m``), the final and start altitudes,
    ``passes_through_body`` (below -1 m anywhere before the end), the revolutions in the body
    frame, and the event: time, distance and speed relative to the target, mass, and
    ``event_converged`` (within the scenario's c_r and c_v). ``event_at_target`` is true when no
    sample before the end lies below the level (the event fires at the target itself).
    """
    from scipy.optimize import brentq

    scenario = problem.scenario
    body = scenario.name
    source = None
    if altitude is None:
        altitude, source = altitude_function(body)
    length = scenario.units.length_m
    n = problem.n
    t = np.linspace(0.0, tf, samples)
    ta = problem.integrator()
    ta.time = 0.0
    ta.state[:] = np.concatenate([problem.x0, costates0])
    if not problem.time_optimal:
        ta.pars[0] = epsilon
    z = ta.propagate_grid(t)[-1]
    points_m = z[:, :3] * length
    h = np.asarray(altitude(points_m), dtype=float).ravel()
    level = event_level_m(body, altitude)
    approach = t < 0.99 * tf
    worst = int(np.argmin(np.where(approach, h, np.inf)))
    target = np.array(scenario.target_position_m)
    target_v = np.array(scenario.target_velocity_m_s)
    out = {
        "samples": samples,
        "min_altitude_m": float(np.min(h)),
        "min_altitude_time_s": float(t[int(np.argmin(h))] * scenario.units.time_s),
        "min_altitude_approach_m": float(h[worst]),
        "final_altitude_m": float(h[-1]),
        "start_altitude_m": float(h[0]),
        "passes_through_body": bool(np.any(h[:-1] < -1.0)),
        "revolutions": revolutions(z),
        "event_level_m": level,
    }
    if source is not None:
        out = {"model": source, "model_sha256_16": model_digest(body), **out}
    # The first sample at or below the level (the last one sits on it: the target, or the
    # 1 km level of Psyche, which it crosses well before).
    below = np.nonzero(h[1:-1] - level <= 0.0)[0]
    if below.size == 0:
        t_event, state = tf, z[-1, :n]
        at_target = True
    else:
        i = int(below[0]) + 1
        at_target = False

        def state_at(time: float) -> np.ndarray:
            ta.time = float(t[i - 1])
            ta.state[:] = z[i - 1]
            ta.propagate_until(float(time))
            return ta.state[:n].copy()

        def excess(time: float) -> float:
            return float(np.asarray(altitude(state_at(time)[None, :3] * length)).ravel()[0]) - level

        t_event = brentq(excess, float(t[i - 1]), float(t[i]), xtol=1e-12 * tf)
        state = state_at(t_event)
    distance = float(np.linalg.norm(state[:3] * length - target))
    speed = float(np.linalg.norm(state[3:6] * scenario.units.velocity_m_s - target_v))
    out.update(
        {
            "event_time_s": float(t_event * scenario.units.time_s),
            "event_at_target": at_target,
            "event_distance_to_target_m": distance,
            "event_speed_m_s": speed,
            "event_mass_fraction": float(state[6]) if n == 7 else 1.0,
            "event_converged": bool(
                distance <= scenario.convergence_position_m
                and speed <= scenario.convergence_velocity_m_s
            ),
        }
    )
    return out


def surface_check(solution: Solution, samples: int = 8001) -> dict:
    """:func:`check_extremal` of a stored solution, with the altitudes (m) at its stored
    trajectory's times (``trajectory_altitudes_m``: cheap to recompute, so a test can tell when
    the shipped model changes under a stored check)."""
    problem = solution.problem
    altitude, source = altitude_function(problem.scenario.name)
    check = check_extremal(
        problem,
        solution.initial_costates,
        solution.time_of_flight,
        solution.epsilon,
        samples,
        altitude,
    )
    check = {"model": source, "model_sha256_16": model_digest(problem.scenario.name), **check}
    if solution.trajectory_z is not None:
        points = solution.trajectory_z[:, :3] * problem.scenario.units.length_m
        check["trajectory_altitudes_m"] = [
            round(float(v), 6) for v in np.asarray(altitude(points)).ravel()
        ]
    return check
