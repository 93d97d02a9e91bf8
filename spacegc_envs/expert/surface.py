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
(``passes_through_body``) and the solution is then not usable as it is; none of the stored
nominal solutions does (see README), so no state constraint is implemented.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from spacegc_envs.expert.solutions import Solution, propagate_solution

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


def surface_check(solution: Solution, samples: int = 2001) -> dict:
    """Minimum altitude along the trajectory (excluding the last 1 % of the flight, where it
    lands), altitude at the end, and whether it passes through the body."""
    scenario = solution.problem.scenario
    body = scenario.name
    altitude, source = altitude_function(body)
    t, z = propagate_solution(solution, samples)
    points_m = z[:, :3] * scenario.units.length_m
    h = np.asarray(altitude(points_m), dtype=float).ravel()
    approach = t < 0.99 * solution.time_of_flight
    worst = int(np.argmin(np.where(approach, h, np.inf)))
    # Below the surface anywhere before the end (1 m: the sampling and model tolerance)?
    below = bool(np.any(h[:-1] < -1.0))
    event = {}
    if isinstance(scenario.event.altitude_m, float):
        crossed = np.nonzero(h < scenario.event.altitude_m)[0]
        if crossed.size:
            i = int(crossed[0])
            target = np.array(scenario.target_position_m)
            event = {
                "event_altitude_m": scenario.event.altitude_m,
                "event_time_s": float(t[i] * scenario.units.time_s),
                "event_distance_to_target_m": float(np.linalg.norm(points_m[i] - target)),
                "event_mass_fraction": float(z[i, 6]),
            }
    return {
        "model": source,
        "samples": samples,
        "min_altitude_m": float(h[worst]),
        "min_altitude_time_s": float(t[worst] * scenario.units.time_s),
        "final_altitude_m": float(h[-1]),
        "start_altitude_m": float(h[0]),
        "passes_through_body": below,
        **event,
    }
