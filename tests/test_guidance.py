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
