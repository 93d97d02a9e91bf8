"""An aim point inside the event sphere: the fixed-time extremal that stops short of the target.

Earth-Mars' episode ends on the sphere of radius c_r about Mars and converges if the relative
speed there is below c_v = 1,000 m/s. The mass-optimal rendezvous with Mars itself crosses that
sphere still braking, at 943.6 m/s (14 days before the arrival): a network that clones it has
56 m/s of margin, and any imprecision in closed loop costs the velocity criterion (measured in
docs/benchmarks.md, sessions 6 and 15). The extremal of the same problem to a point co-moving
with Mars, ``fraction`` c_r from its centre on the side the nominal approaches from, ends its
braking inside the sphere instead: at fraction 0.6 it crosses the sphere at 599.0 m/s, 8.9 days
before the arrival, with m/m0 0.6498 (the nominal: 0.6588 there, 0.6279 at Mars). It is an extremal like the nominal
(fixed time, fixed final position and velocity, l_m(tf) = 0), so the BGOE bundles are made about
it unchanged; its target offset travels with it (:attr:`Solution.target_offset`) to every solver
that re-solves towards it (``baselines/dagger.py``).
"""

from __future__ import annotations

import math

import numpy as np

from spacegc_envs.expert.continuation import continue_in
from spacegc_envs.expert.shooting import Shooter
from spacegc_envs.expert.solutions import Solution, from_shooting, propagate_solution
from spacegc_envs.scenarios import SphereEvent, get_scenario


def sphere_crossing(solution: Solution, points: int = 20001) -> tuple[float, np.ndarray]:
    """(time, relative state (6,)) where the extremal first enters the event sphere about the
    target (non-dimensional), on a grid of ``points`` times."""
    scenario = get_scenario(solution.scenario)
    radius = scenario.event.radius_m / scenario.units.length_m
    problem = solution.problem
    t, z = propagate_solution(solution, points)
    relative = np.array([z[k, :6] - problem.target_state(t[k]) for k in range(len(t))])
    inside = np.linalg.norm(relative[:, :3], axis=1) < radius
    if not inside.any():
        raise ValueError(f"{solution.label!r} never enters the event sphere")
    k = int(np.argmax(inside))
    return float(t[k]), relative[k]


def aim_inside_sphere(solution: Solution, fraction: float, min_step: float = 1e-3) -> Solution:
    """The fixed-time extremal from ``solution``'s start to the point ``fraction`` c_r from the
    target's centre along the direction from which ``solution`` enters the sphere, co-moving
    with the target, at ``solution``'s time of flight; by continuation in the offset from
    ``solution``'s costates (a few seconds on Earth-Mars)."""
    scenario = get_scenario(solution.scenario)
    if not isinstance(scenario.event, SphereEvent) or scenario.target_motion == "fixed":
        raise ValueError(
            f"an aim point inside the sphere is for a moving target's fixed-time rendezvous "
            f"(Earth-Mars), not {scenario.name!r}"
        )
    if not (isinstance(fraction, float | int) and math.isfinite(fraction) and 0 < fraction < 1):
        raise ValueError(f"fraction must lie in (0, 1) of the event radius, got {fraction!r}")
    if solution.target_offset is not None and np.any(solution.target_offset):
        raise ValueError(f"{solution.label!r} already aims at an offset point")
    problem = solution.problem
    radius = scenario.event.radius_m / scenario.units.length_m
    tf = solution.time_of_flight
    _, relative = sphere_crossing(solution)
    direction = relative[:3] / np.linalg.norm(relative[:3])

    def offset(f: float) -> np.ndarray:  # position f c_r along the entry direction, co-moving
        return np.concatenate([f * radius * direction, np.zeros(3)])

    target = problem.target_state(tf)
    shooter = Shooter(problem, final_target=target)

    def solve(trial, guess):
        shooter.final_target = target + offset(trial)
        return shooter.solve(guess / shooter.scale, solution.epsilon, tf=tf, tol=1e-9, maxfev=80)

    _, result = continue_in(
        solve,
        solution.initial_costates,
        0.0,
        fraction,
        0.25,
        min_step,
        growth=1.5,
        what="the aim point's offset (c_r)",
    )
    aimed = from_shooting(
        problem,
        result,
        label=f"{solution.label}, aimed {fraction:g} c_r inside the event sphere".strip(", "),
        method=f"{solution.method}, then continuation in the target offset to {fraction:g} c_r",
        notes="final target: the target's state at tf plus target_offset (co-moving)",
    )
    aimed.target_offset = offset(fraction)
    return aimed
