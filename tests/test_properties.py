"""Property-based tests (hypothesis): invariants that hold for every input, not only the cases
written out elsewhere. Each test keeps its example count small (a few seconds each); the envs are
built once per module and reset for every example."""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import spacegc_envs
from spacegc_envs import astro, control
from spacegc_envs.envs import SpacecraftGuidanceEnv
from spacegc_envs.envs.batched_vector_env import BatchedVectorEnv
from spacegc_envs.wrappers import MissedThrust, make_uncertain_env

EPS = 0.05  # the coast rule's eps (spacegc_envs.control module doc)
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ENVS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])

unit_floats = st.floats(-1.0, 1.0, allow_nan=False)
# Components near zero as well: the coast rule's fade-out below eps.
small_or_unit = st.one_of(unit_floats, st.floats(-1e-3, 1e-3), st.just(0.0))


def action_of(fuel):
    return st.lists(small_or_unit, min_size=4 if fuel else 3, max_size=4 if fuel else 3)


# ------------------------------------------------------------------------------------------
# The action-to-control mapping
# ------------------------------------------------------------------------------------------
@FAST
@given(data=st.data(), fuel=st.booleans())
def test_control_mapping_bounds_and_direction(data, fuel):
    action = data.draw(action_of(fuel))
    throttle, n = control.action_to_control(action, fuel)
    tau = (action[0] + 1.0) / 2.0 if fuel else 1.0
    d = np.array(action[1:] if fuel else action)
    n = np.array(n)
    assert 0.0 <= throttle <= 1.0
    assert np.linalg.norm(n) <= 1.0
    q = float(d @ d)
    phi = q**2 / (q**2 + EPS**4)
    assert 0.0 <= phi < 1.0
    assert throttle == pytest.approx(tau * phi, rel=1e-12, abs=1e-300)
    if q == 0.0:
        assert throttle == 0.0  # a zero direction (or one whose square underflows) is a coast
        if np.all(d == 0.0):
            assert np.all(n == 0.0)
    else:
        # Parallel to d, same sense, and of length phi^(1/4).
        assert np.linalg.norm(np.cross(n, d)) <= 1e-12 * np.linalg.norm(n) * np.linalg.norm(d)
        assert n @ d > 0.0
        assert np.linalg.norm(n) == pytest.approx(phi**0.25, rel=1e-12)


@FAST
@given(fuel=st.booleans(), data=st.data())
def test_vectorised_mapping_equals_the_scalar_one_bit_for_bit(fuel, data):
    n_a = 4 if fuel else 3
    actions = data.draw(
        hnp.arrays(
            np.float64,
            st.tuples(st.integers(1, 16), st.just(n_a)),
            elements=st.one_of(unit_floats, st.floats(-1e-4, 1e-4)),
        )
    )
    throttles, directions = control.actions_to_controls(control.checked_actions(actions), fuel)
    for i, action in enumerate(actions):
        throttle, n = control.action_to_control(action, fuel)
        assert throttles[i].tobytes() == np.float64(throttle).tobytes()
        assert directions[:, i].tobytes() == np.array(n, dtype=np.float64).tobytes()


@FAST
@given(
    fuel=st.booleans(),
    bad=st.one_of(st.floats(1.0 + 1e-5, 10.0), st.floats(-10.0, -1.0 - 1e-5), st.just(math.nan)),
    index=st.integers(0, 3),
)
def test_actions_outside_the_box_are_refused_by_both_mappings(fuel, bad, index):
    action = [0.1, 0.2, 0.3, 0.4][: 4 if fuel else 3]
    action[index % len(action)] = bad
    with pytest.raises(ValueError):
        control.action_to_control(action, fuel)
    with pytest.raises(ValueError):
        control.checked_actions(np.array([action]))


# ------------------------------------------------------------------------------------------
# Frames, Kepler, Lambert
# ------------------------------------------------------------------------------------------
vectors = hnp.arrays(np.float64, 3, elements=st.floats(-10.0, 10.0))


