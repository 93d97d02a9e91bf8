"""Screening of near-surface Taylor steps (spacegc_envs/envs/surface_screen.py): the Lipschitz
bound, the proof on polynomial steps, and screened episodes against unscreened ones."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.bodies import SurfaceModel, load_shipped_model
from spacegc_envs.envs.surface_screen import SurfaceScreen
from spacegc_envs.policies import load

LENGTH_M = 1.0e5  # the screens below work in this non-dimensional length unit


def _one_unit_model(w1, w2, radius_m=1000.0):
    """altitude = |x| - R + R w2 tanh(w1 . x / R)."""
    return SurfaceModel(
        [np.array([w1]), np.array([[w2]])],
        [np.zeros(1), np.zeros(1)],
        mean_radius_m=radius_m,
        body_name="test",
        length_unit="m",
        source_mesh="none",
        source_licence="none",
    )


def test_the_gradient_bound_is_the_exact_lipschitz_constant_of_a_one_unit_model():
    w1, w2 = np.array([3.0, -4.0, 0.0]), 0.5  # |w1| = 5: the network's gradient is at most 2.5
    model = _one_unit_model(w1, w2)
    assert model.gradient_bound() == pytest.approx(1.0 + 2.5, rel=1e-14)
    # The bound is the supremum: close to the origin along w1, tanh' = 1 and the radial
    # gradient of |x| is along w1, so the two add up.
    point = 1e-3 * w1 / 5.0
    eps = 1e-7
    gradient = np.array(
        [
            (model.altitude(point + eps * e) - model.altitude(point - eps * e)) / (2 * eps)
            for e in np.eye(3)
        ]
    )
    assert 3.5 * (1 - 1e-6) < np.linalg.norm(gradient) <= model.gradient_bound() * (1 + 1e-9)


@pytest.mark.parametrize("body", ["psyche", "67p"])
def test_the_gradient_bound_holds_on_the_shipped_models(body):
    model = load_shipped_model(body)
    bound = model.gradient_bound()
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(4000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radius = model.mean_radius_m
    points = directions * radius * rng.uniform(0.5, 2.0, (4000, 1))
    eps = 1e-4 * radius
    gradient = np.stack(
        [
            (model.altitude(points + eps * e) - model.altitude(points - eps * e)) / (2 * eps)
            for e in np.eye(3)
        ],
        axis=1,
    )
    assert np.linalg.norm(gradient, axis=1).max() < bound


def _psyche_screen():
    model = load_shipped_model("psyche")
    direction = np.array([0.3, -0.5, 0.8])
    direction /= np.linalg.norm(direction)
    level_m = 1000.0

    def altitude_along(r_m):
        return float(model.altitude(r_m * direction)) - level_m

    # The radius (m) at which the ray crosses the level, by bisection.
    low, high = 0.3 * model.mean_radius_m, 3.0 * model.mean_radius_m
    for _ in range(200):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if altitude_along(mid) < 0 else (low, mid)
    return SurfaceScreen(model, level_m, LENGTH_M), direction, high, altitude_along


def _radial_step(direction, coefficients_m, order=20):
    """Taylor coefficients (7, order + 1), non-dimensional, of a radial position polynomial
    r(tau) = sum_k coefficients_m[k] tau^k along ``direction``."""
    tc = np.zeros((7, order + 1))
    for k, c in enumerate(coefficients_m):
        tc[:3, k] = c / LENGTH_M * direction
    return tc


def test_a_step_far_above_the_level_is_cleared_and_one_that_ends_below_it_is_not():
    screen, direction, r_level, _ = _psyche_screen()
    h = 0.05
    # 20 km above, moving 1 km over the step.
    above = _radial_step(direction, [r_level + 20e3, -1e3 / h])
    assert screen.clears(above, h)
    # From 500 m above to 100 m below.
    below = _radial_step(direction, [r_level + 500.0, -600.0 / h])
    assert not screen.clears(below, h)


def test_a_dip_below_the_level_between_two_samples_is_not_cleared():
    """r(tau) a parabola from about 3 km above the level down to 5 m below it at mid-step and
    back: the mid-step falls between two of the 16 samples (K = 15), 13 m above the bottom and
    so above the level: sampling alone would clear the step; the Lipschitz reach does not."""
    screen, direction, r_level, altitude_along = _psyche_screen()
    assert screen.intervals % 2 == 1
    h, r_low = 0.05, r_level - 5.0
    r_high = r_low + 3000.0
    depth = r_high - r_low
    step = _radial_step(direction, [r_high, -4 * depth / h, 4 * depth / h**2])
    samples = np.linspace(0.0, 1.0, screen.intervals + 1)
    radii = r_high - 4 * depth * samples * (1 - samples)
    assert min(altitude_along(r) for r in radii) > 0  # every sample above the level
    assert altitude_along(r_low) < 0  # the mid-step below it
    assert not screen.clears(step, h)


def test_the_batch_screen_agrees_with_the_single_one_and_refuses_nan():
    screen, direction, r_level, _ = _psyche_screen()
    h = np.array([0.05, 0.05, 0.02, 0.05])
    steps = [
        _radial_step(direction, [r_level + 20e3, -1e3 / 0.05]),
        _radial_step(direction, [r_level + 500.0, -600.0 / 0.05]),
        _radial_step(direction, [r_level + 3000.0, 100.0 / 0.02, -50.0 / 0.02**2]),
        np.full((7, 21), np.nan),
    ]
    single = [screen.clears(tc, hk) for tc, hk in zip(steps, h, strict=True)]
    assert single == [True, False, True, False]
    batch = screen.clears(np.stack(steps, axis=2), h)
    assert batch.tolist() == single


def _fly(env, method, seed):
    """A shipped network flown in zero-order hold (the protocol's ZOH evaluation): the
    final observation, reward, time of flight, and whether it landed."""
    shipped = load(method, env.unwrapped.scenario.name)
    layers = shipped.network.unflatten(shipped.parameters)
    obs, _ = env.reset(seed=seed)
    while True:
        action = shipped.network.numpy_forward_layers(obs, layers)
        obs, reward, terminated, truncated, info = env.step(np.clip(action, -1, 1))
        if terminated or truncated:
            return obs, reward, info["time_of_flight_s"], terminated


@pytest.mark.parametrize(("env_id", "seeds"), [("SpaceGC/Psyche-v0", 3), ("SpaceGC/67P-v0", 2)])
def test_screened_landings_agree_with_unscreened_ones_to_rounding(env_id, seeds, monkeypatch):
    screened = gym.make(env_id, observation_dtype=np.float64)
    unscreened = gym.make(env_id, observation_dtype=np.float64, integrator_surface_screening=False)
    assert unscreened.unwrapped._twins == [None, None]
    screen = screened.unwrapped.terminal_events.stages[1].screen
    verdicts = []
    clears = screen.clears

    def counted(tc, h):
        verdict = clears(tc, h)
        verdicts.append(verdict)
        return verdict

    monkeypatch.setattr(screen, "clears", counted)
    for seed in range(seeds):
        a = _fly(screened, "ppo", seed)
        b = _fly(unscreened, "ppo", seed)
        assert a[3] and b[3]  # both land (the shipped network converges on these)
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-12)
        assert a[1] == pytest.approx(b[1], rel=1e-9, abs=1e-9)
        assert a[2] == pytest.approx(b[2], rel=1e-13)
    # The screen ran, cleared most near-surface steps and refused some (the landing steps).
    assert sum(verdicts) > 0.5 * len(verdicts) and not all(verdicts)
    # Same seed, same screened episode, bit for bit.
    first, again = _fly(screened, "ppo", 0), _fly(screened, "ppo", 0)
    assert np.array_equal(first[0], again[0]) and first[1:] == again[1:]


def test_screening_is_off_in_integrated_mode_and_on_the_vector_env_too():
    env = gym.make("SpaceGC/Psyche-v0", control_mode="integrated")
    assert env.unwrapped._twins == [None, None]
    vector = gym.make_vec("SpaceGC/67P-v0", num_envs=2)
    assert vector.unwrapped._pool.twins is not None
    unscreened = gym.make_vec("SpaceGC/67P-v0", num_envs=2, integrator_surface_screening=False)
    assert unscreened.unwrapped._pool.twins is None


def test_the_screened_vector_env_lands_as_the_scalar_env():
    scalar = gym.make("SpaceGC/67P-v0", observation_dtype=np.float64)
    vector = gym.make_vec("SpaceGC/67P-v0", num_envs=2, observation_dtype=np.float64)
    shipped = load("ppo", "67p")
    layers = shipped.network.unflatten(shipped.parameters)
    obs, _ = vector.reset(seed=[0, 1])
    finals = {}
    for _ in range(200):
        actions = np.clip(shipped.network.numpy_forward_layers(obs, layers), -1, 1)
        obs, _, terminated, truncated, info = vector.step(actions)
        for lane in np.flatnonzero(terminated | truncated):
            finals.setdefault(int(lane), float(info["time_of_flight_s"][lane]))
        if len(finals) == 2:
            break
    for lane, seed in ((0, 0), (1, 1)):
        _, _, time_of_flight, landed = _fly(scalar, "ppo", seed)
        assert landed
        assert finals[lane] == pytest.approx(time_of_flight, rel=1e-13)


def test_a_rendered_landing_is_the_same_episode_and_keeps_its_near_surface_path():
    plain = gym.make("SpaceGC/67P-v0", observation_dtype=np.float64)
    rendered = gym.make("SpaceGC/67P-v0", observation_dtype=np.float64, render_mode="rgb_array")
    a, b = _fly(plain, "ppo", 0), _fly(rendered, "ppo", 0)
    assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    path = rendered.unwrapped.rendered_path()
    bound = rendered.unwrapped.terminal_events.bounding_radius
    inside = np.linalg.norm(path[:, :3], axis=1) < bound
    # The dense path goes on inside the bounding sphere (screened steps keep theirs too).
    assert inside.sum() > 10
    assert np.allclose(path[-1], b[0], rtol=0, atol=1e-15)


def test_the_twins_taylor_coefficients_are_those_of_the_step_just_taken():
    """What the screen relies on: after one Taylor step with ``write_tc``, ``tc`` holds the
    step's expansion about its start (scalar and batch), which reproduces the new state at
    ``last_h``."""
    env = gym.make("SpaceGC/Psyche-v0").unwrapped
    start = np.array([0.9, 0.5, 0.3, 0.1, 0.1, 0.1, 1.0])
    twin = env._twins[1]
    twin.state[:], twin.pars[:], twin.time = start, [0.5, 1.0, 0.0, 0.0], 0.0
    twin.propagate_until(env._step_interval, max_steps=1, write_tc=True)
    tc, h = np.array(twin.tc), twin.last_h
    powers = h ** np.arange(tc.shape[1])
    assert np.array_equal(tc[:, 0], start)
    np.testing.assert_allclose(tc @ powers, twin.state, rtol=0, atol=1e-15)

    batch = gym.make_vec("SpaceGC/Psyche-v0", num_envs=32).unwrapped._pool.twins[0]
    width = batch.batch_size
    states = np.tile(start[:, None], (1, width))
    states[0] += np.linspace(0.0, 0.01, width)
    batch.state[:], batch.pars[:] = states, np.array([[0.5], [1.0], [0.0], [0.0]])
    batch.set_time(np.zeros(width))
    batch.propagate_until(np.full(width, env._step_interval), max_steps=1, write_tc=True)
    tc, h = np.array(batch.tc), np.array(batch.last_h)
    assert np.array_equal(tc[:, 0, :], states)
    for j in range(width):
        powers = h[j] ** np.arange(tc.shape[1])
        np.testing.assert_allclose(tc[:, :, j] @ powers, batch.state[:, j], rtol=0, atol=1e-15)


@pytest.mark.parametrize("value", ["no", 0, None])
def test_the_screening_option_must_be_a_bool(value):
    with pytest.raises(ValueError, match="integrator_surface_screening must be True or False"):
        gym.make("SpaceGC/Psyche-v0", integrator_surface_screening=value)
