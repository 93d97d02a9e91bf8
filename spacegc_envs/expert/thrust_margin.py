"""A thrust margin: the extremal of the same landing or transfer planned for a weaker engine.

The mass-optimal solutions brake at full thrust until the end: a network that clones them has no
thrust in reserve, and every outage of the engine (the ZOH preset's missed thrust: on Psyche,
outages of 1 min at a chance of 1/15 per 15 s step, against 8 min of braking) is braking that it
cannot make up. Psyche's BC network misses c_v under missed thrust in most episodes (test split:
median 42 m/s at the event against c_v = 25 m/s).

:func:`with_thrust_margin` returns the extremal of the same problem (same start, time of
flight, target and smoothing) with the maximum thrust scaled by ``fraction``. Its examples label
"full throttle" where the plan burns at ``fraction`` T_max, so a network cloned from them, flown
with the real engine, brakes harder than its plan; the hope is that it then finds itself ahead
of the plan and coasts, following the plan's switching surface with thrust in hand for outages.
The price is propellant: on Psyche, m_f/m0 0.943090 at 0.9 T_max and 0.941775 at 0.8 against
0.944064 (planned). Measured on Psyche's BC (docs/benchmarks.md, session 17) it does not pay:
at 0.8 the over-braked flight comes to rest kilometres above the target, in states no example
covers, and flies off; at 0.95 it converges nominally with 10.7 m/s at the event (against
19.4 m/s) but the dev split's missed-thrust episodes converge no more often. It is kept, tested,
as a recipe option (``data.thrust_fraction`` in ``baselines/bc.py``): relabelling in closed loop
(``baselines/dagger.py --recipe``, which re-solves towards the margin's problem) is what would
teach the over-braked states. The margin travels with the solution
(:attr:`Solution.thrust_fraction`) to the BGOE generator and to every solver that re-solves
towards it.
"""

from __future__ import annotations

import dataclasses
import math

from spacegc_envs.expert.continuation import continue_in
from spacegc_envs.expert.shooting import Shooter
from spacegc_envs.expert.solutions import Solution, from_shooting


def with_thrust_margin(
    solution: Solution, fraction: float, step: float = 0.05, min_step: float = 1e-3
) -> Solution:
    """The extremal of ``solution``'s problem with the maximum thrust times ``fraction`` (in
    (0, 1]), at the same time of flight and smoothing, by continuation in the thrust from
    ``solution``'s costates (each shooting solve starts from the last; the step halves where
    one fails). ``fraction`` 1 returns ``solution`` itself."""
    if not (isinstance(fraction, float | int) and math.isfinite(fraction) and 0 < fraction <= 1):
        raise ValueError(f"fraction must lie in (0, 1] of the maximum thrust, got {fraction!r}")
    if solution.problem.time_optimal:
        raise ValueError(
            f"a thrust margin is for the mass-optimal cases, whose throttle varies; "
            f"{solution.scenario!r} is time-optimal (always full thrust)"
        )
    if solution.thrust_fraction != 1.0:
        raise ValueError(
            f"{solution.label!r} is already planned at {solution.thrust_fraction:g} of the thrust"
        )
    if fraction == 1:
        return solution
    target = solution.final_target()

    def solve(trial, guess):
        shooter = Shooter(
            dataclasses.replace(solution, thrust_fraction=trial).problem,
            initial_state=solution.initial_state,
            final_target=target,
        )
        return shooter.solve(
            guess / shooter.scale, solution.epsilon, tf=solution.time_of_flight, tol=1e-9
        )

    _, result = continue_in(
        solve, solution.initial_costates, 1.0, fraction, step, min_step, what="the thrust (T_max)"
    )
    planned = dataclasses.replace(solution, thrust_fraction=fraction)
    margin = from_shooting(
        planned.problem,
        result,
        label=f"{solution.label}, planned at {fraction:g} T_max".strip(", "),
        method=f"{solution.method}, then continuation in the thrust to {fraction:g} T_max",
        notes=f"a thrust margin: optimal for {fraction:g} of the scenario's maximum thrust",
        initial_state=solution.initial_state,
    )
    margin.target_offset = solution.target_offset
    margin.thrust_fraction = float(fraction)
    return margin