@FAST
@given(r=vectors, v=vectors, t=st.floats(-100.0, 100.0), omega=st.floats(0.0, 3.0))
def test_frame_changes_are_inverses_and_match_a_written_rotation(r, v, t, omega):
    r_i, v_i = astro.rotating_to_inertial(r, v, t, omega)
    r_back, v_back = astro.inertial_to_rotating(r_i, v_i, t, omega)
    scale = 1.0 + np.linalg.norm(r) + np.linalg.norm(v)
    np.testing.assert_allclose(r_back, r, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(v_back, v, rtol=0, atol=1e-12 * scale * (1.0 + omega))
    # The rotation written out: r_I = R(wt) r, v_I = R(wt) (v + W x r).
    c, s = math.cos(omega * t), math.sin(omega * t)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(r_i, rot @ r, rtol=0, atol=1e-13 * scale)
    w_cross_r = np.cross([0.0, 0.0, omega], r)
    np.testing.assert_allclose(v_i, rot @ (v + w_cross_r), rtol=0, atol=1e-12 * scale)
    # The scalar fast path and the array path agree.
    r_many, v_many = astro.rotating_to_inertial(r[None], v[None], np.array([t]), omega)
    np.testing.assert_allclose(r_many[0], r_i, rtol=0, atol=1e-14 * scale)
    np.testing.assert_allclose(v_many[0], v_i, rtol=0, atol=1e-14 * scale * (1.0 + omega))


def orbit_states():
    """Two-body states (mu = 1) away from collisions: |r| in [0.5, 2], speed from 0.2 to 1.8 of
    the local escape speed (ellipses, near-parabolas and hyperbolas)."""
    direction = hnp.arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)).filter(
        lambda x: np.linalg.norm(x) > 0.1
    )
    return st.tuples(direction, direction, st.floats(0.5, 2.0), st.floats(0.2, 1.8)).map(
        lambda a: (
            a[0] / np.linalg.norm(a[0]) * a[2],
            a[1] / np.linalg.norm(a[1]) * a[3] * math.sqrt(2.0 / a[2]),
        )
    )


def periapsis(r, v):
    h = np.linalg.norm(np.cross(r, v))
    energy = 0.5 * v @ v - 1.0 / np.linalg.norm(r)
    e = math.sqrt(max(0.0, 1.0 + 2.0 * energy * h * h))
    return h * h / (1.0 + e)


@FAST
@given(state=orbit_states(), dt=st.floats(-6.0, 6.0))
def test_kepler_forward_then_back_returns_the_state(state, dt):
    r0, v0 = state
    # Keep away from near-rectilinear orbits that graze the centre (periapsis > 0.05).
    if periapsis(r0, v0) < 0.05:
        return
    r1, v1 = astro.propagate_kepler(r0, v0, dt, 1.0)
    r2, v2 = astro.propagate_kepler(r1, v1, -dt, 1.0)
    scale = max(1.0, np.linalg.norm(r1) / np.linalg.norm(r0))
    np.testing.assert_allclose(r2, r0, rtol=0, atol=1e-9 * scale * np.linalg.norm(r0))
    np.testing.assert_allclose(v2, v0, rtol=0, atol=1e-9 * scale * np.linalg.norm(v0))
    # Energy and angular momentum are conserved along the way.
    energy = lambda r, v: 0.5 * v @ v - 1.0 / np.linalg.norm(r)  # noqa: E731
    assert energy(r1, v1) == pytest.approx(energy(r0, v0), rel=1e-9, abs=1e-10)
    np.testing.assert_allclose(np.cross(r1, v1), np.cross(r0, v0), rtol=0, atol=1e-9 * scale)


@FAST
@given(
    r1=vectors,
    r2=vectors,
    tof=st.floats(0.1, 8.0),
    prograde=st.booleans(),
)
def test_lambert_arcs_reach_their_endpoint(r1, r2, tof, prograde):
    n1, n2 = np.linalg.norm(r1), np.linalg.norm(r2)
    if not (0.3 < n1 and 0.3 < n2):
        return
    # Away from collinear endpoints (the plane is undefined there).
    if np.linalg.norm(np.cross(r1, r2)) < 1e-3 * n1 * n2:
        return
    # The sense of motion given by a plane normal along +-(r1 x r2): defined for polar planes too.
    normal = np.cross(r1, r2) * (1.0 if prograde else -1.0)
    ((v1, v2),) = astro.solve_lambert(r1, r2, tof, 1.0, plane_normal=normal)
    r_end, v_end = astro.propagate_kepler(r1, v1, tof, 1.0)
    np.testing.assert_allclose(r_end, r2, rtol=0, atol=1e-8 * max(n1, n2))
    np.testing.assert_allclose(v_end, v2, rtol=0, atol=1e-8 * (1.0 + np.linalg.norm(v2)))
    assert np.cross(r1, v1) @ normal > 0.0


# ------------------------------------------------------------------------------------------
# Rewards, wrappers, batched lanes
# ------------------------------------------------------------------------------------------
@functools.cache
def env_of(env_id, **kwargs):
    return gym.make(env_id, **kwargs)


def action_sequences(n_a, max_steps):
    return st.lists(
        st.lists(unit_floats, min_size=n_a, max_size=n_a), min_size=1, max_size=max_steps
    )


