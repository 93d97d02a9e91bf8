"""Initial-condition (IC) errors: the paper's uniform +-dr, +-dv per component, and a mass error."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from spacegc_envs.wrappers._common import (
    SplitStepWrapper,
    check_non_negative,
    episode_generator,
    scenario_of,
)


class InitialConditionError(SplitStepWrapper):
    """Start each episode from a perturbed initial state (the paper's IC errors).

    Each position and velocity component gets an independent error, uniform in
    ``[-position_error_m, +position_error_m]`` and ``[-velocity_error_m_s, +velocity_error_m_s]``
    (scenario frame); the initial mass is ``m0 (1 + e)`` with ``e`` uniform in
    ``[-mass_error_fraction, +mass_error_fraction]`` (0.10 is the paper's "10 %"). The errors
    perturb the nominal state, or the one given in ``reset(options=...)``.

    It acts only through the environment's reset options, so it works in every control mode
    (zero-order hold and integrated). The reset ``info`` gets ``initial_condition_error`` with the
    drawn errors (SI). Draws come from a generator derived from the reset seed (see
    :mod:`spacegc_envs.wrappers`), so a seed gives the same initial state bit for bit.
    """

    def __init__(
        self,
        env: gym.Env,
        position_error_m: float,
        velocity_error_m_s: float,
        mass_error_fraction: float = 0.0,
    ) -> None:
        super().__init__(env)
        self.position_error_m = check_non_negative("position_error_m", position_error_m)
        self.velocity_error_m_s = check_non_negative("velocity_error_m_s", velocity_error_m_s)
        self.mass_error_fraction = check_non_negative("mass_error_fraction", mass_error_fraction)
        self.scenario = scenario_of(env)
        if self.mass_error_fraction >= 1.0:
            raise ValueError(
                f"mass_error_fraction must be below 1 (a positive mass), got {mass_error_fraction!r}"
            )
        if self.mass_error_fraction > 0.0 and not self.scenario.has_mass:
            raise ValueError(
                f"mass_error_fraction={mass_error_fraction!r}: scenario {self.scenario.name!r} "
                "has no mass state (infinite Isp); use 0"
            )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # Drawn before the inner reset because the errors go into its options.
        rng = episode_generator(self, seed)
        options = dict(options or {})
        s = self.scenario
        position = np.asarray(options.get("initial_position_m", s.initial_position_m), float)
        velocity = np.asarray(options.get("initial_velocity_m_s", s.initial_velocity_m_s), float)
        dr = rng.uniform(-self.position_error_m, self.position_error_m, 3)
        dv = rng.uniform(-self.velocity_error_m_s, self.velocity_error_m_s, 3)
        dm = rng.uniform(-self.mass_error_fraction, self.mass_error_fraction)
        options["initial_position_m"] = position + dr
        options["initial_velocity_m_s"] = velocity + dv
        error: dict[str, Any] = {"position_m": dr, "velocity_m_s": dv}
        if s.has_mass:
            mass = float(options.get("initial_mass_kg", s.mass_kg))
            options["initial_mass_kg"] = mass * (1.0 + dm)
            error["mass_kg"] = mass * dm
        observation, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        info["initial_condition_error"] = error
        return observation, info
