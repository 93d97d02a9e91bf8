"""Where the target is at time t: fixed in the scenario frame, or moving on a Kepler ellipse.

A target gives its state as numbers (for rewards and ``info``) and its position as a heyoka
expression of time (for the rendezvous event), both from the same orbital elements, so that the
event and the residuals it reports agree. Non-dimensional units (mu = 1).
"""

from __future__ import annotations

import math

import heyoka as hy
import numpy as np


class FixedTarget:
    """A target at rest in the scenario frame (the rotating frames' targets)."""

    def __init__(self, position, velocity) -> None:
        self.position = np.array(position, dtype=float)
        self.velocity = np.array(velocity, dtype=float)
        self._position = tuple(self.position.tolist())
        self._velocity = tuple(self.velocity.tolist())

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.position, self.velocity

    def states_at_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at the times ``t`` (n,), each of shape (n, 3)."""
        n = np.size(t)
        return np.tile(self.position, (n, 1)), np.tile(self.velocity, (n, 1))

    def errors(self, state, t: float) -> tuple[float, float]:
        """``(|r - r_T|, |v - v_T|)`` of a state (a sequence of floats) at time ``t``."""
        return _errors(state, self._position, self._velocity)

    def errors_many(self, states: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`errors` of many states at once, bit for bit: ``states`` (>= 6, n), ``t`` (n,)."""
        return _errors_many(states, self._position, self._velocity)

    def position_expression(self, time: hy.expression) -> tuple[hy.expression, ...]:
        return tuple(hy.expression(float(c)) for c in self.position)


