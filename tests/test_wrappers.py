"""Uncertainty wrappers: statistics of each error (bounds, redraw periods, probabilities),
determinism, composition, presets, and bad parameters."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs  # noqa: F401  (registers the ids)
from spacegc_envs.scenarios import DAY_S, EARTH_MARS, GTOC11
from spacegc_envs.wrappers import (
    PAPER_PRESETS,
    InitialConditionError,
    MissedThrust,
    OrbitDeterminationError,
    ThrustExecutionError,
    get_preset,
    get_presets,
    make_uncertain_env,
    sample_thrust_error,
    wrap_uncertainty,
)

FULL_THRUST = np.array([1.0, 1.0, 0.0, 0.0], dtype=np.float32)


@pytest.fixture(scope="module")
def earth_mars():
    """Earth-Mars at a 1-day step, float64 observations (exact comparisons)."""
    return gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S, observation_dtype=np.float64)


def run(env, seed, steps=None, action=FULL_THRUST):
    observation, info = env.reset(seed=seed)
    observations, infos, rewards = [observation], [info], []
    while steps is None or len(infos) <= steps:
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        infos.append(info)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), infos, np.array(rewards)


# --------------------------------------------------------------------------------- IC
def test_initial_condition_errors_are_uniform_within_bounds(earth_mars):
    env = InitialConditionError(earth_mars, 1e8, 50.0, mass_error_fraction=0.1)
    u = EARTH_MARS.units
    nominal = np.array([*EARTH_MARS.initial_position_m, *EARTH_MARS.initial_velocity_m_s])
    errors = []
    for seed in range(1500):
        observation, info = env.reset(seed=seed)
        e = info["initial_condition_error"]
        state_si = np.concatenate([observation[:3] * u.length_m, observation[3:6] * u.velocity_m_s])
        np.testing.assert_allclose(
            state_si - nominal, [*e["position_m"], *e["velocity_m_s"]], atol=1e-3
        )
        assert observation[6] * u.mass_kg == pytest.approx(u.mass_kg + e["mass_kg"], rel=1e-12)
        errors.append([*e["position_m"] / 1e8, *e["velocity_m_s"] / 50.0, e["mass_kg"] / 100.0])
    errors = np.array(errors)  # each column uniform in [-1, 1]
    assert np.all(np.abs(errors) <= 1.0)
    assert np.all(np.abs(errors).max(axis=0) > 0.99)
    np.testing.assert_allclose(errors.mean(axis=0), 0.0, atol=0.06)
    np.testing.assert_allclose(errors.var(axis=0), 1 / 3, atol=0.04)  # uniform: b^2 / 3
    # Components are independent.
    assert np.abs(np.corrcoef(errors.T) - np.eye(7)).max() < 0.1


def test_initial_condition_error_perturbs_given_initial_state(earth_mars):
    env = InitialConditionError(earth_mars, 1.0, 0.0)
    r0 = np.array([1.5e11, 0.0, 0.0])
    observation, _info = env.reset(seed=0, options={"initial_position_m": r0})
    assert np.all(np.abs(observation[:3] * EARTH_MARS.units.length_m - r0) <= 1.0 + 1e-4)


def test_initial_condition_mass_error_needs_a_mass_state():
    with pytest.raises(ValueError, match=r"mass_error_fraction=0.05"):
        InitialConditionError(gym.make("SpaceGC/GTOC11-v0"), 1.0, 1.0, mass_error_fraction=0.05)


# --------------------------------------------------------------------------------- ZOH
def test_missed_thrust_probability_and_duration(earth_mars):
    p, duration_days = 0.02, 7
    env = MissedThrust(earth_mars, p, duration_days * DAY_S)
    runs, off_steps, total = [], 0, 0
    for seed in range(20):
        _, infos, rewards = run(env, seed)
        missed = np.array([i["missed_thrust"] for i in infos[1:]])
        # An outage is physical: full throttle but no mass flow (zero delta-v reward); the last
        # step's reward also holds r_x.
        np.testing.assert_array_equal(rewards[:-1][missed[:-1]], 0.0)
        assert np.all(rewards[:-1][~missed[:-1]] < 0.0)
        off_steps += missed.sum()
        total += len(missed)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], missed.astype(int), [0]])))
        runs += [b - a for a, b in zip(edges[::2], edges[1::2], strict=True) if b < len(missed)]
    # Each outage lasts the whole duration (overlaps only lengthen it).
    assert runs and min(runs) >= duration_days
    expected = 1 - (1 - p) ** duration_days  # a step is off if an outage began in the last 7
    assert off_steps / total == pytest.approx(expected, abs=0.04)


@pytest.mark.parametrize("p, expected", [(0.0, 0.0), (1.0, 1.0)])
def test_missed_thrust_extreme_probabilities(earth_mars, p, expected):
    _, infos, _ = run(MissedThrust(earth_mars, p, DAY_S), seed=0, steps=20)
    assert np.mean([i["missed_thrust"] for i in infos[1:]]) == expected


def test_missed_thrust_duration_not_a_multiple_of_the_step(earth_mars):
    # 2.5 days from a step start at day k: steps starting at k, k+1, k+2 are off (the engine is
    # back at the first step starting at or after k + 2.5).
    _, infos, _ = run(MissedThrust(earth_mars, 1.0, 2.5 * DAY_S), seed=0, steps=5)
    assert all(i["missed_thrust"] for i in infos[1:])
    env = MissedThrust(earth_mars, 0.05, 2.5 * DAY_S)
    for seed in range(5):
        _, infos, _ = run(env, seed)
        missed = np.array([i["missed_thrust"] for i in infos[1:]], dtype=int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], missed, [0]])))
        lengths = [b - a for a, b in zip(edges[::2], edges[1::2], strict=True) if b < len(missed)]
        assert all(length >= 3 for length in lengths)


# --------------------------------------------------------------------------------- OD
def test_orbit_determination_bounds_and_true_state(earth_mars):
    b_r, b_v = 1e7, 5.0
    env = OrbitDeterminationError(earth_mars, b_r, b_v, period_s=DAY_S)
    u = EARTH_MARS.units
    errors = []
    observations, infos, _ = run(env, seed=3)
    for observation, info in zip(observations, infos, strict=True):
        true = info["true_observation"]
        e = info["orbit_determination_error"]
        seen_si = (observation - true)[:6] * np.repeat([u.length_m, u.velocity_m_s], 3)
        np.testing.assert_allclose(seen_si, e, rtol=1e-6, atol=1e-6)
        assert observation[6] == true[6]  # the mass is observed exactly
        errors.append(e / np.repeat([b_r, b_v], 3))
    errors = np.array(errors)
    assert np.all(np.abs(errors) <= 1.0) and np.abs(errors).max() > 0.98
    np.testing.assert_allclose(errors.var(axis=0), 1 / 3, atol=0.07)
    # The true dynamics are untouched: same true states as without the wrapper.
    plain, _, _ = run(earth_mars, seed=3)
    np.testing.assert_array_equal(np.array([i["true_observation"] for i in infos]), plain)


def test_orbit_determination_redraw_period(earth_mars):
    # 2.5 days with 1-day steps: redrawn for the first observation at or after 2.5, 5, 7.5, ...
    env = OrbitDeterminationError(earth_mars, 1e7, 5.0, period_s=2.5 * DAY_S)
    _, infos, _ = run(env, seed=0, steps=20)
    errors = np.array([i["orbit_determination_error"] for i in infos])
    changes = [k for k in range(1, len(errors)) if not np.array_equal(errors[k], errors[k - 1])]
    assert changes == [3, 5, 8, 10, 13, 15, 18, 20]
    # A multiple of the step: exactly every 28 steps (despite the float clock).
    env = OrbitDeterminationError(earth_mars, 1e7, 5.0, period_s=28 * DAY_S)
    _, infos, _ = run(env, seed=0, steps=90)
    errors = np.array([i["orbit_determination_error"] for i in infos])
    changes = [k for k in range(1, len(errors)) if not np.array_equal(errors[k], errors[k - 1])]
    assert changes == [28, 56, 84]


# --------------------------------------------------------------------------------- EX
@pytest.mark.parametrize("distribution", ["shell", "ball"])
def test_thrust_error_distribution(distribution):
    rng = np.random.default_rng(0)
    e = np.array([sample_thrust_error(rng, 0.1, distribution) for _ in range(40000)])
    magnitude = np.linalg.norm(e, axis=1)
    assert magnitude.max() <= 0.1 and magnitude.max() > 0.0999
    direction = e / magnitude[:, None]
    np.testing.assert_allclose(direction.mean(axis=0), 0.0, atol=0.015)  # uniform on the sphere
    np.testing.assert_allclose(direction.T @ direction / len(e), np.eye(3) / 3, atol=0.01)
    if distribution == "shell":  # magnitude uniform in [0, dT]
        assert np.median(magnitude) == pytest.approx(0.05, abs=0.002)
    else:  # uniform in the ball: P(|e| < x) = (x / dT)^3
        assert np.median(magnitude) == pytest.approx(0.1 * 0.5 ** (1 / 3), abs=0.002)


def test_thrust_execution_error_acts_on_the_dynamics_and_redraws():
    dt = DAY_S
    base = gym.make("SpaceGC/GTOC11-v0", action_interval_s=dt, observation_dtype=np.float64)
    action = np.array([0.0, 1.0, 0.0], dtype=np.float32)
    nominal, _, _ = run(base, seed=0, steps=1, action=action)
    env = ThrustExecutionError(base, 0.1, period_s=2.5 * DAY_S)
    observations, infos, _ = run(env, seed=0, steps=10, action=action)
    e = infos[1]["thrust_execution_error"]
    # First step: the velocity change is (T/m) dt (u + e) to first order (the frame turns by
    # only 0.7 degrees in a day).
    acceleration = GTOC11.thrust_newton / GTOC11.mass_kg
    dv_si = (observations[1] - nominal[1])[3:6] * GTOC11.units.velocity_m_s
    np.testing.assert_allclose(
        dv_si, acceleration * dt * e, rtol=0.05, atol=1e-3 * acceleration * dt
    )
    errors = np.array([i["thrust_execution_error"] for i in infos[1:]])
    changes = [k for k in range(1, len(errors)) if not np.array_equal(errors[k], errors[k - 1])]
    # Steps start at 0, 1, 2, ... days: redrawn at the steps starting at 3, 5, 8 days (the first
    # at or after 2.5, 5, 7.5).
    assert changes == [3, 5, 8]
    assert np.all(np.linalg.norm(errors, axis=1) <= 0.1)


# ------------------------------------------------------------------- determinism, composition
def stack(env):
    env = InitialConditionError(env, 1e8, 50.0)
    env = MissedThrust(env, 0.05, 7 * DAY_S)
    env = OrbitDeterminationError(env, 1e7, 5.0, period_s=28 * DAY_S)
    return ThrustExecutionError(env, 0.1, period_s=28 * DAY_S)


def test_same_seed_same_episode_bit_for_bit():
    def episode(seed):
        env = stack(gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S))
        observations, infos, rewards = run(env, seed)
        return observations, rewards, infos[-1]["time_of_flight_s"]

    a, b, c = episode(7), episode(7), episode(8)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] == b[2]
    assert not np.array_equal(a[0][:5], c[0][:5])


def test_unseeded_resets_continue_reproducibly(earth_mars):
    def two_episodes():
        env = InitialConditionError(earth_mars, 1e8, 50.0)
        first = env.reset(seed=11)[0]
        return first, env.reset()[0], env.reset()[0]

    a, b = two_episodes(), two_episodes()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[1], a[2])


def test_realisations_do_not_depend_on_other_wrappers(earth_mars):
    alone = OrbitDeterminationError(earth_mars, 1e7, 5.0, period_s=28 * DAY_S)
    _, infos_alone, _ = run(alone, seed=5, steps=60)
    stacked = stack(gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S))
    _, infos_stacked, _ = run(stacked, seed=5, steps=60)
    for a, b in zip(infos_alone, infos_stacked, strict=True):
        np.testing.assert_array_equal(
            a["orbit_determination_error"], b["orbit_determination_error"]
        )


def test_outage_and_execution_error_compose():
    env = gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S)
    combined = MissedThrust(ThrustExecutionError(env, 0.1, 28 * DAY_S), 0.3, DAY_S)
    _, infos, rewards = run(combined, seed=2, steps=60)
    missed = np.array([i["missed_thrust"] for i in infos[1:]])
    assert missed.any() and (~missed).any()
    np.testing.assert_array_equal(rewards[missed], 0.0)
    # With the engine on, the execution error is applied: compare with the same outages alone.
    alone = MissedThrust(gym.make("SpaceGC/EarthMars-v0", action_interval_s=DAY_S), 0.3, DAY_S)
    observations_alone, infos_alone, _ = run(alone, seed=2, steps=60)
    assert [i["missed_thrust"] for i in infos_alone[1:]] == missed.tolist()
    first_on = int(np.flatnonzero(~missed)[0]) + 1
    observations, _, _ = run(combined, seed=2, steps=60)
    assert not np.allclose(observations[first_on], observations_alone[first_on], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------- presets
def test_paper_presets():
    assert set(PAPER_PRESETS) == {"gtoc11", "earth_mars", "psyche", "67p"}
    g = get_presets("gtoc11")
    assert g.initial_conditions.position_error_m == 5e8
    assert g.initial_conditions.velocity_error_m_s == 250.0
    assert g.missed_thrust.probability_per_step == 1 / 365.25
    assert g.missed_thrust.outage_duration_s == 7 * DAY_S
    assert g.orbit_determination.period_s == 28 * DAY_S
    assert g.thrust_execution.thrust_error_fraction == 0.10
    assert [
        get_presets(n).evaluation_action_interval_s
        for n in ("gtoc11", "earth_mars", "psyche", "67p")
    ] == [
        DAY_S,
        DAY_S,
        15.0,
        60.0,
    ]
    assert get_preset("psyche", "ic").mass_error_fraction == 0.10
    assert get_preset("67p", "OD").position_error_m == 5.0
    assert get_preset("67p", "ZOH").probability_per_step == 1 / 90
    assert get_preset(EARTH_MARS, "EX").period_s == 28 * DAY_S


def test_make_uncertain_env_uses_the_evaluation_interval():
    env = make_uncertain_env("SpaceGC/EarthMars-v0", "OD")
    assert isinstance(env, OrbitDeterminationError)
    assert env.unwrapped.scenario.action_interval_s == DAY_S
    assert env.position_error_m == 1e7
    plain = make_uncertain_env("SpaceGC/GTOC11-v0", "nominal", action_interval_s=2 * DAY_S)
    assert plain.unwrapped.scenario.action_interval_s == 2 * DAY_S
    assert isinstance(wrap_uncertainty(plain, "ZOH"), MissedThrust)


# --------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "make, message",
    [
        (lambda e: MissedThrust(e, -0.1, DAY_S), "probability_per_step.*-0.1"),
        (lambda e: MissedThrust(e, 1.5, DAY_S), "probability_per_step.*1.5"),
        (lambda e: MissedThrust(e, 0.1, -1.0), "outage_duration_s.*-1.0"),
        (lambda e: InitialConditionError(e, -5.0, 1.0), "position_error_m.*-5.0"),
        (lambda e: InitialConditionError(e, 1.0, math.nan), "velocity_error_m_s.*nan"),
        (lambda e: InitialConditionError(e, 1.0, 1.0, 1.2), "mass_error_fraction.*1.2"),
        (lambda e: OrbitDeterminationError(e, 1.0, 1.0, period_s=0.0), "period_s.*0.0"),
        (lambda e: OrbitDeterminationError(e, "a", 1.0, period_s=1.0), "position_error_m.*'a'"),
        (lambda e: ThrustExecutionError(e, 1.5, DAY_S), "thrust_error_fraction.*1.5"),
        (lambda e: ThrustExecutionError(e, 0.1, DAY_S, distribution="cube"), "distribution 'cube'"),
    ],
)
def test_bad_parameters_raise_clear_errors(earth_mars, make, message):
    with pytest.raises(ValueError, match=message):
        make(earth_mars)


def test_unknown_preset_or_kind():
    with pytest.raises(ValueError, match="no uncertainty presets for scenario 'venus'"):
        get_presets("venus")
    with pytest.raises(ValueError, match="unknown uncertainty kind 'XY'"):
        get_preset("gtoc11", "XY")


# --------------------------------------------------------------------------- integrated mode
@pytest.fixture(scope="module")
def integrated_gtoc11():
    return gym.make(
        "SpaceGC/GTOC11-v0",
        control_mode="integrated",
        action_interval_s=10 * DAY_S,
        observation_dtype=np.float64,
    )


def fly_network(env, seed, steps):
    """Observations of ``steps`` steps of the integrated network itself (its mean action)."""
    observation, _ = env.reset(seed=seed)
    observations = [observation]
    for _ in range(steps):
        observation, *_ = env.step(env.unwrapped.network_action())
        observations.append(observation)
    return np.array(observations)


def test_ic_ex_and_missed_thrust_apply_in_integrated_mode(integrated_gtoc11):
    env = integrated_gtoc11
    plain = fly_network(env, 0, 3)
    # IC: a perturbed start (reset options), within the bounds.
    perturbed = fly_network(InitialConditionError(env, 1e9, 0.0), 0, 3)
    offset_m = (perturbed[0] - plain[0])[:3] * GTOC11.units.length_m
    assert np.all(np.abs(offset_m) <= 1e9 + 1.0) and np.abs(offset_m).max() > 1e6
    # EX: the same start, a different thrust.
    executed = fly_network(ThrustExecutionError(env, 0.1, None), 0, 3)
    np.testing.assert_array_equal(executed[0], plain[0])
    assert not np.allclose(executed[1], plain[1], rtol=0, atol=1e-12)
    # Missed thrust with p = 1: the engine is off, as in a coast of the zero-order-hold env.
    outage = fly_network(MissedThrust(env, 1.0, DAY_S), 0, 3)
    coast_env = gym.make(
        "SpaceGC/GTOC11-v0", action_interval_s=10 * DAY_S, observation_dtype=np.float64
    )
    coast, _, _ = run(coast_env, seed=0, steps=3, action=np.zeros(3, dtype=np.float32))
    np.testing.assert_allclose(outage, coast, rtol=1e-11, atol=1e-13)
