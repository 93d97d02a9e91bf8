"""The ZEM/ZEV reference law: what it achieves on the nominal cases (a regression check)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.demo import fly
from spacegc_envs.guidance import ZemZevGuidance
from spacegc_envs.scenarios import PSYCHE


def test_psyche_lands_within_the_convergence_radii_through_its_approach_gate():
    *_, info, _, _ = fly("SpaceGC/Psyche-v0")
    assert info["outcome"] == "target_event" and info["converged"]
    assert 0.85 < info["final_mass_fraction"] < PSYCHE.reference_final_mass_fraction


def test_without_the_gate_the_psyche_arc_hits_the_surface_far_from_the_target():
    env = gym.make("SpaceGC/Psyche-v0")
    guidance = ZemZevGuidance(env.unwrapped.scenario, approach_gate=None)
    obs, info = env.reset(seed=0)
    while True:
        obs, _, terminated, truncated, info = env.step(guidance(obs, info["time_of_flight_s"]))
        if terminated or truncated:
            break
    assert info["outcome"] == "target_event" and info["position_error_m"] > 10e3


def test_earth_mars_reaches_the_sphere_of_influence():
    *_, info, _, _ = fly("SpaceGC/EarthMars-v0")
    assert info["outcome"] == "target_event" and info["converged_position"]


def test_bad_gate_is_refused():
    with pytest.raises(ValueError, match="approach_gate"):
        ZemZevGuidance(PSYCHE, approach_gate=(1000.0, 1.5))


def test_time_optimal_grid_search_picks_the_first_feasible_time_to_go():
    """The vectorised grid search equals the definition, time-to-go by time-to-go: the shortest
    grid t_go whose ZEM/ZEV command the engine can fly (the last one when none can)."""
    import numpy as np

    from spacegc_envs.scenarios import GTOC11

    law = ZemZevGuidance(GTOC11)
    rng = np.random.default_rng(3)
    picked = set()
    for _ in range(40):
        r = rng.normal(size=3)
        r *= rng.uniform(0.8, 3.5) / np.linalg.norm(r)
        v = rng.normal(size=3)
        v *= rng.uniform(0.3, 1.2) / np.sqrt(np.linalg.norm(r)) / np.linalg.norm(v)
        t = rng.uniform(0.0, 20.0)
        commands = law._commands_on_grid(r, v, t, law._final_target)
        expected = len(law._time_to_go_grid) - 1
        for i, time_to_go in enumerate(law._time_to_go_grid):
            one = law._command(r, v, t, time_to_go, law._final_target)
            np.testing.assert_allclose(commands[i], one, rtol=1e-9, atol=1e-12 * np.abs(one).max())
            if np.linalg.norm(one) <= law._thrust_acceleration:
                expected = i
                break
        norms = np.linalg.norm(commands, axis=1)
        feasible = np.flatnonzero(norms <= law._thrust_acceleration)
        assert (feasible[0] if feasible.size else len(norms) - 1) == expected
        picked.add(expected)
    assert len(picked) > 3  # the states exercise several grid points, not one