class KeplerTarget:
    """A target on the Kepler ellipse through ``(position, velocity)`` at t = 0, mu = 1.

    Position at time t: E = kepE(e, M0 + n t), r = a (cos E - e) P + a sqrt(1 - e^2) sin E Q, with
    P, Q the perifocal unit vectors; heyoka's ``kepE`` makes this an expression of time.
    """

    def __init__(self, position, velocity) -> None:
        r = np.array(position, dtype=float)
        v = np.array(velocity, dtype=float)
        rn = float(np.linalg.norm(r))
        h = np.cross(r, v)
        eccentricity_vector = np.cross(v, h) - r / rn
        e = float(np.linalg.norm(eccentricity_vector))
        inverse_a = 2.0 / rn - float(v @ v)
        # A parabola (1/a = 0) is refused below with the others, not by a ZeroDivisionError.
        a = 1.0 / inverse_a if inverse_a != 0.0 else math.inf
        if not (0.0 < e < 1.0) or a <= 0.0:
            raise ValueError(
                f"a Kepler target must be on an ellipse with e > 0; got e={e!r}, a={a!r}"
            )
        p_hat = eccentricity_vector / e
        q_hat = np.cross(h / np.linalg.norm(h), p_hat)
        # Eccentric anomaly at t = 0 from the position in the perifocal frame.
        b = a * math.sqrt(1.0 - e * e)
        e0 = math.atan2(float(r @ q_hat) / b, float(r @ p_hat) / a + e)
        self.semi_major_axis = a
        self.eccentricity = e
        self.mean_motion = a**-1.5
        self.mean_anomaly_0 = e0 - e * math.sin(e0)
        self.p_hat = p_hat
        self.q_hat = q_hat
        self._p, self._q = tuple(p_hat.tolist()), tuple(q_hat.tolist())
        self._b = b

    def _eccentric_anomaly(self, t: float) -> float:
        e = self.eccentricity
        mean = math.remainder(self.mean_anomaly_0 + self.mean_motion * t, 2 * math.pi)
        big_e = mean + e * math.sin(mean) / (1.0 - math.sin(mean + e) + math.sin(mean))
        big_e, converged = _kepler_newton(big_e, mean, e)
        if not converged:
            # Above e ~ 0.9 this starter can send Newton's method astray (mean anomaly near or
            # below 0); from +-pi it converges monotonically (E - e sin E is convex on [0, pi]).
            big_e, _ = _kepler_newton(math.copysign(math.pi, mean), mean, e)
        return big_e

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        position, velocity = self._perifocal_state(t)
        return np.array(position), np.array(velocity)

    def errors(self, state, t: float) -> tuple[float, float]:
        """``(|r - r_T(t)|, |v - v_T(t)|)`` of a state (a sequence of floats) at time ``t``."""
        return _errors(state, *self._perifocal_state(t))

    def errors_many(self, states: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`errors` of many states at once, bit for bit: ``states`` (>= 6, n), ``t`` (n,)."""
        return _errors_many(states, *self._state_of_anomaly(*self._anomaly_cos_sin_many(t)))

    def states_at_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`state_at` at many times ``t`` (n,), bit for bit: two arrays of shape (n, 3)."""
        position, velocity = self._state_of_anomaly(*self._anomaly_cos_sin_many(t))
        return np.stack(position, axis=1), np.stack(velocity, axis=1)

    def _anomaly_cos_sin_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cos E and sin E at many times: the scalar path's arithmetic, element by element.

        Newton's iteration stops per time where the scalar one would, and the angle is reduced
        as ``math.remainder`` does (``fmod`` is exact, and so is the one correction by 2 pi that
        follows, by Sterbenz)."""
        e = self.eccentricity
        two_pi = 2 * math.pi
        angle = self.mean_anomaly_0 + self.mean_motion * np.asarray(t, dtype=float)
        mean = np.fmod(angle, two_pi)
        mean = np.where(mean > 0.5 * two_pi, mean - two_pi, mean)
        mean = np.where(mean < -0.5 * two_pi, mean + two_pi, mean)
        # At a tie (+-pi exactly) math.remainder rounds the quotient to even: do as it does.
        ties = np.abs(mean) == 0.5 * two_pi
        if ties.any():
            mean[ties] = [math.remainder(x, two_pi) for x in angle[ties]]
        big_e = mean + e * np.sin(mean) / (1.0 - np.sin(mean + e) + np.sin(mean))
        big_e, active = _kepler_newton_many(big_e, mean, e, np.ones(big_e.shape, dtype=bool))
        if active.any():
            # Not converged: restart from +-pi, as the scalar path does.
            restart = np.where(active, np.copysign(math.pi, mean), big_e)
            big_e, _ = _kepler_newton_many(restart, mean, e, active)
        return np.cos(big_e), np.sin(big_e)

    def _perifocal_state(self, t: float) -> tuple[list[float], list[float]]:
        # Scalar arithmetic: this runs at every environment step, for the info's errors.
        big_e = self._eccentric_anomaly(t)
        return self._state_of_anomaly(math.cos(big_e), math.sin(big_e))

    def _state_of_anomaly(self, cos_e, sin_e) -> tuple[list, list]:
        """Position and velocity components at an eccentric anomaly, from its cosine and sine
        (floats, or arrays of many: the same arithmetic either way)."""
        a, e, b = self.semi_major_axis, self.eccentricity, self._b
        edot = self.mean_motion / (1.0 - e * cos_e)
        along_p, along_q = a * (cos_e - e), b * sin_e
        speed_p, speed_q = -a * sin_e * edot, b * cos_e * edot
        p, q = self._p, self._q
        position = [along_p * p[k] + along_q * q[k] for k in range(3)]
        velocity = [speed_p * p[k] + speed_q * q[k] for k in range(3)]
        return position, velocity

    def position_expression(self, time: hy.expression) -> tuple[hy.expression, ...]:
        big_e = hy.kepE(
            hy.expression(self.eccentricity), self.mean_anomaly_0 + self.mean_motion * time
        )
        along_p = self.semi_major_axis * (hy.cos(big_e) - self.eccentricity)
        along_q = self._b * hy.sin(big_e)
        return tuple(
            along_p * float(self.p_hat[k]) + along_q * float(self.q_hat[k]) for k in range(3)
        )


def _kepler_newton(big_e: float, mean: float, e: float) -> tuple[float, bool]:
    """Newton's method on E - e sin E = M from ``big_e``: (E, whether a step fell below 1e-15)."""
    for _ in range(50):
        f = big_e - e * math.sin(big_e) - mean
        step = f / (1.0 - e * math.cos(big_e))
        big_e -= step
        if abs(step) < 1e-15:
            return big_e, True
    return big_e, False


def _kepler_newton_many(big_e, mean, e, active) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_kepler_newton` element by element where ``active``: (E, still not converged)."""
    active = active.copy()
    for _ in range(50):
        f = big_e - e * np.sin(big_e) - mean
        step = f / (1.0 - e * np.cos(big_e))
        big_e = np.where(active, big_e - step, big_e)
        active &= ~(np.abs(step) < 1e-15)
        if not active.any():
            break
    return big_e, active


def _errors(state, position, velocity) -> tuple[float, float]:
    dx, dy, dz = state[0] - position[0], state[1] - position[1], state[2] - position[2]
    du, dv, dw = state[3] - velocity[0], state[4] - velocity[1], state[5] - velocity[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz), math.sqrt(du * du + dv * dv + dw * dw)


def _errors_many(states, position, velocity) -> tuple[np.ndarray, np.ndarray]:
    dx, dy, dz = states[0] - position[0], states[1] - position[1], states[2] - position[2]
    du, dv, dw = states[3] - velocity[0], states[4] - velocity[1], states[5] - velocity[2]
    return np.sqrt(dx * dx + dy * dy + dz * dz), np.sqrt(du * du + dv * dv + dw * dw)


def make_target(motion: str, position, velocity) -> FixedTarget | KeplerTarget:
    if motion == "fixed":
        return FixedTarget(position, velocity)
    if motion == "kepler":
        return KeplerTarget(position, velocity)
    raise ValueError(f"unknown target motion {motion!r}; expected 'fixed' or 'kepler'")


def scenario_target(scenario) -> FixedTarget | KeplerTarget:
    """The target of a :class:`~spacegc_envs.scenarios.Scenario`, in its non-dimensional units."""
    units = scenario.units
    return make_target(
        scenario.target_motion,
        np.array(scenario.target_position_m) / units.length_m,
        np.array(scenario.target_velocity_m_s) / units.velocity_m_s,
    )
