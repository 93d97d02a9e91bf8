"""The paper's terminal rewards: the time-optimal log form and the Lambert-arc fuel form, the
latter checked against lamberthub (an independent Lambert solver) with the frame change by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spacegc_envs.rewards import (
    fuel_optimal_terminal_reward,
    scenario_time_optimal_terminal_reward,
    time_optimal_terminal_reward,
)
from spacegc_envs.scenarios import EARTH_MARS, GTOC11, PSYCHE
from spacegc_envs.targets import FixedTarget, KeplerTarget

lamberthub = pytest.importorskip("lamberthub")


@pytest.mark.parametrize(
    "e_r, e_v, expected",
    [
        (0.5, 0.5, 0.0),  # converged: no penalty
        (2.0, 0.1, -math.log(2.0)),
        (1.0, 3.0, -math.log(3.0)),
        # Far away the velocity radius grows with the distance: c_v e_r / c_r.
        (4.0, 8.0, -math.log(4.0) - math.log(2.0)),
    ],
)
def test_time_optimal_terminal_reward(e_r, e_v, expected):
    assert time_optimal_terminal_reward(e_r, e_v, 1.0, 1.0) == pytest.approx(expected, abs=1e-15)


def test_the_reward_velocity_fraction_penalises_inside_the_convergence_box():
    c_r, c_v = GTOC11.convergence_position_m, GTOC11.convergence_velocity_m_s
    e_v = 0.85 * c_v  # converged for the protocol
    assert scenario_time_optimal_terminal_reward(GTOC11, c_r, e_v) == 0.0  # the paper's reward
    margin = GTOC11.replace(reward_velocity_fraction=0.8)
    assert scenario_time_optimal_terminal_reward(margin, c_r, e_v) == pytest.approx(
        -math.log(0.85 / 0.8), rel=1e-14
    )
    assert scenario_time_optimal_terminal_reward(margin, c_r, 0.75 * c_v) == 0.0


@pytest.mark.parametrize("fraction", [0.0, 1.5, float("nan")])
def test_a_reward_velocity_fraction_outside_0_1_is_refused(fraction):
    with pytest.raises(ValueError, match="reward_velocity_fraction must be in"):
        GTOC11.replace(reward_velocity_fraction=fraction)


def test_the_reward_velocity_fraction_is_refused_for_the_mass_objective():
    with pytest.raises(ValueError, match="time objective only"):
        PSYCHE.replace(reward_velocity_fraction=0.9)


def reference_penalty(dv, mass, thrust, duration):
    dv_max = thrust * duration / mass
    return (1 + math.log(max(dv / dv_max, 1))) * dv


def reference_lambert_rewards(scenario, r1, v1, r2, v2, duration_s, mass):
    """The r_x of one arc duration in each sense of motion (``prograde`` True and False), with
    lamberthub's Izzo solver: ``[(reward, dv1, dv2), (reward, dv1, dv2)]``."""
    u = scenario.units
    out = []
    for prograde in (True, False):
        v1_arc, v2_arc = lamberthub.izzo2015(
            1.0, r1, r2, duration_s / u.time_s, prograde=prograde, atol=1e-12, rtol=1e-12
        )
        dv1 = np.linalg.norm(v1_arc - v1) * u.velocity_m_s
        dv2 = np.linalg.norm(v2 - v2_arc) * u.velocity_m_s
        mass_2 = mass * math.exp(-dv1 / scenario.exhaust_velocity_m_s)
        reward = -reference_penalty(
            dv1, mass, scenario.thrust_newton, duration_s
        ) - reference_penalty(dv2, mass_2, scenario.thrust_newton, duration_s)
        out.append((reward, dv1, dv2))
    return out


def test_earth_mars_lambert_reward_matches_lamberthub():
    u = EARTH_MARS.units
    target = KeplerTarget(
        np.array(EARTH_MARS.target_position_m) / u.length_m,
        np.array(EARTH_MARS.target_velocity_m_s) / u.velocity_m_s,
    )
    t = 330 * 86400.0 / u.time_s
    mars_r, mars_v = target.state_at(t)
    # A spacecraft 500,000 km from Mars, 800 m/s off its velocity, in Mars' orbital plane.
    position = mars_r + np.array([3.0e-3, -1.0e-3, 0.0])
    velocity = mars_v + np.array([0.0, 800.0, 0.0]) / u.velocity_m_s
    mass = 640.0
    ours = fuel_optimal_terminal_reward(EARTH_MARS, target, t, position, velocity, mass)
    candidates = []
    for alpha in EARTH_MARS.lambert_alpha_grid:
        duration_s = alpha * EARTH_MARS.convergence_velocity_m_s * mass / EARTH_MARS.thrust_newton
        r2, v2 = target.state_at(t + duration_s / u.time_s)
        candidates += [
            (*arc, duration_s)
            for arc in reference_lambert_rewards(
                EARTH_MARS, position, velocity, r2, v2, duration_s, mass
            )
        ]
    best = max(candidates, key=lambda c: c[0])
    assert ours.reward_m_s == pytest.approx(best[0], rel=1e-9)
    assert ours.delta_v_1_m_s == pytest.approx(best[1], rel=1e-9)
    assert ours.delta_v_2_m_s == pytest.approx(best[2], rel=1e-9)
    assert ours.arc_duration_s == best[3]
    assert ours.reward_m_s < -100.0  # a real penalty, not zero by accident


