"""Single shooting on Pontryagin's two-point boundary-value problems, with exact Jacobians.

Unknowns (non-dimensional, see :mod:`spacegc_envs.expert.pontryagin`):

* mass-optimal, fixed tf: the initial costates l(0) (7). Conditions: r(tf), v(tf) equal to the
  target's (rendezvous; Mars' Kepler state at tf for EarthMars) and l_m(tf) = 0 (free final mass).
* time-optimal, free tf: l(0) (6) and tf. Conditions: rendezvous and H = 0; the frame is
  autonomous, so H is constant and H(0) = 0 is the transversality condition H(tf) = 0.
* mass-optimal, free tf (``Shooter(..., free_time=True)``; fixed targets only): l(0) (7) and tf.
  Conditions: rendezvous, l_m(tf) = 0 and H(0) = 0 (divided by c_m, the size of H), the same
  transversality condition. Along a family of fixed-tf extremals dJ/dtf = H (J = 1 - m_f
  plus the eps smoothing term), so a free-tf solution is a stationary point of m_f(tf).

The Jacobian of the final state-costate with respect to l(0) comes from heyoka's first-order
variational equations (``hy.var_ode_sys``); d/dtf is the right-hand side at tf and
dH(0)/dl(0) = f(x0, l0) (dH/dl is the state equation). Unknowns are scaled by the natural costate
size (:attr:`Problem.costate_scale`) so that random starts and the solver see O(1) numbers.

Bang-bang control is approached by a homotopy on the log-barrier smoothing eps (``pars[0]``):
solve at a start value, then lower eps geometrically, each solve starting from the last; the
step shrinks where a solve fails. The control structure (and so the local optimum reached)
depends on where the homotopy starts: Psyche needs eps0 = 0.1 (from 1 it ends at 0.807).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import heyoka as hy
import numpy as np
from scipy.optimize import root

from spacegc_envs.expert.pontryagin import Problem

_MAX_STEPS = 200_000


@dataclass
class ShootingResult:
    """A converged (or not) extremal: initial costates, time of flight and its bookkeeping."""

    costates0: np.ndarray  # l(0), non-dimensional
    tf: float  # non-dimensional time of flight
    epsilon: float  # smoothing at which it was solved (0 for the time-optimal case)
    residual: float  # max-norm of the boundary conditions
    success: bool
    final: np.ndarray = field(default_factory=lambda: np.zeros(0))  # z(tf) (2n,)
    history: list[tuple[float, float]] = field(default_factory=list)  # (eps, objective)

    @property
    def final_mass(self) -> float:
        return float(self.final[6]) if self.final.size >= 14 else 1.0


class Shooter:
    """The shooting function of one problem, on a compiled variational integrator."""

    def __init__(
        self,
        problem: Problem,
        tolerance: float | None = None,
        initial_state: np.ndarray | None = None,
        final_target: np.ndarray | None = None,
        free_time: bool = False,
        hamiltonian: float = 0.0,
    ) -> None:
        """``initial_state`` (n,) replaces the scenario's start and ``final_target`` (6,) the
        target's state at tf (both non-dimensional), e.g. to re-solve from a BGOE start.

        ``free_time=True`` (mass cases) makes tf an unknown with the condition H = 0; the
        target must then be fixed in the frame (its transversality condition is H(tf) = 0).
        With ``hamiltonian`` h the condition is H = h instead: the extremal of the same
        objective with time priced at -h per unit (a fixed-time nominal's own H makes its
        neighbours' re-solves extremals of the nominal's problem; see bgoe.Bundle's
        ``hold_hamiltonian``)."""
        if not math.isfinite(hamiltonian):
            raise ValueError(f"hamiltonian must be finite, got {hamiltonian!r}")
        if hamiltonian != 0.0 and (not free_time or problem.time_optimal):
            raise ValueError("hamiltonian applies to the mass cases' free-time problem only")
        self.hamiltonian = float(hamiltonian)
        self.problem = problem
        self.free_time = bool(free_time) or problem.time_optimal
        if self.free_time and not problem.time_optimal:
            if final_target is None and problem.scenario.target_motion != "fixed":
                raise ValueError(
                    f"free_time needs a fixed target; {problem.scenario.name} has "
                    f"target_motion {problem.scenario.target_motion!r}"
                )
        self.x0 = problem.x0 if initial_state is None else np.asarray(initial_state, float)
        if self.x0.shape != (problem.n,):
            raise ValueError(f"initial_state must have shape ({problem.n},), got {self.x0.shape}")
        self.final_target = None if final_target is None else np.asarray(final_target, float)
        if self.final_target is not None and self.final_target.shape != (6,):
            raise ValueError(f"final_target must have shape (6,), got {self.final_target.shape}")
        self.n = problem.n
        self.ta = problem.integrator(variational=True, tolerance=tolerance)
        self._variational_init = self.ta.state[2 * self.n :].copy()
        self.scale = problem.costate_scale

    # -- propagation -------------------------------------------------------------------------
    def propagate(
        self, costates0: np.ndarray, tf: float, epsilon: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """z(tf) (2n,) and dz(tf)/dl(0) (2n, n), or None if the propagation fails."""
        n, ta = self.n, self.ta
        ta.time = 0.0
        ta.state[:n] = self.x0
        ta.state[n : 2 * n] = costates0
        ta.state[2 * n :] = self._variational_init
        if not self.problem.time_optimal:
            ta.pars[0] = epsilon
        steps = [0]

        def cap(_ta) -> bool:
            # Bad guesses (a grazing collision, |lv| -> 0) can take forever: give up instead.
            steps[0] += 1
            return steps[0] < _MAX_STEPS

        if not (math.isfinite(tf) and tf > 0):
            return None
        outcome = ta.propagate_until(tf, callback=cap)[0]
        if outcome != hy.taylor_outcome.time_limit or not np.all(np.isfinite(ta.state)):
            return None
        z = ta.state[: 2 * n].copy()
        jac = ta.state[2 * n :].reshape(2 * n, n).copy()
        return z, jac

    def residual(
        self, unknowns: np.ndarray, epsilon: float = 0.0, tf: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Boundary conditions and their Jacobian in the scaled unknowns."""
        n, p = self.n, self.problem
        lam0 = unknowns[:n] * self.scale
        if self.free_time:
            tf = float(unknowns[n])
        out = self.propagate(lam0, tf, epsilon)
        size = n if not self.free_time else n + 1
        if out is None:
            return np.full(size, 1e3), np.eye(size)
        z, jac = out
        residual = np.empty(size)
        target = p.target_state(tf) if self.final_target is None else self.final_target
        residual[:6] = z[:6] - target
        jacobian = np.zeros((residual.size, size))
        jacobian[:6, :n] = jac[:6] * self.scale
        if p.time_optimal:
            # The costates are homogeneous here (u depends on lv's direction only), so solve
            # with the cost multiplier l0 free and |l(0)| = 1; H = l0 + l.f = 0 then gives
            # l0 = -l(0).f(0), which must be positive, and the costates are rescaled to l0 = 1.
            residual[6] = float(unknowns[:n] @ unknowns[:n]) - 1.0
            jacobian[:6, n] = p.evaluate(z)["rhs"][:6]  # d(final state)/dtf; fixed target
            jacobian[6, :n] = 2.0 * unknowns[:n]
        else:
            residual[6] = z[13]
            jacobian[6, :n] = jac[13] * self.scale
            if self.free_time:
                # d z(tf)/dtf = the right-hand side at tf (fixed target); H(0) depends on l(0)
                # only, with dH/dl = the state equations (the envelope theorem) at t = 0.
                rhs_f = p.evaluate(z, epsilon)["rhs"]
                jacobian[:6, n] = rhs_f[:6]
                jacobian[6, n] = rhs_f[13]
                start = p.evaluate(np.concatenate([self.x0, lam0]), epsilon)
                c_m = p.constants.mass_flow
                residual[7] = (float(start["hamiltonian"]) - self.hamiltonian) / c_m
                jacobian[7, :n] = start["rhs"][:n] * self.scale / c_m
        return residual, jacobian

    # -- solving -----------------------------------------------------------------------------
    def solve(
        self,
        guess: np.ndarray,
        epsilon: float = 0.0,
        tf: float | None = None,
        tol: float = 1e-10,
        maxfev: int = 200,
    ) -> ShootingResult:
        """Newton-type solve (MINPACK hybrj) from scaled unknowns ``guess``."""
        sol = root(
            lambda u: self.residual(u, epsilon, tf),
            np.asarray(guess, dtype=float),
            jac=True,
            method="hybr",
            options={"xtol": 1e-13, "maxfev": maxfev},
        )
        u = sol.x
        res, _ = self.residual(u, epsilon, tf)
        if not self.free_time:
            final_tf = float(tf)
        else:
            final_tf = float(u[self.n])
        costates0 = u[: self.n] * self.scale
        err = float(np.max(np.abs(res)))
        if self.problem.time_optimal:
            cost_multiplier = -float(
                self.problem.evaluate(np.concatenate([self.x0, costates0]))["hamiltonian"] - 1.0
            )
            if cost_multiplier <= 0:
                err = math.inf  # an abnormal or maximum-time extremal: not a minimum of time
            else:
                costates0 = costates0 / cost_multiplier
        out = self.propagate(costates0, final_tf, epsilon)
        final = out[0] if out is not None else np.full(2 * self.n, np.nan)
        return ShootingResult(
            costates0=costates0,
            tf=final_tf,
            epsilon=epsilon,
            residual=err,
            success=bool(err < tol and out is not None),
            final=final,
        )

    def random_guess(self, rng: np.random.Generator, tf_range: tuple[float, float] | None = None):
        """A random start in scaled unknowns: log-uniform magnitudes, uniform directions."""
        n = self.n
        guess = np.empty(n if not self.problem.time_optimal else n + 1)
        if self.problem.time_optimal:
            guess[:6] = rng.normal(size=6)
            guess[:6] /= np.linalg.norm(guess[:6])
            if tf_range is None:
                raise ValueError("the time-optimal case needs tf_range for its random starts")
            guess[n] = rng.uniform(*tf_range)
            return guess
        for block in (slice(0, 3), slice(3, 6)):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            guess[block] = direction * 10.0 ** rng.uniform(-1.0, 1.0)
        if n == 7:
            # l_m(0) > 0 (it decreases to 0 while the engine burns): the propellant fraction.
            guess[6] = rng.uniform(0.0, 0.5) / self.scale
        return guess

    def homotopy(
        self,
        start: ShootingResult,
        epsilon_final: float = 1e-7,
        factor: float = 0.3,
    ) -> ShootingResult:
        """Lower eps from ``start.epsilon`` to ``epsilon_final``, re-solving at each level."""
        if self.problem.time_optimal:
            return start
        if not start.success:
            raise ValueError("the homotopy needs a converged start (start.success is False)")
        current = start
        history = [(start.epsilon, start.final_mass)]
        step = factor
        while current.epsilon > epsilon_final * (1 + 1e-12):
            eps = max(current.epsilon * step, epsilon_final)
            # The switching sharpens as eps falls: the integration floor of the residual rises a little.
            guess = current.costates0 / self.scale
            if self.free_time:
                guess = np.append(guess, current.tf)
            trial = self.solve(guess, eps, current.tf, tol=1e-9, maxfev=60)
            if trial.success:
                current = trial
                history.append((eps, trial.final_mass))
                # after a cut, grow the jump back towards ``factor`` gradually
                step = max(factor, step * step)
            else:
                step = math.sqrt(step)  # too big a jump: move eps less
                if step > 0.99:
                    current.success = False
                    break
        current.history = history
        return current


def multistart(
    shooter: Shooter,
    n_starts: int,
    *,
    epsilon: float = 0.0,
    tf: float | None = None,
    tf_range: tuple[float, float] | None = None,
    seed: int = 0,
    keep_all: bool = False,
) -> list[ShootingResult]:
    """Converged extremals from random starts, best objective first, duplicates removed."""
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts!r}")
    rng = np.random.default_rng(seed)
    found: list[ShootingResult] = []
    for _ in range(n_starts):
        guess = shooter.random_guess(rng, tf_range)
        result = shooter.solve(guess, epsilon, tf)
        if not result.success:
            continue
        if shooter.problem.time_optimal and result.tf <= 0:
            continue
        duplicate = any(
            np.allclose(result.costates0, other.costates0, rtol=1e-6, atol=1e-9 * shooter.scale)
            for other in found
        )
        if keep_all or not duplicate:
            found.append(result)
    if shooter.problem.time_optimal:
        found.sort(key=lambda r: r.tf)
    else:
        found.sort(key=lambda r: -r.final_mass)
    return found
