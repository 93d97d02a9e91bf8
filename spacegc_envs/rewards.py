"""The paper's rewards (Section "Reward Function"), emitted step by step.

Each objective splits its episode total into a part that accrues during the flight, ``r_o``,
emitted in the step where it accrues (so it is causal and the episode sum is exact), and a terminal
part ``r_x``, emitted in the last step:

=========== ==================================== =========================================================
objective   per step (sums to r_o)               last step (r_x)
=========== ==================================== =========================================================
time        -dt_i / t_scale                      -log max(e_r/c_r, 1) - log max(e_v/c_v * c_r/e_r, 1)
mass        c log(m_(i+1) / m_i)  [m/s]          -sum_k (1 + log max(dv_k / dv_k_max, 1)) dv_k  [m/s]
=========== ==================================== =========================================================

with c = Isp g0, so the mass objective's per-step rewards sum to r_o = c log(m_f/m0) = -delta-v.
For the mass objective, dv_1 and dv_2 are the impulses of the Lambert arc from the final state to
the target (in the inertial frame: rotating frames are converted first), of duration
dt_L = alpha c_v m_1 / T_max (the paper's printed formula has the wrong units, see
``docs/deviations.md``), and dv_k_max = T_max dt_L / m_k, with m_2 = m_1 exp(-dv_1 / c). ``r_x`` is
the best (the cheapest arc) over a small grid of alpha (``Scenario.lambert_alpha_grid``; the
paper's alpha_L = 0.1 is its middle value) and over both senses of motion of each arc (angular
momentum along +-(r_1 x r_2): the short and the long way round). The paper leaves the sense open;
taking the spacecraft's own sense of motion instead, as this suite did before, made the penalty
jump by an order of magnitude with the approach geometry (Psyche flown at full thrust into the
1 km event 15.7 km from the target: 23,852 m/s one way, 1,630 m/s the other, at the same arc
duration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spacegc_envs import astro
from spacegc_envs.scenarios import Scenario


def time_optimal_terminal_reward(
    position_error_m: float, velocity_error_m_s: float, c_r_m: float, c_v_m_s: float
) -> float:
    """r_x of the time-optimal objective: 0 once both residuals are inside the radii."""
    e_r = max(position_error_m, 1e-300)
    return -math.log(max(e_r / c_r_m, 1.0)) - math.log(
        max(velocity_error_m_s / c_v_m_s * c_r_m / e_r, 1.0)
    )


def scenario_time_optimal_terminal_reward(
    scenario: Scenario, position_error_m: float, velocity_error_m_s: float
) -> float:
    """r_x of the time objective with the scenario's radii: c_v scaled by
    ``Scenario.reward_velocity_fraction`` (1, the paper's reward, unless a training recipe asks
    for a margin)."""
    return time_optimal_terminal_reward(
        position_error_m,
        velocity_error_m_s,
        scenario.convergence_position_m,
        scenario.convergence_velocity_m_s * scenario.reward_velocity_fraction,
    )


def lambert_penalty(
    dv_m_s: float, mass_kg: float, thrust_newton: float, duration_s: float
) -> float:
    """(1 + log max(dv / dv_max, 1)) dv with dv_max = T dt / m, written without dividing by the
    mass, which underflows to 0 after an impossible first impulse (then dv_max is infinite)."""
    ratio = dv_m_s * mass_kg / (thrust_newton * duration_s)
    return (1.0 + math.log(max(ratio, 1.0))) * dv_m_s


@dataclass(frozen=True)
class LambertTerminalReward:
    """r_x of the fuel-optimal objective, with the Lambert arc that gave it."""

    reward_m_s: float
    delta_v_1_m_s: float
    delta_v_2_m_s: float
    arc_duration_s: float


def fuel_optimal_terminal_reward(
    scenario: Scenario,
    target,
    t: float,
    position: np.ndarray,
    velocity: np.ndarray,
    mass_kg: float,
) -> LambertTerminalReward:
    """The best Lambert-arc r_x over the alpha grid and both senses of motion; state and time
    non-dimensional.

    ``target`` has ``state_at(t) -> (r, v)`` in the scenario frame (non-dimensional).
    """
    units = scenario.units
    omega = scenario.rotation_rate_rad_s * units.time_s
    r1, v1 = astro.rotating_to_inertial(position, velocity, t, omega)
    thrust = scenario.thrust_newton
    best: LambertTerminalReward | None = None
    for alpha in scenario.lambert_alpha_grid:
        duration_s = alpha * scenario.convergence_velocity_m_s * mass_kg / thrust
        duration = duration_s / units.time_s
        target_r, target_v = target.state_at(t + duration)
        r2, v2 = astro.rotating_to_inertial(target_r, target_v, t + duration, omega)
        for dv1, dv2 in astro.lambert_delta_v_both_senses(r1, v1, r2, v2, duration, 1.0):
            dv1_m_s, dv2_m_s = dv1 * units.velocity_m_s, dv2 * units.velocity_m_s
            mass_2_kg = mass_kg * math.exp(-dv1_m_s / scenario.exhaust_velocity_m_s)
            reward = -lambert_penalty(dv1_m_s, mass_kg, thrust, duration_s) - lambert_penalty(
                dv2_m_s, mass_2_kg, thrust, duration_s
            )
            if best is None or reward > best.reward_m_s:
                best = LambertTerminalReward(reward, dv1_m_s, dv2_m_s, duration_s)
    assert best is not None  # the grid is validated non-empty
    return best
