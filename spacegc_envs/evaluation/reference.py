"""The reference optimum as benchmark entries: the paper's "Optimal" and "Optimal @ Event" rows.

The expert's stored nominal extremal (:mod:`spacegc_envs.expert.solutions`) is propagated from its
initial costates. "Optimal" is its end, at the target (e_r and e_v are computed there, not
assumed zero); "Optimal @ Event" is where it first crosses the environment's terminal event (the
target sphere, or the landing's surface level set), located by bisection on the propagated
extremal to 1e-12 of its time of flight. Both are one nominal episode, scored as an environment
scores an episode (errors, convergence, the step rewards' sum plus the terminal reward).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.envs.spacecraft_env import SPHERE_EVENT_SLACK
from spacegc_envs.expert.solutions import load_solution, propagate_solution
from spacegc_envs.rewards import fuel_optimal_terminal_reward, scenario_time_optimal_terminal_reward
from spacegc_envs.scenarios import SphereEvent

REFERENCE_POLICIES = {
    "optimal": "Reference optimum (at the target)",
    "optimal-at-event": "Reference optimum @ event",
}


def _event_function(env):
    """``f(t, state) -> float``: negative inside the environment's terminal event."""
    scenario, units = env.scenario, env.units
    target = env._target
    if isinstance(scenario.event, SphereEvent):
        radius = scenario.event.radius_m / units.length_m

        def sphere(t: float, state: np.ndarray) -> float:
            r_target, _ = target.state_at(t)
            return float(np.linalg.norm(state[:3] - r_target)) - radius

        return sphere
    model, level_m = env.surface_for_plots()

    def surface(t: float, state: np.ndarray) -> float:
        return float(model.altitude(state[:3] * units.length_m)) - level_m

    return surface


def _state_at(solution, t: float) -> np.ndarray:
    _, z = propagate_solution(solution, np.array([0.0, t]) if t > 0 else np.array([0.0, 1e-300]))
    return z[-1, : solution.initial_state.size]


def reference_episode(env_id: str, at_event: bool) -> dict[str, Any]:
    """One record episode row of the reference optimum on ``env_id`` (see the module docstring)."""
    env = gym.make(env_id).unwrapped
    scenario, units = env.scenario, env.units
    solution = load_solution(scenario.name)
    tf = solution.time_of_flight
    if at_event:
        inside = _event_function(env)
        grid = np.linspace(0.0, tf, 4001)
        _, z = propagate_solution(solution, grid)
        n = solution.initial_state.size
        values = [inside(t, state[:n]) for t, state in zip(grid, z, strict=True)]
        crossing = next((i for i, v in enumerate(values) if v <= 0.0), None)
        if crossing is None or crossing == 0:
            raise ValueError(f"the reference extremal of {env_id} never enters its event")
        low, high = grid[crossing - 1], grid[crossing]
        while high - low > 1e-12 * tf:
            middle = 0.5 * (low + high)
            if inside(middle, _state_at(solution, middle)) <= 0.0:
                high = middle
            else:
                low = middle
        t, outcome = float(high), "target_event"
    else:
        t, outcome = tf, "reference_optimum"
    state = _state_at(solution, t) if t < tf else solution.final_state
    e_r, e_v = env._target.errors(state.tolist(), t)
    e_r_m, e_v_m_s = e_r * units.length_m, e_v * units.velocity_m_s
    mass_fraction = float(state[6]) if scenario.has_mass else 1.0
    if scenario.objective == "mass":
        step_rewards = scenario.exhaust_velocity_m_s * math.log(mass_fraction)
        terminal = fuel_optimal_terminal_reward(
            scenario,
            env._target,
            t,
            state[:3].copy(),
            state[3:6].copy(),
            mass_fraction * scenario.mass_kg,
        ).reward_m_s
    else:
        step_rewards = -t * units.time_s / scenario.objective_time_scale_s
        terminal = scenario_time_optimal_terminal_reward(scenario, e_r_m, e_v_m_s)
    converged_position = e_r_m <= scenario.convergence_position_m * (1.0 + SPHERE_EVENT_SLACK)
    return {
        "kind": "nominal",
        "sample": 0,
        "seed": 0,
        "outcome": outcome,
        "position_error_m": e_r_m,
        "velocity_error_m_s": e_v_m_s,
        "time_of_flight_s": t * units.time_s,
        "final_mass_fraction": mass_fraction,
        "converged_position": bool(converged_position),
        "converged": bool(converged_position and e_v_m_s <= scenario.convergence_velocity_m_s),
        "episode_return": step_rewards + terminal,
    }
