"""The landings' two event stages: the bounding sphere contains the level set, and handing the
state between stages gives the same episode as one integrator carrying the surface event."""

from __future__ import annotations

import gymnasium as gym
import heyoka as hy
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.dynamics import make_integrator
from spacegc_envs.envs.events import EXIT_SPHERE_MARGIN
from spacegc_envs.guidance import ZemZevGuidance

LANDINGS = ["SpaceGC/Psyche-v0", "SpaceGC/67P-v0"]


@pytest.mark.parametrize("env_id", LANDINGS)
def test_bounding_sphere_contains_the_event_level_set(env_id):
    events = gym.make(env_id).unwrapped.terminal_events
    model, level = events.surface_model, events.surface_level_m
    radius_m = events.bounding_radius * gym.make(env_id).unwrapped.units.length_m
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(100_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    assert model.altitude(directions * radius_m).min() > level
    # And it is not absurdly loose: 10 % inside it, the level set is crossed somewhere.
    assert model.altitude(directions * 0.9 * radius_m).min() < level


def fly_guidance(env):
    guidance = ZemZevGuidance(env.unwrapped.scenario)
    obs, info = env.reset(seed=0)
    controls, stages = [], []
    while True:
        action = guidance(obs, info["time_of_flight_s"])
        obs, _, terminated, truncated, info = env.step(action)
        controls.append(np.array(env.unwrapped._integrator.pars[:4]))
        stages.append(env.unwrapped._stage)
        if terminated or truncated:
            return info, controls, stages


@pytest.mark.parametrize("env_id", LANDINGS)
def test_stage_hand_over_gives_the_single_integrator_episode(env_id):
    env = gym.make(env_id)
    info, controls, stages = fly_guidance(env)
    assert info["outcome"] == "target_event"
    assert stages[0] == 0 and stages[-1] == 1  # the episode did cross into the near stage

    # Reference: one integrator with the surface event, replaying the same controls.
    u = env.unwrapped
    x, y, z = hy.make_vars("x", "y", "z")
    length = u.units.length_m
    altitude = u.terminal_events.surface_model.altitude_expression(
        length * x, length * y, length * z
    )
    surface = (
        (altitude - u.terminal_events.surface_level_m) / length,
        hy.event_direction.negative,
    )
    ta = make_integrator(u.constants, terminal_events=[surface], compact_mode=True)
    ta.state[:] = u._initial_state
    dt = u._step_interval
    for k, pars in enumerate(controls):
        ta.pars[:] = pars
        outcome = ta.propagate_until((k + 1) * dt)[0]
        if outcome != hy.taylor_outcome.time_limit:
            break
    assert int(outcome) == -1 and k == len(controls) - 1
    assert ta.time * u.units.time_s == pytest.approx(info["time_of_flight_s"], rel=1e-12)
    np.testing.assert_allclose(ta.state, u._state, rtol=0, atol=1e-11 * np.abs(ta.state).max())


def test_a_failed_landing_integration_names_its_stage_and_altitude():
    env = gym.make("SpaceGC/67P-v0")
    env.reset(seed=0)
    base = env.unwrapped
    # At the body's centre, inside it: point-mass gravity makes the state non-finite.
    base._state[:6] = [1e-9, 0.0, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(RuntimeError) as failure:
        env.step(np.zeros(4))
    message = str(failure.value)
    assert "the integration failed" in message and "in event stage 0 of 2" in message
    centre = float(base.terminal_events.surface_model.altitude(np.zeros(3)))
    assert centre < -100.0 and f"at altitude {centre:.1f} m" in message


@pytest.mark.parametrize("env_id", LANDINGS)
def test_the_near_stage_is_left_clear_of_the_entry_sphere(env_id):
    # Handed back on the entry sphere itself, rounding would decide the sign of the entry
    # event's function: a grazing exit that turned back in could go on in the far stage, which
    # has no surface event, into the body. The exit sphere is larger, so the far stage starts
    # clearly outside.
    u = gym.make(env_id).unwrapped
    events, b = u.terminal_events, u.terminal_events.bounding_radius
    far, near = events.stages
    [entry] = [e for e, name in zip(far.events, far.outcomes, strict=True) if name == "stage:1"]
    [leave] = [e for e, name in zip(near.events, near.outcomes, strict=True) if name == "stage:0"]
    x, y, z = hy.make_vars("x", "y", "z")
    functions = hy.cfunc([entry[0], leave[0]], vars=[x, y, z])
    on_exit_sphere = np.array([b * (1.0 + EXIT_SPHERE_MARGIN), 0.0, 0.0])
    entry_value, leave_value = functions(on_exit_sphere)
    assert abs(leave_value) < 1e-12 * b * b
    assert entry_value > 1.9 * EXIT_SPHERE_MARGIN * b * b  # the far stage starts outside
    assert entry[1] == hy.event_direction.negative and leave[1] == hy.event_direction.positive
    # A lander flown out of the near stage ends the step in the far stage, outside both.
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    speed = 0.1 * b / u._step_interval
    u._enter_stage(1, u._integrator.time, np.array([b, 0.0, 0.0, speed, 0.0, 0.0, u._state[6]]))
    env.step(np.array([-1.0, 1.0, 0.0, 0.0]))  # engine off
    assert u._stage == 0
    assert u.terminal_events.stage_of(on_exit_sphere) == 0