@ENVS
@given(data=st.data(), env_id=st.sampled_from(spacegc_envs.env_ids()))
def test_per_step_rewards_sum_to_the_episode_total(data, env_id):
    env = env_of(env_id, episode_step_limit=4)
    s = env.unwrapped.scenario
    fuel = s.objective == "mass"
    actions = data.draw(action_sequences(4 if fuel else 3, 4))
    env.reset(seed=0)
    total, info = 0.0, {}
    for k in range(4):
        _, reward, terminated, truncated, info = env.step(np.array(actions[k % len(actions)]))
        total += reward
        if terminated or truncated:
            break
    assert terminated or truncated
    if fuel:
        # c log(m_f / m0) with c = Isp g0 from the scenario's fields, plus the Lambert r_x.
        c = s.isp_s * s.g0_m_s2
        expected = c * math.log(info["mass_kg"] / s.mass_kg) + info["terminal_reward"]
    else:
        expected = -info["time_of_flight_s"] / s.objective_time_scale_s + info["terminal_reward"]
    assert total == pytest.approx(expected, rel=1e-9, abs=1e-9)


UNCERTAINTY_KINDS = ["IC", "OD", "ZOH", "EX"]


def realisation(env, kind, actions, seed):
    """What the wrapper drew in an episode: the initial state, the observation errors, the engine
    outages or the thrust-execution errors, step by step."""
    observation, _ = env.reset(seed=seed)
    u = env.unwrapped
    drawn = [np.array(u._state, dtype=float)] if kind == "IC" else []
    if kind == "OD":
        drawn.append(np.asarray(observation, dtype=float) - np.asarray(u._observation(), float))
    for action in actions:
        observation, _, terminated, truncated, info = env.step(np.array(action))
        if kind == "OD":
            drawn.append(np.asarray(observation, dtype=float) - np.asarray(u._observation(), float))
        elif kind == "ZOH":
            drawn.append(np.array([info["missed_thrust"]], dtype=float))
        elif kind == "EX":
            drawn.append(np.array(u._control.thrust_error, dtype=float))
        if terminated or truncated:
            break
    return drawn


@ENVS
@given(
    kind=st.sampled_from(UNCERTAINTY_KINDS),
    seed=st.integers(0, 2**31 - 1),
    data=st.data(),
)
def test_wrapper_realisations_depend_only_on_the_seed(kind, seed, data):
    env = uncertain_env("SpaceGC/EarthMars-v0", kind)
    a = data.draw(action_sequences(4, 5))
    b = data.draw(action_sequences(4, 5))
    first = realisation(env, kind, a, seed)
    # Another episode in between, then the same seed with other actions: the same draws.
    env.reset(seed=seed + 1)
    env.step(np.array(b[0]))
    second = realisation(env, kind, b, seed)
    n = min(len(first), len(second))
    for x, y in zip(first[:n], second[:n], strict=True):
        if kind == "OD":
            # The error added to float32 observations: equal to float32 rounding.
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-6 * (1.0 + np.abs(x).max()))
        else:
            assert x.tobytes() == y.tobytes()


@functools.cache
def uncertain_env(env_id, kind):
    return make_uncertain_env(env_id, kind)


def test_missed_thrust_realisation_is_policy_independent_and_not_trivial():
    env = MissedThrust(gym.make("SpaceGC/EarthMars-v0"), 0.4, 2 * 8.71975 * 86400.0)
    rng = np.random.default_rng(0)
    outages = []
    for policy in range(2):
        actions = rng.uniform(-1.0, 1.0, (12, 4))
        drawn = realisation(env, "ZOH", actions, seed=123)
        outages.append(np.concatenate(drawn))
        del policy
    assert outages[0].tobytes() == outages[1].tobytes()
    assert 0 < outages[0].sum() < len(outages[0])


@functools.cache
def batched_and_scalars(scenario, mode, n):
    vector = BatchedVectorEnv(n, scenario=scenario, control_mode=mode)
    scalars = [SpacecraftGuidanceEnv(scenario, control_mode=mode) for _ in range(n)]
    return vector, scalars


@ENVS
@given(
    case=st.sampled_from(
        [
            ("gtoc11", "zoh"),
            ("earth_mars", "zoh"),
            ("psyche", "zoh"),
            ("67p", "zoh"),
            ("earth_mars", "impulsive"),
            ("psyche", "integrated"),
        ]
    ),
    data=st.data(),
)
def test_batched_lanes_equal_scalar_envs(case, data):
    scenario, mode = case
    n = 2
    vector, scalars = batched_and_scalars(scenario, mode, n)
    n_a = vector.single_action_space.shape[0]
    steps = data.draw(
        st.lists(hnp.arrays(np.float64, (n, n_a), elements=unit_floats), min_size=1, max_size=4)
    )
    vector.reset(seed=11)
    for i, env in enumerate(scalars):
        env.reset(seed=11 + i)
    for actions in steps:
        _, rewards, terminated, truncated, _ = vector.step(actions)
        for i, env in enumerate(scalars):
            _, reward, term, trunc, _ = env.step(actions[i])
            assert (bool(terminated[i]), bool(truncated[i])) == (term, trunc)
            assert rewards[i] == pytest.approx(reward, rel=1e-9, abs=1e-12)
            lane = vector.envs[i]
            np.testing.assert_allclose(np.array(lane._state), env._state, rtol=0, atol=1e-11)
        if terminated.any() or truncated.any():
            break
