"""Pontryagin's maximum principle for the four transfers: Hamiltonian, costates, control law.

Everything is non-dimensional (the scenario's :class:`~spacegc_envs.scenarios.Units`, mu = 1, mass
unit m0). The state equations are :func:`spacegc_envs.dynamics.equations_of_motion`; the costate
equations are derived from the Hamiltonian symbolically with ``heyoka.diff``, so they can never
disagree with the dynamics the environments integrate.

Time-optimal (GTOC11, constant acceleration c_T, no mass)::

    H = 1 + lr . v + lv . (g(r) + rotation terms + c_T u),   u* = -lv / |lv|,  alpha* = 1

Mass-optimal (finite Isp; the cost is the non-dimensional propellant, J = int c_m alpha dt)::

    H = lr . v + lv . (g + rot + c_T alpha u / m) - lm c_m alpha + c_m (alpha - eps log(alpha (1 - alpha)))
    u* = -lv / |lv|,   S = 1 - lm - (c_T / c_m) |lv| / m   (the switching function)
    alpha* = 2 eps / (S + 2 eps + sqrt(S^2 + 4 eps^2))

The log barrier (Bertrand and Epenoy 2002) makes the control a smooth function of the costates
for eps > 0 (alpha* = 1/2 on S = 0, alpha* -> 0 for S >> eps, -> 1 for S << -eps); as eps -> 0
it tends to the bang-bang law alpha* = 1 if S < 0 else 0. eps is the runtime parameter
``par[0]`` of every integrator built here, so one compiled integrator serves the whole homotopy.
The costate equations are dH/dx with alpha and u held fixed and then substituted: by the
envelope theorem (dH/dalpha = 0 at alpha*, u* maximises over the sphere) that is the total
derivative, and the expressions stay small.

The frames are autonomous (a constant-rate rotating frame, or inertial), so H is constant along
an extremal: a check used by the tests and the dataset generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import heyoka as hy
import numpy as np

from spacegc_envs.dynamics import STATE_NAMES, NonDimensionalConstants, equations_of_motion
from spacegc_envs.scenarios import Scenario, get_scenario
from spacegc_envs.targets import scenario_target

COSTATE_NAMES = tuple("l" + name for name in STATE_NAMES)


def _transpose(points: np.ndarray, block: int = 2048) -> np.ndarray:
    """(P, k) -> C-contiguous (k, P), in cache-sized blocks (7x faster than one strided copy
    for the generator's 200,000 x 14 arrays, measured)."""
    out = np.empty((points.shape[1], points.shape[0]))
    for start in range(0, points.shape[0], block):
        out[:, start : start + block] = points[start : start + block].T
    return out


EPSILON = hy.par[0]


@dataclass(frozen=True)
class Problem:
    """One optimal-control problem in non-dimensional units: dynamics, costates, boundary data.

    Build it with :meth:`of`. ``x0`` is the initial state (with m = 1 for the mass cases);
    ``target`` gives the rendezvous state at a time (Mars' Kepler motion for EarthMars).
    """

    scenario: Scenario
    constants: NonDimensionalConstants

    @classmethod
    def of(cls, scenario: Scenario | str) -> Problem:
        scenario = get_scenario(scenario)
        return cls(scenario=scenario, constants=NonDimensionalConstants.of(scenario))

    # -- sizes and boundary data -------------------------------------------------------------
    @property
    def time_optimal(self) -> bool:
        return self.scenario.objective == "time"

    @property
    def n(self) -> int:
        """State dimension (6 for GTOC11, 7 with the mass)."""
        return self.constants.dimension

    @property
    def exhaust_velocity(self) -> float:
        """c = c_T / c_m, the non-dimensional exhaust velocity (mass cases)."""
        return self.constants.thrust_acceleration / self.constants.mass_flow

    @property
    def costate_scale(self) -> float:
        """The natural size of |lv|: 1/c_T (time-optimal, H = 0 at rest) or 1/c (switching S = 0)."""
        if self.time_optimal:
            return 1.0 / self.constants.thrust_acceleration
        return 1.0 / self.exhaust_velocity

    @cached_property
    def x0(self) -> np.ndarray:
        u = self.scenario.units
        r = np.array(self.scenario.initial_position_m) / u.length_m
        v = np.array(self.scenario.initial_velocity_m_s) / u.velocity_m_s
        return np.concatenate([r, v, [1.0]])[: self.n]

    @cached_property
    def target(self):
        return scenario_target(self.scenario)

    def target_state(self, t: float) -> np.ndarray:
        """Target position and velocity (6,) at non-dimensional time t."""
        r, v = self.target.state_at(float(t))
        return np.concatenate([r, v])

    # -- symbolic system -----------------------------------------------------------------------
    @cached_property
    def _symbols(self):
        states = list(hy.make_vars(*STATE_NAMES[: self.n]))
        costates = list(hy.make_vars(*COSTATE_NAMES[: self.n]))
        alpha, ux, uy, uz = hy.make_vars("alpha_", "ux_", "uy_", "uz_")
        return states, costates, alpha, (ux, uy, uz)

    @cached_property
    def control_expressions(self) -> tuple[hy.expression, tuple[hy.expression, ...]]:
        """Optimal throttle and direction as expressions of the costates (and eps = par[0])."""
        states, costates, _, _ = self._symbols
        lv = costates[3:6]
        lv_norm = hy.sqrt(hy.sum([c * c for c in lv]))
        direction = tuple(-c / lv_norm for c in lv)
        if self.time_optimal:
            return hy.expression(1.0), direction
        c = self.exhaust_velocity
        switching = 1.0 - costates[6] - c * lv_norm / states[6]
        eps = EPSILON
        throttle = 2.0 * eps / (switching + 2.0 * eps + hy.sqrt(switching**2 + 4.0 * eps**2))
        return throttle, direction

    @cached_property
    def switching_expression(self) -> hy.expression:
        states, costates, _, _ = self._symbols
        if self.time_optimal:
            return hy.expression(-1.0)
        lv_norm = hy.sqrt(hy.sum([c * c for c in costates[3:6]]))
        return 1.0 - costates[6] - self.exhaust_velocity * lv_norm / states[6]

    def _hamiltonian_open(self) -> tuple[hy.expression, list]:
        """H with the control as free symbols, and the state equations with that control."""
        _, costates, alpha, direction = self._symbols
        dynamics = equations_of_motion(self.constants, alpha, direction)
        terms = [lam * rhs for lam, (_, rhs) in zip(costates, dynamics, strict=True)]
        if self.time_optimal:
            running = hy.expression(1.0)
        else:
            c_m = self.constants.mass_flow
            running = c_m * (alpha - EPSILON * hy.log(alpha * (1.0 - alpha)))
        return hy.sum([*terms, running]), dynamics

    def _substitute_control(self, expression: hy.expression) -> hy.expression:
        throttle, u = self.control_expressions
        mapping = {"alpha_": throttle, "ux_": u[0], "uy_": u[1], "uz_": u[2]}
        return hy.subs(expression, mapping)

    @cached_property
    def hamiltonian_expression(self) -> hy.expression:
        """H with the optimal control substituted (a function of state, costate and eps)."""
        return self._substitute_control(self._hamiltonian_open()[0])

    @cached_property
    def system(self) -> list[tuple[hy.expression, hy.expression]]:
        """The 2n state-costate equations with the optimal control, ready for heyoka."""
        states, costates, _, _ = self._symbols
        hamiltonian, dynamics = self._hamiltonian_open()
        gradient = hy.diff_tensors([hamiltonian], diff_args=states, diff_order=1).gradient
        sys = [(var, self._substitute_control(rhs)) for var, rhs in dynamics]
        for k, lam in enumerate(costates):
            sys.append((lam, self._substitute_control(-gradient[k])))
        return sys

    @cached_property
    def variables(self) -> list[hy.expression]:
        states, costates, _, _ = self._symbols
        return states + costates

    # -- compiled helpers ------------------------------------------------------------------------
    @cached_property
    def _cfunc(self):
        return self._compile(with_rhs=True)

    @cached_property
    def _cfunc_control(self):
        return self._compile(with_rhs=False)

    def _compile(self, with_rhs: bool):
        throttle, u = self.control_expressions
        rhs = [r for _, r in self.system] if with_rhs else []
        outputs = [self.hamiltonian_expression, throttle, *u, self.switching_expression, *rhs]
        return hy.cfunc(outputs, vars=self.variables)

    def evaluate(
        self, states_costates: np.ndarray, epsilon: float = 0.0, with_rhs: bool = True
    ) -> dict[str, np.ndarray]:
        """H, throttle, direction, switching function and the right-hand side at points (..., 2n).

        ``epsilon = 0`` gives the bang-bang limit of the throttle (0 or 1; 1/2 exactly on S = 0);
        H and the right-hand side are then those of eps = 1e-300 for the mass cases, and nan
        where the law's formula has no floating-point limit (use eps > 0 for them).
        """
        z = np.asarray(states_costates, dtype=float)
        if z.shape[-1] != 2 * self.n:
            raise ValueError(f"states_costates must have last axis {2 * self.n}, got {z.shape}")
        if not (math.isfinite(epsilon) and epsilon >= 0):
            raise ValueError(f"epsilon must be finite and >= 0, got {epsilon!r}")
        flat = z.reshape(-1, 2 * self.n)
        cfunc = self._cfunc if with_rhs else self._cfunc_control
        columns = _transpose(flat)
        if self.time_optimal:
            out = cfunc(columns).T
        else:
            pars = np.full((1, flat.shape[0]), max(float(epsilon), 1e-300))
            with np.errstate(all="ignore"):
                out = cfunc(columns, pars=pars).T
            # The throttle again, in the form without cancellation on both sides of S = 0
            # (alpha(S) = 1 - alpha(-S)); the compiled one loses digits for S << -eps.
            switching = out[:, 5]
            r = np.hypot(switching, 2.0 * epsilon)
            with np.errstate(all="ignore"):
                low = 2.0 * epsilon / (np.abs(switching) + 2.0 * epsilon + r)
            low = np.where(np.abs(switching) + epsilon == 0, 0.5, low)
            out[:, 1] = np.where(switching >= 0, low, 1.0 - low)
        shape = z.shape[:-1]
        result = {
            "hamiltonian": out[:, 0].reshape(shape),
            "throttle": out[:, 1].reshape(shape),
            "direction": out[:, 2:5].reshape((*shape, 3)),
            "switching": out[:, 5].reshape(shape),
        }
        if with_rhs:
            result["rhs"] = out[:, 6:].reshape((*shape, 2 * self.n))
        return result

    def integrator(self, *, variational: bool = False, tolerance: float | None = None):
        """A ``taylor_adaptive`` on the state-costate system (eps = ``pars[0]``).

        With ``variational=True`` the first-order variational equations with respect to the
        initial costates are appended (``hy.var_ode_sys``), giving the shooting Jacobian.
        """
        kwargs = {} if tolerance is None else {"tol": tolerance}
        if not self.time_optimal:
            kwargs["pars"] = [1.0]
        init = np.zeros(2 * self.n)
        init[:3] = 1.0
        init[3:6] = 0.1
        if self.n == 7:
            init[6] = 1.0
        init[self.n + 3 : self.n + 6] = 1.0
        if variational:
            costates = self._symbols[1]
            vsys = hy.var_ode_sys(self.system, costates, order=1)
            return hy.taylor_adaptive(vsys, init, compact_mode=True, **kwargs)
        return hy.taylor_adaptive(self.system, init, compact_mode=True, **kwargs)

    def batch_integrator(
        self, batch_size: int, tolerance: float | None = None, fast_math: bool = False
    ):
        """A ``taylor_adaptive_batch`` on the state-costate system, for dataset generation.

        ``fast_math=True``: heyoka's fast-math code generation (measured ~20 % faster here; it
        assumes finite values, so check the results for them, as the generator does)."""
        kwargs = {} if tolerance is None else {"tol": tolerance}
        if fast_math:
            kwargs["fast_math"] = True
        if not self.time_optimal:
            kwargs["pars"] = np.ones((1, batch_size))
        init = np.zeros((2 * self.n, batch_size))
        init[0] = 1.0
        init[4] = 1.0
        if self.n == 7:
            init[6] = 1.0
        init[self.n + 3 : self.n + 6] = 1.0
        return hy.taylor_adaptive_batch(self.system, init, **kwargs)

    def transversality_velocity_costate_norm(
        self, position_costate: np.ndarray, direction: np.ndarray, final_state: np.ndarray
    ) -> np.ndarray:
        """|lv(tf)| that makes H(tf) = 0 (time-optimal) for given lr(tf) and lv(tf)'s direction.

        H = 1 + lr . v + s (e . a0 - c_T) with a0 the unforced acceleration, so
        s = (1 + lr . v) / (c_T - e . a0); negative values have no solution (returned as nan).
        """
        if not self.time_optimal:
            raise ValueError("H(tf) = 0 transversality applies to the time-optimal case only")
        lr = np.atleast_2d(position_costate)
        e = np.atleast_2d(direction)
        e = e / np.linalg.norm(e, axis=-1, keepdims=True)
        xf = np.atleast_2d(final_state)
        z = np.concatenate([xf, np.zeros_like(xf)], axis=-1)
        z[:, self.n + 3 : self.n + 6] = e  # any non-zero lv: we need the unforced acceleration
        rhs = self.evaluate(z)["rhs"]
        # The velocity rhs includes the thrust c_T u with u = -e: remove it for the unforced part.
        a0 = rhs[:, 3:6] + self.constants.thrust_acceleration * e
        s = (1.0 + np.sum(lr * xf[:, 3:6], axis=-1)) / (
            self.constants.thrust_acceleration - np.sum(e * a0, axis=-1)
        )
        return np.where(s > 0, s, np.nan)
