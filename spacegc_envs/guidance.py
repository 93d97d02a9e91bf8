"""A guidance law that needs no training: zero-effort-miss / zero-effort-velocity (ZEM/ZEV) feedback.

The classic optimal feedback law for a fixed-time rendezvous in a uniform field (Ebrahimi,
Bahrami and Roshanian 2008), generalised to Kepler motion by predicting the coast with
:func:`~spacegc_envs.astro.propagate_kepler`::

    ZEM = r_target(t_f) - r_coast(t_f),   ZEV = v_target(t_f) - v_coast(t_f)
    a   = 6 ZEM / t_go^2 - 2 ZEV / t_go,  t_go = max(t_f - t, t_go_min)

computed in the inertial frame (rotating frames are converted), then mapped to the environment's
action: direction a / |a|, throttle min(|a| / a_max, 1). It is a baseline and a reference policy
for the evaluation runner, not an optimal law: it ignores the propellant cost of its commands.

For the time-optimal objective the engine cannot throttle, and a fixed t_f makes no sense: the
law then searches, each step, the shortest t_go on a log grid for which |a| <= a_max (the
earliest arrival the engine can still fly), and thrusts along that command.
"""

from __future__ import annotations

import math

import numpy as np

from spacegc_envs import astro
from spacegc_envs.scenarios import Scenario


class ZemZevGuidance:
    """ZEM/ZEV feedback for one scenario; call it with an observation and the time of flight.

    ``time_of_flight_s`` is the planned arrival time (default: the scenario's reference optimum);
    ``min_time_to_go_fraction`` bounds t_go from below, as a fraction of it, so the gains stay
    finite near arrival.
    """

    def __init__(
        self,
        scenario: Scenario,
        time_of_flight_s: float | None = None,
        min_time_to_go_fraction: float = 0.02,
    ) -> None:
        self.scenario = scenario
        units = scenario.units
        tof_s = (
            scenario.reference_time_of_flight_s if time_of_flight_s is None else time_of_flight_s
        )
        if not (math.isfinite(tof_s) and tof_s > 0):
            raise ValueError(f"time_of_flight_s must be positive, got {tof_s!r}")
        self._t_final = tof_s / units.time_s
        self._min_time_to_go = min_time_to_go_fraction * self._t_final
        self._omega = scenario.rotation_rate_rad_s * units.time_s
        self._thrust_acceleration = scenario.thrust_newton / (
            units.mass_kg * units.acceleration_m_s2
        )
        self._fuel_optimal = scenario.objective == "mass"
        self._time_to_go_grid = np.geomspace(self._min_time_to_go, 3 * self._t_final, 60)
        from spacegc_envs.targets import make_target

        self._target = make_target(
            scenario.target_motion,
            np.array(scenario.target_position_m) / units.length_m,
            np.array(scenario.target_velocity_m_s) / units.velocity_m_s,
        )

    def _command(self, r, v, t: float, time_to_go: float) -> np.ndarray:
        """The ZEM/ZEV acceleration (inertial) for arrival after ``time_to_go``."""
        r_coast, v_coast = astro.propagate_kepler(r, v, time_to_go, 1.0)
        t_arrival = t + time_to_go
        target_r, target_v = self._target.state_at(t_arrival)
        target_r, target_v = astro.rotating_to_inertial(target_r, target_v, t_arrival, self._omega)
        return 6.0 * (target_r - r_coast) / time_to_go**2 - 2.0 * (target_v - v_coast) / time_to_go

    def __call__(self, observation: np.ndarray, time_of_flight_s: float) -> np.ndarray:
        state = np.asarray(observation, dtype=float)
        t = time_of_flight_s / self.scenario.units.time_s
        r, v = astro.rotating_to_inertial(state[:3], state[3:6], t, self._omega)
        if self._fuel_optimal:
            command = self._command(r, v, t, max(self._t_final - t, self._min_time_to_go))
        else:
            for time_to_go in self._time_to_go_grid:
                command = self._command(r, v, t, time_to_go)
                if np.linalg.norm(command) <= self._thrust_acceleration:
                    break
        # Back to the frame the action is expressed in: a pure rotation for accelerations.
        angle = -self._omega * t
        c, s = math.cos(angle), math.sin(angle)
        command = np.array(
            [c * command[0] - s * command[1], s * command[0] + c * command[1], command[2]]
        )
        magnitude = float(np.linalg.norm(command))
        direction = command / magnitude if magnitude > 0 else np.zeros(3)
        if not self._fuel_optimal:
            return direction.astype(np.float32)
        mass = state[6]
        throttle = min(magnitude * mass / self._thrust_acceleration, 1.0)
        return np.array([2.0 * throttle - 1.0, *direction], dtype=np.float32)
