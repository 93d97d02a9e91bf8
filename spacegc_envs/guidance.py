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

For the landings a straight ZEM/ZEV arc cuts through the body, so the law first flies to an
approach gate (a point above the target along its radius, at rest in the body frame), reached at
(1 - f) t_f, and then to the target. :data:`APPROACH_GATES` holds the defaults, chosen on the
nominal case: with them the law lands within the radii on Psyche and 12 m from 67P's target.
"""

from __future__ import annotations

import math

import numpy as np

from spacegc_envs import astro
from spacegc_envs.scenarios import Scenario
from spacegc_envs.targets import make_target, scenario_target

# scenario name -> (gate altitude above the target [m], fraction f of t_f spent after the gate)
APPROACH_GATES: dict[str, tuple[float, float]] = {"psyche": (10e3, 0.3), "67p": (1000.0, 0.1)}


class ZemZevGuidance:
    """ZEM/ZEV feedback for one scenario; call it with an observation and the time of flight.

    ``time_of_flight_s`` is the planned arrival time (default: the scenario's reference optimum);
    ``min_time_to_go_fraction`` bounds t_go from below, as a fraction of it, so the gains stay
    finite near arrival; ``approach_gate`` is ``(altitude_m, fraction)`` or ``None`` (default: the
    scenario's entry in :data:`APPROACH_GATES`).
    """

    def __init__(
        self,
        scenario: Scenario,
        time_of_flight_s: float | None = None,
        min_time_to_go_fraction: float = 0.02,
        approach_gate: tuple[float, float] | str | None = "default",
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
        self._final_target = scenario_target(scenario)
        if approach_gate == "default":
            approach_gate = APPROACH_GATES.get(scenario.name)
        self._gate = None
        if approach_gate is not None:
            altitude_m, fraction = approach_gate
            if not (0.0 < fraction < 1.0) or not math.isfinite(altitude_m):
                raise ValueError(
                    f"approach_gate must be (altitude_m, fraction in (0, 1)), got {approach_gate!r}"
                )
            target = self._final_target.position
            gate = target * (1.0 + altitude_m / units.length_m / float(np.linalg.norm(target)))
            self._gate = (make_target("fixed", gate, np.zeros(3)), (1.0 - fraction) * self._t_final)

    def _command(self, r, v, t: float, time_to_go: float, target) -> np.ndarray:
        """The ZEM/ZEV acceleration (inertial) for meeting ``target`` after ``time_to_go``."""
        r_coast, v_coast = astro.propagate_kepler(r, v, time_to_go, 1.0)
        t_arrival = t + time_to_go
        target_r, target_v = target.state_at(t_arrival)
        target_r, target_v = astro.rotating_to_inertial(target_r, target_v, t_arrival, self._omega)
        return 6.0 * (target_r - r_coast) / time_to_go**2 - 2.0 * (target_v - v_coast) / time_to_go

    def _commands_on_grid(self, r, v, t: float, target) -> np.ndarray:
        """:meth:`_command` for every time-to-go of the grid at once, shape (n, 3)."""
        time_to_go = self._time_to_go_grid
        r_coast, v_coast = astro.propagate_kepler_many(r, v, time_to_go, 1.0)
        t_arrival = t + time_to_go
        target_r, target_v = target.states_at_many(t_arrival)
        target_r, target_v = astro.rotating_to_inertial(target_r, target_v, t_arrival, self._omega)
        tgo = time_to_go[:, None]
        return 6.0 * (target_r - r_coast) / (tgo * tgo) - 2.0 * (target_v - v_coast) / tgo

    def __call__(self, observation: np.ndarray, time_of_flight_s: float) -> np.ndarray:
        state = np.asarray(observation, dtype=float)
        t = time_of_flight_s / self.scenario.units.time_s
        target, t_arrival = self._final_target, self._t_final
        if self._gate is not None and t < self._gate[1]:
            target, t_arrival = self._gate
        r, v = astro.rotating_to_inertial(state[:3], state[3:6], t, self._omega)
        if self._fuel_optimal:
            command = self._command(r, v, t, max(t_arrival - t, self._min_time_to_go), target)
        else:
            commands = self._commands_on_grid(r, v, t, target)
            feasible = np.flatnonzero(
                np.einsum("ij,ij->i", commands, commands) <= self._thrust_acceleration**2
            )
            command = commands[feasible[0] if feasible.size else -1]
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
