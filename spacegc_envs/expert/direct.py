"""The independent check: direct multiple shooting with piecewise-constant controls (SLSQP).

Nothing here uses costates. The transfer is cut into N equal segments; on segment k the control
is constant: a throttle sigma_k in [0, 1] (mass cases; 1 for GTOC11) and a thrust direction
given by two angles, d = (cos phi cos theta, cos phi sin theta, sin phi)::

    v' = ... + c_T sigma d / m,    m' = -c_m sigma

The angles make the direction a unit vector by construction, so the only constraints besides
simple bounds are the continuity defects and the rendezvous (a |d| = 1 equality or a convexified
|tau| <= sigma cone, both tried first, left SLSQP zigzagging on coast arcs, where their gradient
vanishes). For the time-optimal case phi is not bounded: at a bound phi = +-pi/2 (a pole) theta
has no effect and the derivative along phi points into the bound, a trap SLSQP cannot leave
(measured on GTOC11 from a naive start: four segments stuck at the poles, 56-127 degrees off,
tf +0.33 %); unbounded, it passes over the pole. The mass cases keep |phi| <= pi/2 (their stored
cross-checks were made so; unbounded, the naive Earth-Mars and Psyche starts reach the warm
starts' values, but the naive 67P one stops at the iteration limit, 1500, defects 6.5e-8).
Decision variables: the node states X_1..X_M (X_0 is the initial state; a node every K = N / M
segments), the controls and, for GTOC11, tf. Constraints: the defects F(X_j, u) - X_{j+1} = 0
(F: heyoka propagations over the K segments of the arc, Jacobians from the variational equations
with respect to state and runtime parameters, chained), rendezvous with the target at tf.
Objective: -m_N, or tf. Solved by scipy's SLSQP (dense: O(variables^3) per iteration, hence few
nodes).

The equations of motion are :func:`spacegc_envs.dynamics.equations_of_motion` with the
zero-order-hold control of the environments (:func:`spacegc_envs.dynamics.zoh_control`): only
the control parametrisation and the optimiser differ from the indirect method, so agreement
between the two is a check of the optimum. A piecewise-constant control can only do worse than
the continuous optimum, by an amount that shrinks with N (the switching segments carry an
intermediate throttle).

Landings (:func:`constrained_landing`, ``python -m spacegc_envs.expert.direct``): the state
constraint altitude >= the environment's event level at the segment boundaries and at points
inside the segments (``checks``), checked between them on the propagated arcs; warm-started from
a stored extremal that stays above ground (a start through the body is refused: SLSQP does not
come back from one). A feasible result is a flown trajectory, so its m_f is achievable: a lower
bound on the best m_f (an upper bound on the propellant) of the state-constrained problem.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import heyoka as hy
import numpy as np
from scipy.optimize import minimize

from spacegc_envs.dynamics import equations_of_motion, zoh_control
from spacegc_envs.expert.pontryagin import Problem

# A transcription counts as feasible when its largest violation (the continuity defects, the
# rendezvous and, for landings, the altitude bound, all non-dimensional) is at most this. On 67P
# (length unit 1 km, velocity unit 0.817 m/s, mass unit m0) it is 0.1 mm of position or altitude,
# 8.2e-8 m/s and 1e-7 m0: 5e4 times inside c_r = 5 m, 6e5 times inside c_v = 0.05 m/s, and below
# the 60-segment control's discretisation error on m_f (1e-6). Whether SLSQP also met its
# optimality test is reported apart (``DirectResult.success``).
FEASIBILITY_TOL = 1e-7


@dataclass
class DirectResult:
    """The optimised transcription (non-dimensional)."""

    nodes: np.ndarray  # (N + 1, n) node states, X_0 = x0
    controls: np.ndarray  # (N, 4): sigma, tau (time case: sigma = |tau|)
    tf: float
    objective: float  # m_f / m0 (mass) or tf (time)
    max_defect: float
    success: bool
    message: str
    iterations: int

    @property
    def final_mass_fraction(self) -> float:
        return float(self.nodes[-1, 6]) if self.nodes.shape[1] == 7 else 1.0

    @property
    def feasible(self) -> bool:
        """The violation within :data:`FEASIBILITY_TOL`, whether or not SLSQP stopped optimal."""
        return bool(self.max_defect <= FEASIBILITY_TOL)


class DirectTranscription:
    """Multiple shooting of one problem on N piecewise-constant control segments."""

    def __init__(
        self,
        problem: Problem,
        segments: int,
        nodes: int = 4,
        tolerance: float = 1e-13,
        fixed_time: bool | None = None,
        throttle: bool = False,
        phi_bound: float | None = -1.0,
        min_altitude_m: float | None = None,
        altitude=None,
        checks: int = 1,
        active_margin_m: float | None = None,
    ) -> None:
        """``phi_bound``: |phi| <= phi_bound (None: unbounded). Default: unbounded for the
        time-optimal case, pi/2 for the mass cases (see the module docstring).

        ``min_altitude_m`` (landings): the state constraint altitude >= min_altitude_m at every
        segment boundary but the last (the target), with ``altitude(points_m) -> m`` (default:
        the body's shipped surface model); :meth:`altitude_profile` checks it between them.
        ``checks`` > 1 puts the constraint at that many equally spaced points per segment (the
        boundary and ``checks - 1`` inside), as the segment is propagated in as many sub-steps.

        ``fixed_time=True`` on the time-optimal case gives it a free throttle and a fixed tf
        (a minimum-energy stage for naive starts); by default tf is free there."""
        if not (isinstance(segments, int) and segments >= 2):
            raise ValueError(f"segments must be an int >= 2, got {segments!r}")
        if not (isinstance(nodes, int) and nodes >= 1 and segments % nodes == 0):
            raise ValueError(f"nodes must be an int >= 1 dividing segments, got {nodes!r}")
        # Few nodes: SLSQP's dense subproblem costs O(variables^3), and the controls already
        # number 4 N; a node every K segments keeps the arcs short enough to stay well posed.
        if not (isinstance(checks, int) and checks >= 1):
            raise ValueError(f"checks must be an int >= 1 (points per segment), got {checks!r}")
        self.M = nodes
        self.K = segments // nodes
        self.checks = checks
        # A working set for the altitude bound: only the points within this margin of it (at the
        # start, and any that come within it) are SLSQP constraints; all are checked at the end.
        # SLSQP's dense subproblem dominates the cost, and most points are kilometres up.
        if active_margin_m is not None and not (
            np.isfinite(active_margin_m) and active_margin_m > 0
        ):
            raise ValueError(f"active_margin_m must be positive, got {active_margin_m!r}")
        self.active_margin_m = None if active_margin_m is None else float(active_margin_m)
        self.active_points = None
        self.problem = problem
        self.N = segments
        self.n = problem.n
        self.free_tf = problem.time_optimal and not fixed_time
        if phi_bound is not None and phi_bound < 0:
            phi_bound = None if problem.time_optimal else 0.5 * np.pi
        self.phi_bound = phi_bound
        # throttle=True on the free-time case relaxes the constant acceleration to a throttle in
        # [0, 1] (the optimum has it at 1 throughout): a naive guess can then start feasible.
        self.has_throttle = self.n == 7 or not self.free_tf or throttle
        zoh_throttle, direction = zoh_control()
        system = equations_of_motion(problem.constants, zoh_throttle, direction)
        vsys = hy.var_ode_sys(system, hy.var_args.vars | hy.var_args.params, order=1)
        init = np.zeros(self.n)
        init[0], init[4] = 1.0, 1.0
        if self.n == 7:
            init[6] = 1.0
        self.ta = hy.taylor_adaptive(vsys, init, tol=tolerance, compact_mode=True, pars=np.zeros(4))
        self._var_init = self.ta.state[self.n :].copy()
        self._rhs = hy.cfunc([r for _, r in system], vars=[v for v, _ in system])
        self.min_altitude_m = None if min_altitude_m is None else float(min_altitude_m)
        self._altitude = altitude
        if self.min_altitude_m is not None and altitude is None:
            from spacegc_envs.expert.surface import altitude_function

            self._altitude = altitude_function(problem.scenario.name)[0]

    # -- layout of the decision vector ---------------------------------------------------------
    # w = [node states X_1..X_M (M x n), controls (N x k), (tf)]; node j sits at the start of
    # segment j K (K = segments per node), X_M is the final state.
    @property
    def n_controls(self) -> int:
        """Per segment: (sigma, theta, phi), or (theta, phi) for the time-optimal case."""
        return 3 if self.has_throttle else 2

    def pack(self, nodes: np.ndarray, controls: np.ndarray, tf: float | None) -> np.ndarray:
        """Decision vector from node states (N + 1, n) and controls (N, 4) = (sigma, d)."""
        d = controls[:, 1:] / np.maximum(
            np.linalg.norm(controls[:, 1:], axis=1, keepdims=True), 1e-300
        )
        theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        phi = np.arcsin(np.clip(d[:, 2], -1.0, 1.0))
        angles = np.column_stack([theta, phi])
        if self.has_throttle:
            angles = np.column_stack([np.clip(controls[:, 0], 0.0, 1.0), angles])
        parts = [nodes[self.K :: self.K].ravel(), angles.ravel()]
        if self.free_tf:
            parts.append([tf])
        return np.concatenate(parts)

    def _angles(self, w: np.ndarray) -> np.ndarray:
        M, n, N, k = self.M, self.n, self.N, self.n_controls
        return w[M * n : M * n + N * k].reshape(N, k)

    def unpack(self, w: np.ndarray):
        """(nodes (M + 1, n), controls (N, 4) = (sigma, unit direction), tf)."""
        N, n, M = self.N, self.n, self.M
        nodes = np.vstack([self.problem.x0, w[: M * n].reshape(M, n)])
        c = self._angles(w)
        sigma = c[:, 0] if self.has_throttle else np.ones(N)
        theta, phi = c[:, -2], c[:, -1]
        d = np.column_stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)])
        tf = float(w[-1]) if self.free_tf else self._tf
        return nodes, np.column_stack([sigma, d]), tf

    def _control_jacobian(self, sens_pars: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """d(end state)/d(segment's decision controls) from d/d(throttle, d) (n, 4)."""
        theta, phi = angles[-2], angles[-1]
        d_theta = np.array([-np.cos(phi) * np.sin(theta), np.cos(phi) * np.cos(theta), 0.0])
        d_phi = np.array([-np.sin(phi) * np.cos(theta), -np.sin(phi) * np.sin(theta), np.cos(phi)])
        cols = [sens_pars[:, 1:] @ d_theta, sens_pars[:, 1:] @ d_phi]
        if self.has_throttle:
            cols.insert(0, sens_pars[:, 0])
        return np.column_stack(cols)

    # -- one segment --------------------------------------------------------------------------
    def _segment(self, x: np.ndarray, control: np.ndarray, h: float):
        n, ta = self.n, self.ta
        ta.time = 0.0
        ta.state[:n] = x
        ta.state[n:] = self._var_init
        ta.pars[:] = control
        ta.propagate_until(h)
        end = ta.state[:n].copy()
        sens = ta.state[n:].reshape(n, -1)
        return end, sens[:, :n], sens[:, n:]

    def trajectory(self, w: np.ndarray) -> np.ndarray:
        """The states at all N + 1 segment boundaries, propagated from the nodes of w."""
        nodes, controls, tf = self.unpack(w)
        out = [nodes[0]]
        for j in range(self.M):
            x = nodes[j]
            for i in range(j * self.K, (j + 1) * self.K):
                x = self._segment(x, controls[i], tf / self.N)[0]
                out.append(x)
        return np.array(out)

    def _evaluate(self, w: np.ndarray):
        """Defects (M n,), their Jacobian, and the positions (P, 3) at the altitude constraint's
        points, with their Jacobian (P, 3, w.size). The points are at t = (i + s / checks) h for
        every segment i and s = 0 .. checks - 1, but t = 0: the segment boundaries and checks - 1
        points inside each segment, P = N checks - 1 (at an arc's start the node variables;
        elsewhere propagated, a segment in ``checks`` sub-steps of its one control)."""
        N, n, k, M, K, c = self.N, self.n, self.n_controls, self.M, self.K, self.checks
        nodes, controls, tf = self.unpack(w)
        angles = self._angles(w)
        h = tf / N
        defects = np.empty((M, n))
        jac = np.zeros((M * n, w.size))
        positions = np.empty((N * c - 1, 3))
        positions_jac = np.zeros((N * c - 1, 3, w.size))
        for j in range(1, M):
            positions[j * K * c - 1] = nodes[j, :3]
            positions_jac[j * K * c - 1, :, (j - 1) * n : (j - 1) * n + 3] = np.eye(3)
        for j in range(M):
            x = nodes[j]
            d_node = np.eye(n)
            d_controls = []
            d_tf = np.zeros(n)
            for i in range(j * K, (j + 1) * K):
                d_pars = np.zeros((n, 4))  # d(state)/d(segment i's runtime parameters)
                for sub in range(c):
                    x, a, b = self._segment(x, controls[i], h / c)
                    # Chain rule through the (sub-)segments of this node's arc.
                    d_node = a @ d_node
                    d_controls = [a @ d for d in d_controls]
                    d_pars = a @ d_pars + b
                    if self.free_tf:
                        d_tf = a @ d_tf + self._rhs(x, pars=controls[i]).ravel() / (N * c)
                    point = i * c + sub  # this sub-step's end is constraint point + 1
                    if point < (j + 1) * K * c - 1:  # a point inside the arc
                        positions[point] = x[:3]
                        if j > 0:
                            positions_jac[point, :, (j - 1) * n : j * n] = d_node[:3]
                        here = [*d_controls, self._control_jacobian(d_pars, angles[i])]
                        for i2, d in zip(range(j * K, i + 1), here, strict=True):
                            positions_jac[point, :, M * n + i2 * k : M * n + (i2 + 1) * k] = d[:3]
                        if self.free_tf:
                            positions_jac[point, :, -1] = d_tf[:3]
                d_controls.append(self._control_jacobian(d_pars, angles[i]))
            defects[j] = x - nodes[j + 1]
            rows = slice(j * n, (j + 1) * n)
            if j > 0:
                jac[rows, (j - 1) * n : j * n] = d_node
            jac[rows, j * n : (j + 1) * n] -= np.eye(n)
            for i, d in zip(range(j * K, (j + 1) * K), d_controls, strict=True):
                jac[rows, M * n + i * k : M * n + (i + 1) * k] = d
            if self.free_tf:
                jac[rows, -1] = d_tf
        return defects.ravel(), jac, positions, positions_jac

    def _altitude_and_gradient(self, positions: np.ndarray, step_m: float = 1e-2):
        """Altitudes (m) at non-dimensional positions (P, 3) and their gradients (P, 3) in the
        non-dimensional position (central differences, ``step_m``)."""
        length = self.problem.scenario.units.length_m
        points = positions * length
        offsets = np.vstack([np.eye(3), -np.eye(3)]) * step_m
        stencil = (points[:, None, :] + offsets[None]).reshape(-1, 3)
        values = np.asarray(self._altitude(np.vstack([points, stencil])), float).ravel()
        base, around = values[: len(points)], values[len(points) :].reshape(-1, 6)
        gradient = (around[:, :3] - around[:, 3:]) / (2.0 * step_m) * length
        return base, gradient

    def dense_states(self, w_or_result, fine: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Times and states along the transcription, ``fine`` samples per segment (each segment
        propagated from its start with its constant control; the final state last)."""
        if not (isinstance(fine, int) and fine >= 1):
            raise ValueError(f"fine must be an int >= 1 (samples per segment), got {fine!r}")
        if isinstance(w_or_result, DirectResult):
            nodes, controls, tf = w_or_result.nodes, w_or_result.controls, w_or_result.tf
        else:
            _, controls, tf = self.unpack(w_or_result)
            nodes = self.trajectory(w_or_result)
        n, ta, h = self.n, self.ta, tf / self.N
        times, states = [], []
        for i in range(self.N):
            ta.time = 0.0
            ta.state[:n] = nodes[i]
            ta.state[n:] = self._var_init
            ta.pars[:] = controls[i]
            grid = np.linspace(0.0, h, fine + 1)[: fine if i < self.N - 1 else fine + 1]
            states.append(ta.propagate_grid(grid)[-1][:, :n])
            times.append(i * h + grid)
        return np.concatenate(times), np.vstack(states)

    def altitudes_m(self, states: np.ndarray) -> np.ndarray:
        """Altitudes (m) of non-dimensional states (P, >= 3) on the surface model."""
        if self._altitude is None:
            from spacegc_envs.expert.surface import altitude_function

            self._altitude = altitude_function(self.problem.scenario.name)[0]
        length = self.problem.scenario.units.length_m
        points = np.atleast_2d(states)[:, :3] * length
        return np.asarray(self._altitude(points), float).ravel()

    def altitude_profile(self, w_or_result, fine: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Times and altitudes (m) along the transcription, ``fine`` samples per segment
        (the check between the constrained boundaries)."""
        times, states = self.dense_states(w_or_result, fine)
        return times, self.altitudes_m(states)

    # -- the optimisation ---------------------------------------------------------------------
    def solve(
        self,
        nodes: np.ndarray,
        controls: np.ndarray,
        tf: float,
        maxiter: int = 400,
        ftol: float = 1e-10,
        energy: bool = False,
        restore: bool = False,
        w_start: np.ndarray | None = None,
    ) -> DirectResult:
        """Optimise from an initial guess: node states (N + 1, n), controls (N, 4), tf.

        ``energy=True`` (mass cases) minimises sum(sigma_k^2) instead of the propellant: a smooth,
        convex-in-the-control stage that finds the right basin from a naive guess, whose result
        then starts the propellant (m_f) optimisation.

        ``restore=True``: a feasibility-restoring pass. The objective is the squared distance
        to the guess's decision vector (so m_f moves only as much as the constraints need), the
        constraints are the same: from a nearly feasible point (an optimisation stopped at its
        iteration limit) it is a Newton-like projection onto the constraints. ``w_start``: start
        from this decision vector (e.g. ``last_w``, the previous solve's) instead of packing the
        guess (packing puts the node variables on the propagated arcs' ends).
        """
        N, n, M = self.N, self.n, self.M
        p = self.problem
        if nodes.shape != (N + 1, n) or controls.shape != (N, 4):
            raise ValueError(
                f"guess shapes must be nodes {(N + 1, n)} and controls {(N, 4)}, "
                f"got {nodes.shape} and {controls.shape}"
            )
        self._tf = float(tf)
        w0 = self.pack(nodes, controls, tf) if w_start is None else np.array(w_start, float)
        cache: dict = {}

        def defects(w):
            key = w.tobytes()
            if cache.get("key") != key:
                cache["key"] = key
                cache["value"] = self._evaluate(w)
            return cache["value"]

        def terminal(w):
            nodes_, _, tf_ = self.unpack(w)
            return nodes_[-1, :6] - p.target_state(tf_)

        def terminal_jac(w):
            jac = np.zeros((6, w.size))
            jac[:, (M - 1) * n : (M - 1) * n + 6] = np.eye(6)
            # The GTOC11 target is fixed in its frame; the mass cases have a fixed tf.
            return jac

        if energy and not self.has_throttle:
            raise ValueError("energy=True needs a throttle: a mass case, or fixed_time=True")
        if restore:
            anchor = w0.copy()

            def objective(w):
                return 0.5 * float(np.sum((w - anchor) ** 2)), w - anchor

        elif self.free_tf:

            def objective(w):
                return w[-1], np.eye(1, w.size, w.size - 1).ravel()

        elif energy:
            sigma_at = M * n + self.n_controls * np.arange(N)

            def objective(w):
                g = np.zeros(w.size)
                g[sigma_at] = 2.0 * w[sigma_at] / N
                return float(np.sum(w[sigma_at] ** 2) / N), g

        else:

            def objective(w):
                g = np.zeros(w.size)
                g[(M - 1) * n + 6] = -1.0
                return -w[(M - 1) * n + 6], g

        bounds = [(None, None)] * (M * n)
        for _ in range(N):
            if self.has_throttle:
                bounds.append((0.0, 1.0))
            phi = (None, None) if self.phi_bound is None else (-self.phi_bound, self.phi_bound)
            bounds += [(None, None), phi]
        if self.free_tf:
            bounds.append((0.5 * tf, 2.0 * tf))
        constraints = [
            {"type": "eq", "fun": lambda w: defects(w)[0], "jac": lambda w: defects(w)[1]},
            {"type": "eq", "fun": terminal, "jac": terminal_jac},
        ]
        length = p.scenario.units.length_m
        margin = self.active_margin_m
        bound = self.min_altitude_m
        state = {"active": None}  # None: every constraint point
        if bound is not None and margin is not None:
            state["active"] = np.flatnonzero(self.altitudes_m(defects(w0)[2]) < bound + margin)

        def altitude_cache(w):
            active = state["active"]
            key = (w.tobytes(), None if active is None else active.tobytes())
            if cache.get("altitude_key") != key:
                _, _, positions, positions_jac = defects(w)
                if active is not None:
                    positions, positions_jac = positions[active], positions_jac[active]
                value, gradient = self._altitude_and_gradient(positions)
                cache["altitude_key"] = key
                cache["altitude"] = (
                    (value - bound) / length,
                    np.einsum("pi,piw->pw", gradient, positions_jac) / length,
                )
            return cache["altitude"]

        w_start_ = w0
        iterations = 0
        for _ in range(4):
            these = list(constraints)
            if bound is not None and (state["active"] is None or state["active"].size):
                these.append(
                    {
                        "type": "ineq",
                        "fun": lambda w: altitude_cache(w)[0],
                        "jac": lambda w: altitude_cache(w)[1],
                    }
                )
            result = minimize(
                objective,
                w_start_,
                jac=True,
                method="SLSQP",
                bounds=bounds,
                constraints=these,
                options={"maxiter": max(1, maxiter - iterations), "ftol": ftol},
            )
            iterations += int(result.nit)
            if state["active"] is None:
                break
            # A working set: the points within ``margin`` of the bound at the start. Points that
            # came within it during the solve join, and the solve goes on from where it was.
            near = np.flatnonzero(self.altitudes_m(defects(result.x)[2]) < bound + margin)
            missing = np.setdiff1d(near, state["active"])
            if missing.size == 0 or iterations >= maxiter:
                break
            state["active"] = np.union1d(state["active"], missing)
            w_start_ = result.x
        self.active_points = None if state["active"] is None else int(state["active"].size)
        _, controls_, tf_ = self.unpack(result.x)
        nodes_ = self.trajectory(result.x)
        max_defect = float(
            max(np.max(np.abs(defects(result.x)[0])), np.max(np.abs(terminal(result.x))))
        )
        if bound is not None:
            # The altitude constraint's violation counts too (non-dimensional, as the defects),
            # at every constraint point, in the working set or not.
            low = float(np.min(self.altitudes_m(defects(result.x)[2]) - bound)) / length
            max_defect = max(max_defect, -low)
        objective_value = tf_ if p.time_optimal else float(nodes_[-1, 6])
        if energy:
            objective_value = float(result.fun)
        self.last_w = result.x
        return DirectResult(
            nodes=nodes_,
            controls=controls_,
            tf=tf_,
            objective=objective_value,
            max_defect=max_defect,
            success=bool(result.success and max_defect <= FEASIBILITY_TOL),
            message=str(result.message),
            iterations=iterations,
        )


def guess_from_indirect(problem: Problem, solution, segments: int):
    """Node states and segment-mean controls sampled from an indirect solution (warm start)."""
    from spacegc_envs.expert.solutions import propagate_solution

    tf = solution.time_of_flight
    fine = 20
    times = np.linspace(0.0, tf, segments * fine + 1)
    _, z = propagate_solution(solution, times)
    ev = problem.evaluate(z, solution.epsilon)
    nodes = z[::fine, : problem.n].copy()
    throttle = ev["throttle"][:-1].reshape(segments, fine).mean(axis=1)
    thrust = (ev["throttle"][:, None] * ev["direction"])[:-1].reshape(segments, fine, 3).mean(1)
    controls = np.column_stack([throttle, thrust])
    if problem.time_optimal:
        norms = np.linalg.norm(thrust, axis=1, keepdims=True)
        controls = np.column_stack([np.ones(segments), thrust / np.maximum(norms, 1e-12)])
    return nodes, controls, tf


def guess_naive(problem: Problem, segments: int, tf: float, seed: int | None = None):
    """A guess that knows nothing of the optimum: nodes blended from a coast forwards from x0 and
    a coast backwards from the target (weight t / tf), constant half throttle along the
    velocity-to-target difference (``seed=None``) or along a random direction."""
    n = problem.n
    system = equations_of_motion(problem.constants, hy.expression(0.0), (0.0, 0.0, 0.0))
    ta = hy.taylor_adaptive(system, problem.x0)
    times = np.linspace(0.0, tf, segments + 1)
    forward = ta.propagate_grid(times)[-1][:, :n]
    target = problem.target_state(tf)
    end = np.concatenate([target, problem.x0[6:]])
    ta_back = hy.taylor_adaptive(system, end, time=tf)
    backward = ta_back.propagate_grid(times[::-1])[-1][::-1, :n]
    weight = (times / tf)[:, None]
    nodes = (1.0 - weight) * forward + weight * backward
    if n == 7:
        nodes[:, 6] = 1.0
    if seed is None:
        direction = target[3:6] - forward[-1, 3:6]
    else:
        direction = np.random.default_rng(seed).normal(size=3)
    direction = direction / max(np.linalg.norm(direction), 1e-12)
    controls = np.tile(np.concatenate([[0.5], 0.5 * direction]), (segments, 1))
    return nodes, controls, tf


def _semi_major_axis(problem: Problem, states: np.ndarray) -> np.ndarray:
    """Osculating (inertial) semi-major axis of rotating-frame states (..., >= 6), mu = 1."""
    r = states[..., :3]
    w = np.array([0.0, 0.0, problem.constants.omega])
    v = states[..., 3:6] + np.cross(w, r)
    energy = 0.5 * np.sum(v * v, axis=-1) - 1.0 / np.linalg.norm(r, axis=-1)
    return -0.5 / energy


def guess_coast_spiral(
    problem: Problem,
    segments: int,
    coasts: np.ndarray | None = None,
    inclination_gain: float = 3.0,
    fine: int = 20,
):
    """A physically reasonable guess for the time-optimal case, knowing nothing of the optimum.

    A coast of duration t_c, then full thrust against the inertial velocity (plus a damping
    term -k v_z against the out-of-plane motion, which removes the inclination) until the
    osculating semi-major axis reaches the target's: a braking spiral. t_c (the phasing) is
    chosen from ``coasts`` (default 0, 0.25, ..., 20 TU, more than a synodic period) as the one
    whose end lies closest to the target state; tf is where the spiral ends. Returns nodes
    (segments + 1, n), controls (segments, 4) = (fraction of the segment thrusting, mean
    direction) and tf, sampled from the continuous (feedback-law) trajectory, so the nodes are
    nearly consistent with the piecewise-constant transcription.
    """
    if not problem.time_optimal:
        raise ValueError("guess_coast_spiral is for the time-optimal (constant acceleration) case")
    from spacegc_envs.dynamics import state_variables

    constants = problem.constants
    w = constants.omega
    x, y, z, vx, vy, vz = state_variables(6)[:6]
    # Inertial velocity in rotating coordinates (v + W x r); braking plus out-of-plane damping.
    dx, dy, dz = -(vx - w * y), -(vy + w * x), -vz - inclination_gain * vz
    norm = hy.sqrt(dx * dx + dy * dy + dz * dz)
    law = (dx / norm, dy / norm, dz / norm)
    ta = hy.taylor_adaptive(
        equations_of_motion(constants, hy.par[0], law), problem.x0, pars=[0.0], tol=1e-12
    )
    law_f = hy.cfunc(list(law), vars=[x, y, z, vx, vy, vz])
    target = problem.target_state(0.0)  # the time-optimal target is fixed in its frame
    a_target = float(_semi_major_axis(problem, target))
    dt = 0.02

    def spiral(coast: float):
        ta.time, ta.state[:], ta.pars[0] = 0.0, problem.x0, 0.0
        ta.propagate_until(coast)
        ta.pars[0] = 1.0
        t = coast
        while _semi_major_axis(problem, ta.state) > a_target and t < coast + 1e3:
            t += dt
            ta.propagate_until(t)
        return t, ta.state.copy()

    coasts = np.arange(0.0, 20.0 + 1e-9, 0.25) if coasts is None else np.asarray(coasts)
    errors = []
    for coast in coasts:
        t_end, end = spiral(float(coast))
        errors.append((float(np.linalg.norm(end - target)), float(coast), t_end))
    _, coast, tf = min(errors)
    times = np.linspace(0.0, tf, segments * fine + 1)
    ta.time, ta.state[:], ta.pars[0] = 0.0, problem.x0, 0.0
    states = np.empty((times.size, 6))
    states[0] = problem.x0
    thrusting = np.zeros(times.size - 1)
    for i in range(1, times.size):
        # A sub-interval thrusts if it starts after the coast.
        thrusting[i - 1] = 1.0 if times[i - 1] >= coast - 1e-12 else 0.0
        ta.pars[0] = thrusting[i - 1]
        ta.propagate_until(times[i])
        states[i] = ta.state
    d = law_f(np.ascontiguousarray(states[:-1].T)).T
    thrust = (thrusting[:, None] * d).reshape(segments, fine, 3).mean(axis=1)
    sigma = np.linalg.norm(thrust, axis=1)
    direction = d.reshape(segments, fine, 3).mean(axis=1)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    controls = np.column_stack([np.clip(sigma, 0.0, 1.0), direction])
    return states[::fine].copy(), controls, tf


def fill_coast_directions(controls: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Directions of the (near-)coasting segments, sigma < threshold, replaced by the mean of the
    nearest thrusting neighbours' (where sigma ~ 0 the optimiser never saw them: arbitrary)."""
    out = controls.copy()
    thrusting = np.flatnonzero(controls[:, 0] >= threshold)
    if thrusting.size == 0:
        return out
    for i in np.flatnonzero(controls[:, 0] < threshold):
        before, after = thrusting[thrusting < i], thrusting[thrusting > i]
        v = np.zeros(3)
        if before.size:
            v += controls[before[-1], 1:]
        if after.size:
            v += controls[after[0], 1:]
        out[i, 1:] = v / max(np.linalg.norm(v), 1e-300)
    return out


def solve_time_optimal_naive(
    problem: Problem, segments: int, nodes: int, maxiter: int = 600, verbose: bool = False
):
    """The time-optimal case from :func:`guess_coast_spiral` (no knowledge of the optimum).

    Stage 1: minimum tf with a relaxed throttle sigma in [0, 1] (the guess coasts, so it needs
    one; the guess is then nearly feasible). Stage 2: the problem itself (sigma = 1, constant
    acceleration), from stage 1 with the directions of its coasting segments filled from their
    neighbours. Returns (stage-2 result, stage-1 result, guess tf).
    """
    guess = guess_coast_spiral(problem, segments)
    relaxed = DirectTranscription(problem, segments, nodes=nodes, throttle=True)
    stage1 = relaxed.solve(*guess, maxiter=maxiter)
    if verbose:
        print(f"  stage 1 (relaxed throttle): tf {stage1.tf:.6f}, {stage1.iterations} it")
    controls = fill_coast_directions(stage1.controls)
    controls[:, 0] = 1.0
    exact = DirectTranscription(problem, segments, nodes=nodes)
    stage2 = exact.solve(stage1.nodes, controls, stage1.tf, maxiter=maxiter)
    if verbose:
        print(f"  stage 2 (constant acceleration): tf {stage2.tf:.6f}, {stage2.iterations} it")
    return stage2, stage1, guess[2]


# -- the state-constrained landing -------------------------------------------------------------


def _resolve_start(start):
    """A stored solution from a :class:`Solution`, a scenario name, a stem of ``solutions/`` or a
    path; a ValueError naming ``start`` otherwise."""
    from spacegc_envs.expert.solutions import SOLUTIONS_DIR, Solution, load_solution

    if isinstance(start, Solution):
        return start, start.label
    key = str(start)
    stored = SOLUTIONS_DIR / f"{key}.json"
    try:
        if stored.is_file() and key != "cross_check":
            return load_solution(stored), key
        return load_solution(key), key
    except FileNotFoundError:
        raise ValueError(
            f"start {start!r} is neither a scenario, a stored solution ("
            + ", ".join(sorted(p.stem for p in SOLUTIONS_DIR.glob("*.json")))
            + ") nor a solution file"
        ) from None


def _minimum_on_segments(transcription, result, times, altitudes, fine):
    """The altitude minimum (m) of every segment, the sampled one refined by Brent's method on
    the propagated arc between its neighbouring samples (at the segment's end, on the last
    interval: a dip just before the target falls there): (N,) minima and their times."""
    from scipy.optimize import minimize_scalar

    N, n, ta = transcription.N, transcription.n, transcription.ta
    h = result.tf / N

    def altitude_at(i: int, dt: float) -> float:
        ta.time = 0.0
        ta.state[:n] = result.nodes[i]
        ta.state[n:] = transcription._var_init
        ta.pars[:] = result.controls[i]
        ta.propagate_until(float(dt))
        return float(transcription.altitudes_m(ta.state[:n])[0])

    minima, at = np.empty(N), np.empty(N)
    for i in range(N):
        seg = altitudes[i * fine : (i + 1) * fine + 1]  # the next segment's start closes it
        j = int(np.argmin(seg))
        minima[i], at[i] = seg[j], times[i * fine + j]
        if j > 0:
            dt = j * h / fine
            step = h / fine
            found = minimize_scalar(
                lambda s, i=i: altitude_at(i, s),
                bounds=(dt - step, min(dt + step, h)),
                method="bounded",
                options={"xatol": 1e-6 * step},
            )
            if found.fun < minima[i]:
                minima[i], at[i] = float(found.fun), i * h + float(found.x)
    return minima, at


def landing_check(transcription, result, level_m: float, fine: int = 50) -> dict:
    """Where a direct solution of a landing stays, against the surface model: the altitude at the
    constrained segment boundaries, its minimum inside every segment (``fine`` samples per
    segment, each segment's minimum refined), and where the environment's terminal event (the
    first descent to ``level_m``) fires, relative to the target.

    Altitudes (m, on the surface model): ``min_altitude_at_constraint_points_m`` (where the
    transcription constrains it), ``min_altitude_at_boundaries_m`` (segment boundaries 1..N-1),
    ``min_altitude_between_boundaries_m`` (every segment but the last, sampled and refined),
    ``min_altitude_last_segment_m`` (it ends at the target, on the level) and
    ``min_altitude_m`` (all of it). The event: the first crossing of the level among the samples
    and refined minima, located by Brent's method; its distance and speed to the target and
    whether they are within the scenario's c_r and c_v (``event_converged``)."""
    from scipy.optimize import brentq

    from spacegc_envs.expert.surface import revolutions

    problem = transcription.problem
    scenario = problem.scenario
    units = scenario.units
    N, n, ta = transcription.N, transcription.n, transcription.ta
    times, states = transcription.dense_states(result, fine)
    h_m = transcription.altitudes_m(states)
    minima, minima_at = _minimum_on_segments(transcription, result, times, h_m, fine)
    boundaries = h_m[fine : N * fine : fine]  # boundaries 1 .. N-1
    transcription._tf = result.tf
    w = transcription.pack(result.nodes, result.controls, result.tf)
    constrained = transcription.altitudes_m(transcription._evaluate(w)[2])
    h = result.tf / N

    def state_at(t: float) -> np.ndarray:
        i = min(int(t / h), N - 1)
        ta.time = 0.0
        ta.state[:n] = result.nodes[i]
        ta.state[n:] = transcription._var_init
        ta.pars[:] = result.controls[i]
        ta.propagate_until(float(t - i * h))
        return ta.state[:n].copy()

    # The samples and the refined minima together: a dip below the level between samples counts.
    order = np.argsort(np.concatenate([times, minima_at]), kind="stable")
    t_all = np.concatenate([times, minima_at])[order]
    h_all = np.concatenate([h_m, minima])[order]
    inside = t_all < result.tf * (1.0 - 1e-12)
    below = np.nonzero(inside[1:] & (h_all[1:] <= level_m))[0]
    if below.size == 0:
        t_event, event_state = result.tf, result.nodes[-1]
    else:
        k = int(below[0]) + 1
        t_event = brentq(
            lambda t: float(transcription.altitudes_m(state_at(t))[0]) - level_m,
            float(t_all[k - 1]),
            float(t_all[k]),
            xtol=1e-12 * result.tf,
        )
        event_state = state_at(t_event)
    target_m = np.asarray(scenario.target_position_m, float)
    target_m_s = np.asarray(scenario.target_velocity_m_s, float)
    distance = float(np.linalg.norm(event_state[:3] * units.length_m - target_m))
    speed = float(np.linalg.norm(event_state[3:6] * units.velocity_m_s - target_m_s))
    end = result.nodes[-1]
    return {
        "samples_per_segment": fine,
        "constraint_points_per_segment": transcription.checks,
        "min_altitude_at_constraint_points_m": float(np.min(constrained)),
        "min_altitude_at_boundaries_m": float(np.min(boundaries)),
        "min_altitude_between_boundaries_m": float(np.min(minima[:-1])),
        "min_altitude_between_boundaries_time_s": float(
            minima_at[int(np.argmin(minima[:-1]))] * units.time_s
        ),
        "min_altitude_last_segment_m": float(minima[-1]),
        "min_altitude_m": float(min(np.min(minima), np.min(h_m))),
        "final_altitude_m": float(h_m[-1]),
        "terminal_position_error_m": float(np.linalg.norm(end[:3] * units.length_m - target_m)),
        "terminal_velocity_error_m_s": float(
            np.linalg.norm(end[3:6] * units.velocity_m_s - target_m_s)
        ),
        "revolutions": revolutions(states),
        "event_level_m": float(level_m),
        "event_at_target": bool(below.size == 0),
        "event_time_s": float(t_event * units.time_s),
        "event_before_tf_s": float((result.tf - t_event) * units.time_s),
        "event_distance_to_target_m": distance,
        "event_speed_m_s": speed,
        "event_converged": bool(
            distance <= scenario.convergence_position_m
            and speed <= scenario.convergence_velocity_m_s
        ),
    }


def reflight(transcription, result: DirectResult) -> DirectResult:
    """The result's controls flown once from x0 (no node restarts): the segment boundaries of the
    trajectory the controls actually give, as a DirectResult (its ``max_defect`` is the flown end's
    miss of the target, non-dimensional). The transcription's own nodes restart every arc at its
    node variable; a re-flight carries their defects on, amplified by the dynamics."""
    problem = transcription.problem
    n = transcription.n
    h = result.tf / transcription.N
    x = np.asarray(problem.x0, float).copy()
    states = [x]
    for control in result.controls:
        x = transcription._segment(x, control, h)[0]
        states.append(x)
    nodes = np.array(states)
    miss = float(np.max(np.abs(nodes[-1, :6] - problem.target_state(result.tf))))
    return DirectResult(
        nodes=nodes,
        controls=result.controls.copy(),
        tf=result.tf,
        objective=float(nodes[-1, 6]) if n == 7 else result.tf,
        max_defect=miss,
        success=result.success,
        message="re-flown from x0",
        iterations=result.iterations,
    )


REFLOWN_KEYS = (
    "min_altitude_m",
    "min_altitude_between_boundaries_m",
    "terminal_position_error_m",
    "terminal_velocity_error_m_s",
    "event_at_target",
    "event_time_s",
    "event_distance_to_target_m",
    "event_speed_m_s",
    "event_converged",
)


def counts_as_landing(report: dict) -> bool:
    """A converged landing: feasible (violation <= :data:`FEASIBILITY_TOL`), above the surface
    model's zero all the way and the event firing within c_r and c_v of the target, on the
    transcription's arcs and on the re-flight from x0 alike."""
    return bool(
        report["feasible"]
        and report["min_altitude_m"] > 0.0
        and report["event_converged"]
        and report["reflown"]["min_altitude_m"] > 0.0
        and report["reflown"]["event_converged"]
    )


def constrained_landing(
    start="67p",
    segments: int = 60,
    nodes: int = 6,
    tf_h: float | None = None,
    min_altitude_m: float | None = None,
    guess: str = "warm",
    fine: int = 50,
    maxiter: int = 400,
    checks: int = 5,
    previous: DirectResult | None = None,
    restore: bool = True,
    restore_maxiter: int = 100,
    active_margin_m: float | None = None,
) -> tuple[dict, DirectResult]:
    """A feasible state-constrained direct solution of a landing, and its check.

    The constraint is altitude >= ``min_altitude_m`` (default: the environment's event level, for
    67P the surface model's level set through the target, 51.5 m above its zero) at every segment
    boundary but the last (the target lies on the level) and, with ``checks`` > 1, at ``checks -
    1`` equally spaced points inside every segment; between them the altitude is checked
    (:func:`landing_check`). A feasible result is an upper bound on the propellant of the
    continuous problem with that state constraint (its m_f a lower bound on the best achievable),
    short of it by the piecewise-constant control's discretisation error.

    ``guess="warm"`` starts from ``start`` (a stored solution: a scenario's nominal, a stem of
    ``solutions/`` such as ``"67p_paper_local"``, or a path): node states and segment-mean
    controls sampled from its continuous control. Those arcs are propagated first, and a start
    whose arcs pass through the body (below the model's zero before the end) is refused: SLSQP
    does not recover from one (measured: from the through-the-body 0.5-revolution extremal, "more
    than 3n iterations in LSQ subproblem"). ``guess="naive"`` uses only the start's scenario and
    tf: blended coasts (:func:`guess_naive`), minimum energy, then minimum propellant, both without
    the altitude constraint, whose result (checked above ground) starts the constrained solve. ``tf_h``: the time of flight (h; default the start's). ``previous``:
    a direct result to start from instead (continuation in tf: its nodes and controls, the time
    stretched; or refinement: its segments split, when their number divides ``segments``).

    ``restore``: where SLSQP stops short of its optimality test (the iteration limit, or a line
    search failing), a feasibility-restoring pass follows (``solve(restore=True)``, at most
    ``restore_maxiter`` iterations, from SLSQP's last iterate), kept if it lowers the violation.
    The report says whether the result is feasible (violation <= :data:`FEASIBILITY_TOL`),
    whether SLSQP's optimality test passed (``slsqp_converged``), and checks the result twice: on
    the transcription's arcs and re-flown from x0 (``reflown``, :func:`reflight`);
    ``converged_landing`` is :func:`counts_as_landing`. ``active_margin_m``: the altitude bound
    as a working set (:class:`DirectTranscription`): only the points within that margin of it are
    SLSQP's constraints, all are checked.
    """
    import time

    from spacegc_envs.expert.surface import altitude_function, event_level_m

    solution, name = _resolve_start(start)
    problem = solution.problem
    body = problem.scenario.name
    if problem.n != 7:
        raise ValueError(f"start {name!r} is not a mass-optimal landing (scenario {body!r})")
    try:
        altitude = altitude_function(body)[0]
    except FileNotFoundError:
        raise ValueError(
            f"start {name!r}: scenario {body!r} has no surface model (not a landing)"
        ) from None
    if guess not in ("warm", "naive"):
        raise ValueError(f"guess must be 'warm' or 'naive', got {guess!r}")
    if not (isinstance(fine, int) and fine >= 2):
        raise ValueError(f"fine must be an int >= 2 (samples per segment), got {fine!r}")
    level = event_level_m(body, altitude)
    bound = level if min_altitude_m is None else float(min_altitude_m)
    if not np.isfinite(bound):
        raise ValueError(f"min_altitude_m must be finite, got {min_altitude_m!r}")
    time_s = problem.scenario.units.time_s
    tf = solution.time_of_flight if tf_h is None else float(tf_h) * 3600.0 / time_s
    if not (np.isfinite(tf) and tf > 0.0):
        raise ValueError(f"tf_h must be a positive number of hours, got {tf_h!r}")
    transcription = DirectTranscription(
        problem,
        segments,
        nodes=nodes,
        min_altitude_m=bound,
        altitude=altitude,
        checks=checks,
        active_margin_m=active_margin_m,
    )
    began = time.perf_counter()
    stages = {}
    if previous is not None:
        coarse = previous.controls.shape[0]
        if segments % coarse:
            raise ValueError(
                f"previous has {coarse} segments, which do not divide segments = {segments}"
            )
        # A finer grid from a coarser result: each segment split, its control kept, the new
        # boundaries on its propagated arc (the same trajectory, feasible as it was).
        split = segments // coarse
        coarse_grid = DirectTranscription(problem, coarse, nodes=1, altitude=altitude)
        start_nodes = coarse_grid.dense_states(previous, split)[1]
        start_controls = np.repeat(previous.controls, split, axis=0)
    elif guess == "warm":
        start_nodes, start_controls, _ = guess_from_indirect(problem, solution, segments)
    else:
        # Nothing of the optimum: blended coasts, minimum energy, then minimum propellant, without
        # the altitude constraint (with it SLSQP fails from these coasts: "More than 3*n
        # iterations in LSQ subproblem", measured at 20 and 60 segments); the result, checked
        # like any start, then starts the constrained problem.
        free = DirectTranscription(problem, segments, nodes=nodes, altitude=altitude)
        energy = free.solve(*guess_naive(problem, segments, tf), maxiter=maxiter, energy=True)
        thrust = energy.controls[:, 1:] * energy.controls[:, :1]
        unconstrained = free.solve(
            energy.nodes, np.column_stack([energy.controls[:, 0], thrust]), tf, maxiter=maxiter
        )
        stages = {
            "energy_stage_feasible": energy.success,
            "energy_stage_iterations": energy.iterations,
            "unconstrained_stage_feasible": unconstrained.success,
            "unconstrained_stage_final_mass_fraction": unconstrained.objective,
            "unconstrained_stage_iterations": unconstrained.iterations,
        }
        start_nodes, start_controls = unconstrained.nodes, unconstrained.controls
    transcription._tf = tf
    w0 = transcription.pack(start_nodes, start_controls, tf)
    _, start_altitudes = transcription.altitude_profile(w0, fine)
    start_min = float(np.min(start_altitudes[:-1]))
    if start_min < 0.0:
        raise ValueError(
            f"start {name!r} ({guess}) passes through the body: altitude {start_min:.1f} m on "
            f"its {segments}-segment arcs; start from a trajectory above ground"
        )
    result = transcription.solve(start_nodes, start_controls, tf, maxiter=maxiter)
    restoration = None
    if restore and not result.success and result.max_defect < 1e-2:
        before = result
        restored = transcription.solve(
            start_nodes,
            start_controls,
            tf,
            maxiter=restore_maxiter,
            restore=True,
            w_start=transcription.last_w,
        )
        restoration = {
            "violation_before": before.max_defect,
            "final_mass_fraction_before": before.objective,
            "violation_after": restored.max_defect,
            "final_mass_fraction_after": restored.objective,
            "iterations": restored.iterations,
            "slsqp_message": restored.message,
            "kept": restored.max_defect < before.max_defect,
        }
        if restored.max_defect < before.max_defect:
            # Feasibility restored; the optimality test is still the optimisation's.
            restored.success, restored.iterations = False, before.iterations
            restored.message = f"{before.message} (then restored: {restored.message})"
            result = restored
    seconds = time.perf_counter() - began
    check = landing_check(transcription, result, level, fine)
    flown = landing_check(transcription, reflight(transcription, result), level, fine)
    report = {
        "scenario": body,
        "start": name,
        "guess": guess,
        "refined_from_segments": None if previous is None else int(previous.controls.shape[0]),
        "segments": segments,
        "nodes": transcription.M,
        "tf_h": tf * time_s / 3600.0,
        "min_altitude_constraint_m": bound,
        "final_mass_fraction": result.objective,
        "feasible": result.feasible,
        "feasibility_tolerance": FEASIBILITY_TOL,
        "slsqp_converged": result.success,
        "max_violation": result.max_defect,
        "start_final_mass_fraction": solution.final_mass_fraction,
        "start_tf_h": solution.time_of_flight_s / 3600.0,
        "difference_from_start": result.objective - solution.final_mass_fraction,
        "start_min_altitude_m": start_min,
        **check,
        "reflown": {key: flown[key] for key in REFLOWN_KEYS},
        **stages,
        "iterations": result.iterations,
        "slsqp_message": result.message,
        "active_margin_m": active_margin_m,
        "active_points": transcription.active_points,
        "restoration": restoration,
        "seconds": seconds,
    }
    report["converged_landing"] = counts_as_landing(report)
    return report, result


SWEEP_FORMAT = "spacegc-envs/direct-landing-sweep"
SWEEP_PATH = Path(__file__).resolve().parent / "families" / "direct_67p.json"
SWEEP_PLOT = Path(__file__).resolve().parents[2] / "docs" / "67p_direct_sweep.png"


def result_to_json(result: DirectResult) -> dict:
    """What re-flies a direct solution: tf and the controls (x0 is the scenario's), with the
    transcription's segment-boundary states for checks."""
    return {
        "tf": result.tf,
        "controls": result.controls.tolist(),
        "nodes": result.nodes.tolist(),
        "max_violation": result.max_defect,
        "slsqp_converged": result.success,
    }


def result_from_json(data: dict) -> DirectResult:
    nodes = np.array(data["nodes"], float)
    return DirectResult(
        nodes=nodes,
        controls=np.array(data["controls"], float),
        tf=float(data["tf"]),
        objective=float(nodes[-1, 6]) if nodes.shape[1] == 7 else float(data["tf"]),
        max_defect=float(data["max_violation"]),
        success=bool(data["slsqp_converged"]),
        message="loaded",
        iterations=0,
    )


def best_landing(points: list[dict]) -> dict | None:
    """The point of a sweep with the highest m_f among those that count as converged landings."""
    good = [p for p in points if p["converged_landing"]]
    return max(good, key=lambda p: p["final_mass_fraction"]) if good else None


def write_reference(sweep: dict, out: Path, tf_h: float | None = None, fine: int = 50) -> dict:
    """The sweep's best converged landing (or its point at ``tf_h``), checked again on the
    transcription's arcs and re-flown from x0, written as a direct solution file
    (:class:`~spacegc_envs.expert.solutions.DirectSolution`); returns the re-flown check."""
    from spacegc_envs.expert.pontryagin import Problem
    from spacegc_envs.expert.solutions import DirectSolution
    from spacegc_envs.expert.surface import event_level_m

    if tf_h is None:
        point = best_landing(sweep["points"])
        if point is None:
            raise ValueError("the sweep has no converged landing")
    else:
        point = min(sweep["points"], key=lambda p: abs(p["tf_h"] - tf_h))
        if not point["converged_landing"]:
            raise ValueError(f"the sweep's point at {point['tf_h']} h is no converged landing")
    problem = Problem.of(sweep["scenario"])
    result = result_from_json(point["solution"])
    transcription = DirectTranscription(
        problem,
        point["segments"],
        nodes=point["nodes"],
        min_altitude_m=point["min_altitude_constraint_m"],
        checks=point["constraint_points_per_segment"],
    )
    level = event_level_m(problem.scenario.name)
    check = landing_check(transcription, result, level, fine)
    flown = landing_check(transcription, reflight(transcription, result), level, fine)
    solution = DirectSolution(
        scenario=problem.scenario.name,
        label="reference: the best converged landing found (state-constrained direct method)",
        time_of_flight=result.tf,
        initial_state=np.asarray(problem.x0, float).copy(),
        controls=result.controls,
        nodes=result.nodes,
        max_violation=result.max_defect,
        transcription={
            "segments": point["segments"],
            "shooting_nodes": point["nodes"],
            "constraint_points_per_segment": point["constraint_points_per_segment"],
            "min_altitude_constraint_m": point["min_altitude_constraint_m"],
            "feasibility_tolerance": FEASIBILITY_TOL,
            "slsqp_converged": point["slsqp_converged"],
            "iterations": point["iterations"],
            "slsqp_message": point["slsqp_message"],
        },
        landing_check=check,
        reflown_check=flown,
        method="state-constrained direct multiple shooting (SLSQP; altitude >= the event level "
        "at the segment boundaries and inside the segments), continued in tf from the 11.40 h "
        "extremal (python -m spacegc_envs.expert.direct --store families/direct_67p.json), the "
        "best point that counts as a converged landing; no costates",
        notes="a feasible piecewise-constant control, not an extremal: its m_f is achievable "
        "(a lower bound on the state-constrained optimum, short of it by the discretisation). "
        "The BGOE bundles need costates and stay on the extremal nominal (67p.json)",
    )
    solution.save(out)
    return flown


def plot_sweep(sweep: dict, path: Path = SWEEP_PLOT, family_path: Path | None = None) -> Path:
    """m_f/m0 against tf (the sweep's points: filled where they count as converged landings;
    the 0.5-revolution extremals beside them) and the event's miss distance and speed."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = sorted(sweep["points"], key=lambda p: p["tf_h"])
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8.0, 6.4), dpi=120, sharex=True)
    family_path = family_path or SWEEP_PATH.parent / "67p_0.5rev.json"
    tf_all = [p["tf_h"] for p in points]
    if family_path.exists():
        family = json.loads(family_path.read_text())
        lo, hi = min(tf_all) - 0.3, max(tf_all) + 0.3
        ext = [q for q in family["points"] if lo <= q["tf_h"] <= hi]
        tf = np.array([q["tf_h"] for q in ext])
        mf = np.array([q["final_mass_fraction"] for q in ext])
        good = np.array([q["event_converged"] and q["min_altitude_m"] > 0.0 for q in ext])
        ax.plot(tf, mf, ":", color="tab:blue", lw=1.0, label="0.5-rev extremals (no constraint)")
        ax.plot(
            tf, np.where(good, mf, np.nan), "-", color="tab:blue", lw=3.0,
            label="0.5-rev extremals: converged landing",
        )  # fmt: skip
    for kind, marker, label in (
        (True, "o", "direct, converged landing (feasible, above ground, event in the radii)"),
        (False, "x", "direct, not counted"),
    ):
        sel = [p for p in points if p["converged_landing"] == kind]
        if sel:
            ax.plot(
                [p["tf_h"] for p in sel], [p["final_mass_fraction"] for p in sel], marker,
                color="tab:red", mfc="tab:red" if kind else "none", label=label,
            )  # fmt: skip
    best = best_landing(points)
    if best is not None:
        ax.plot(
            [best["tf_h"]], [best["final_mass_fraction"]], "k*", ms=12, label="best (reference)"
        )
    ax.set_ylabel("m_f / m0")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(
        f"67P: state-constrained direct landings ({points[0]['segments']} segments), "
        "continued in tf"
    )
    # Markers only (several points may share a tf), log scales floored at 1 mm and 1e-5 m/s
    # (an event at the target is at 0).
    ax2.semilogy(
        tf_all,
        [max(p["reflown"]["event_distance_to_target_m"], 1e-3) for p in points],
        "o",
        color="tab:red",
        label="event's distance to the target (m), re-flown (floor 1 mm)",
    )
    ax2.axhline(5.0, color="tab:red", ls="--", lw=0.8, label="c_r = 5 m")
    ax3 = ax2.twinx()
    ax3.semilogy(
        tf_all,
        [max(p["reflown"]["event_speed_m_s"], 1e-5) for p in points],
        "s",
        color="tab:green",
        mfc="none",
        label="event's speed (m/s), re-flown (floor 1e-5)",
    )
    ax3.axhline(0.05, color="tab:green", ls="--", lw=0.8, label="c_v = 0.05 m/s")
    ax2.set_ylabel("distance (m)")
    ax3.set_ylabel("speed (m/s)")
    ax2.set_xlabel("time of flight tf (h)")
    ax2.grid(alpha=0.3)
    lines = ax2.get_legend_handles_labels()
    lines3 = ax3.get_legend_handles_labels()
    ax2.legend(lines[0] + lines3[0], lines[1] + lines3[1], fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m spacegc_envs.expert.direct``: a state-constrained direct landing, as JSON.

    With ``--store`` the runs form a sweep (continuation in tf), stored with each result's
    controls (``families/direct_67p.json`` for the committed one) and plotted with ``--plot``;
    ``--resume`` continues a stored sweep from its last feasible point, skipping the tf it has.
    """
    import argparse
    import json
    import time

    parser = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="67p", help="landing scenario (default 67p)")
    parser.add_argument(
        "--start", help="stored solution to start from (default: the scenario's nominal)"
    )
    parser.add_argument(
        "--segments",
        type=int,
        nargs="+",
        default=[60],
        help="control segments (default 60); several: each grid refined from the previous "
        "result (each count dividing the next)",
    )
    parser.add_argument("--nodes", type=int, default=6, help="shooting nodes (default 6)")
    parser.add_argument(
        "--tf-h",
        type=float,
        nargs="+",
        help="time(s) of flight in hours (default: the start's); several: continuation in tf "
        "(on the last grid), each from the previous feasible result",
    )
    parser.add_argument(
        "--min-altitude-m", type=float, help="altitude bound in m (default: the event level)"
    )
    parser.add_argument("--guess", choices=("warm", "naive"), default="warm")
    parser.add_argument(
        "--checks", type=int, default=5, help="constraint points per segment (default 5)"
    )
    parser.add_argument("--fine", type=int, default=50, help="check samples per segment")
    parser.add_argument("--maxiter", type=int, default=400, help="SLSQP iterations")
    parser.add_argument("--json", help="also write the report to this file")
    parser.add_argument(
        "--no-restore", action="store_true", help="no feasibility-restoring pass after SLSQP"
    )
    parser.add_argument(
        "--active-margin-m",
        type=float,
        help="constrain only the points within this margin (m) of the altitude bound (a working "
        "set; all are checked); default: all points",
    )
    parser.add_argument(
        "--store",
        help="store the runs as a sweep (reports and controls) in this JSON file (the committed "
        f"one: {SWEEP_PATH.relative_to(SWEEP_PATH.parents[3])})",
    )
    parser.add_argument("--resume", action="store_true", help="continue the --store sweep")
    parser.add_argument("--plot", help="plot the --store sweep to this PNG (after every run)")
    parser.add_argument(
        "--write-reference",
        metavar="OUT",
        help="write the --store sweep's best converged landing as a direct solution file "
        "(solutions/direct/67p.json) and exit",
    )
    args = parser.parse_args(argv)
    if args.write_reference:
        if not args.store:
            parser.exit(2, "error: --write-reference needs --store (the sweep)\n")
        sweep = json.loads(Path(args.store).read_text())
        flown = write_reference(sweep, Path(args.write_reference), fine=args.fine)
        print(json.dumps(flown, indent=1))
        if args.plot:
            plot_sweep(sweep, Path(args.plot))
        return 0
    reports, previous = [], None
    runs = [(n, (args.tf_h or [None])[0]) for n in args.segments]
    runs += [(args.segments[-1], tf_h) for tf_h in (args.tf_h or [])[1:]]
    sweep = None
    if args.store:
        store = Path(args.store)
        if args.resume and store.exists():
            sweep = json.loads(store.read_text())
            if sweep.get("format") != SWEEP_FORMAT:
                parser.exit(2, f"error: {store} is not a {SWEEP_FORMAT} file\n")
            # A point is done if the sweep has its grid, tf, bound and constraint points per
            # segment (the default bound, the event level, as the sweep's first point has it).
            default_bound = (
                sweep["points"][0]["min_altitude_constraint_m"] if sweep["points"] else 0.0
            )
            bound = default_bound if args.min_altitude_m is None else args.min_altitude_m

            def key(segments, tf_h, bound_m, checks):
                return (segments, round(tf_h, 9), round(bound_m, 6), checks)

            done = {
                key(
                    p["segments"],
                    p["tf_h"],
                    p["min_altitude_constraint_m"],
                    p["constraint_points_per_segment"],
                )
                for p in sweep["points"]
            }
            runs = [r for r in runs if r[1] is None or key(*r, bound, args.checks) not in done]
            # The warm start: the longest-tf converged landing up to the first tf to run (else
            # the longest-tf feasible point).
            first = runs[0][1] if runs and runs[0][1] is not None else np.inf
            below = [p for p in sweep["points"] if p["tf_h"] <= first + 1e-9]
            good = [p for p in below if p["converged_landing"]] or [
                p for p in below if p["feasible"]
            ]
            if good:
                previous = result_from_json(max(good, key=lambda p: p["tf_h"])["solution"])
        else:
            from spacegc_envs.expert.surface import model_digest

            sweep = {
                "format": SWEEP_FORMAT,
                "version": 1,
                "scenario": args.scenario,
                "model_sha256_16": model_digest(args.scenario),
                "feasibility_tolerance": FEASIBILITY_TOL,
                "counts_as_landing": "feasible (max violation of the defects, the rendezvous "
                "and the altitude bound <= feasibility_tolerance, non-dimensional), above the "
                "surface model's zero all the way (sampled and refined on the propagated arcs) "
                "and the event (the level set through the target) first firing within c_r and "
                "c_v of the target: on the transcription's arcs and re-flown from x0 alike",
                "runs": [],
                "points": [],
            }
        sweep["runs"].append(
            {"argv": list(argv) if argv is not None else sys.argv[1:], "started": time.ctime()}
        )
    for segments, tf_h in runs:
        try:
            report, result = constrained_landing(
                args.start or args.scenario,
                segments=segments,
                nodes=args.nodes,
                tf_h=tf_h,
                min_altitude_m=args.min_altitude_m,
                guess=args.guess,
                fine=args.fine,
                maxiter=args.maxiter,
                checks=args.checks,
                previous=previous,
                restore=not args.no_restore,
                active_margin_m=args.active_margin_m,
            )
        except ValueError as exc:
            parser.exit(2, f"error: {exc}\n")
        print(json.dumps(report, indent=1), flush=True)
        reports.append(report)
        if report["feasible"]:
            previous = result
        if sweep is not None:
            sweep["points"].append({**report, "solution": result_to_json(result)})
            sweep["points"].sort(key=lambda p: (p["segments"], p["tf_h"]))
            best = best_landing(sweep["points"])
            sweep["best_tf_h"] = None if best is None else best["tf_h"]
            store.parent.mkdir(parents=True, exist_ok=True)
            store.write_text(json.dumps(sweep, indent=1) + "\n")
            if args.plot:
                plot_sweep(sweep, Path(args.plot))
        if args.json:
            Path(args.json).write_text(json.dumps(reports, indent=1) + "\n")
    return 0 if all(r["feasible"] for r in reports) else 1


if __name__ == "__main__":
    raise SystemExit(main())