def test_landing_lambert_reward_uses_the_inertial_frame():
    u = PSYCHE.units
    omega = PSYCHE.rotation_rate_rad_s * u.time_s
    target = FixedTarget(np.array(PSYCHE.target_position_m) / u.length_m, np.zeros(3))
    t = 2500.0 / u.time_s
    position = target.position + np.array([1500.0, -800.0, 300.0]) / u.length_m
    velocity = np.array([-10.0, 5.0, -3.0]) / u.velocity_m_s
    mass = 335.0
    ours = fuel_optimal_terminal_reward(PSYCHE, target, t, position, velocity, mass)

    def to_inertial(r, v, time):
        c, s = math.cos(omega * time), math.sin(omega * time)
        rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return rotation @ r, rotation @ (v + np.cross([0, 0, omega], r))

    r1, v1 = to_inertial(position, velocity, t)
    rewards = []
    for alpha in PSYCHE.lambert_alpha_grid:
        duration_s = alpha * PSYCHE.convergence_velocity_m_s * mass / PSYCHE.thrust_newton
        r2, v2 = to_inertial(target.position, np.zeros(3), t + duration_s / u.time_s)
        rewards += [
            arc[0] for arc in reference_lambert_rewards(PSYCHE, r1, v1, r2, v2, duration_s, mass)
        ]
    assert ours.reward_m_s == pytest.approx(max(rewards), rel=1e-9)
    assert ours.reward_m_s < -100.0


def test_lambert_reward_is_finite_for_an_impossible_end_state():
    """An episode ending 2 AU from Mars: the first impulse empties the tank; r_x stays finite."""
    u = EARTH_MARS.units
    target = KeplerTarget(
        np.array(EARTH_MARS.target_position_m) / u.length_m,
        np.array(EARTH_MARS.target_velocity_m_s) / u.velocity_m_s,
    )
    result = fuel_optimal_terminal_reward(
        EARTH_MARS, target, 3.0, np.array([-1.0, 0.5, 0.0]), np.array([0.1, -1.0, 0.0]), 300.0
    )
    assert math.isfinite(result.reward_m_s) and result.reward_m_s < -1e6


def test_the_terminal_reward_takes_the_cheaper_sense_of_motion():
    """The reported case: Psyche flown at full thrust toward the body until the 1 km event,
    15.7 km from the target. The arc in the spacecraft's own sense of motion cost 23,852 m/s,
    the other sense 1,630 m/s (lamberthub, same duration): the reward must take the cheaper."""
    import gymnasium as gym

    env = gym.make("SpaceGC/Psyche-v0")
    env.reset(seed=0)
    toward_body = -np.array(PSYCHE.initial_position_m) / np.linalg.norm(PSYCHE.initial_position_m)
    while True:
        *_, terminated, truncated, info = env.step(np.array([1.0, *toward_body]))
        if terminated or truncated:
            break
    assert info["outcome"] == "target_event"
    base = env.unwrapped
    u = PSYCHE.units
    omega = PSYCHE.rotation_rate_rad_s * u.time_s
    t = info["time_of_flight_s"] / u.time_s
    state = base._state
    c, s_ = math.cos(omega * t), math.sin(omega * t)
    rotation = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    r1 = rotation @ state[:3]
    v1 = rotation @ (state[3:6] + np.cross([0, 0, omega], state[:3]))
    duration_s = info["lambert_arc_duration_s"]
    target_r = np.array(PSYCHE.target_position_m) / u.length_m
    t2 = t + duration_s / u.time_s
    c2, s2 = math.cos(omega * t2), math.sin(omega * t2)
    rotation2 = np.array([[c2, -s2, 0], [s2, c2, 0], [0, 0, 1]])
    r2, v2 = rotation2 @ target_r, rotation2 @ np.cross([0, 0, omega], target_r)
    arcs = reference_lambert_rewards(PSYCHE, r1, v1, r2, v2, duration_s, info["mass_kg"])
    cheaper, dearer = sorted(arcs, key=lambda arc: -arc[0])
    assert dearer[1] + dearer[2] > 5 * (cheaper[1] + cheaper[2])  # the geometry of the report
    assert sum(info["lambert_delta_v_m_s"]) == pytest.approx(cheaper[1] + cheaper[2], rel=1e-8)
    assert info["terminal_reward"] >= cheaper[0] - 1e-6 * abs(cheaper[0])


def test_an_environment_made_with_a_reward_velocity_fraction_pays_it_at_the_event():
    """The shipped GTOC11 network reaches the event converged at about 415 m/s (c_v 500): no
    terminal penalty with the paper's reward, -log(e_v / 400) with a fraction of 0.8."""
    import gymnasium as gym

    import spacegc_envs  # noqa: F401  (registration)

    terminal = {}
    for fraction in (1.0, 0.8):
        env = gym.make(
            "SpaceGC/GTOC11-v0",
            control_mode="integrated",
            network="bc",
            reward_velocity_fraction=fraction,
        )
        env.reset(seed=0)
        while True:
            *_, terminated, truncated, info = env.step(env.unwrapped.network_action())
            if terminated or truncated:
                break
        assert info["converged"] and 400.0 < info["velocity_error_m_s"] < 500.0
        terminal[fraction] = (info["terminal_reward"], info["velocity_error_m_s"])
    # The event stops the flight on the c_r sphere, to rounding: e_r / c_r - 1 is about 1e-14,
    # and the paper's -log max(e_r / c_r, 1) is that much below zero.
    assert terminal[1.0][0] == pytest.approx(0.0, abs=1e-12)
    reward, e_v = terminal[0.8]
    assert reward == pytest.approx(-math.log(e_v / 400.0), rel=1e-12)
