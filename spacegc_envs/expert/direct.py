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
"""

from __future__ import annotations

from dataclasses import dataclass

import heyoka as hy
import numpy as np
from scipy.optimize import minimize

from spacegc_envs.dynamics import equations_of_motion, zoh_control
from spacegc_envs.expert.pontryagin import Problem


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
    ) -> None:
        """``phi_bound``: |phi| <= phi_bound (None: unbounded). Default: unbounded for the
        time-optimal case, pi/2 for the mass cases (see the module docstring).

        ``min_altitude_m`` (landings): the state constraint altitude >= min_altitude_m at every
        segment boundary but the last (the target), with ``altitude(points_m) -> m`` (default:
        the body's shipped surface model); :meth:`altitude_profile` checks it between them.

        ``fixed_time=True`` on the time-optimal case gives it a free throttle and a fixed tf
        (a minimum-energy stage for naive starts); by default tf is free there."""
        if not (isinstance(segments, int) and segments >= 2):
            raise ValueError(f"segments must be an int >= 2, got {segments!r}")
        if not (isinstance(nodes, int) and nodes >= 1 and segments % nodes == 0):
            raise ValueError(f"nodes must be an int >= 1 dividing segments, got {nodes!r}")
        # Few nodes: SLSQP's dense subproblem costs O(variables^3), and the controls already
        # number 4 N; a node every K segments keeps the arcs short enough to stay well posed.
        self.M = nodes
        self.K = segments // nodes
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
        """Defects (M n,), their Jacobian, and the positions (N - 1, 3) at the segment
        boundaries 1..N-1 (propagated inside an arc, the node variables at arc starts) with
        their Jacobian (N - 1, 3, w.size)."""
        N, n, k, M, K = self.N, self.n, self.n_controls, self.M, self.K
        nodes, controls, tf = self.unpack(w)
        angles = self._angles(w)
        h = tf / N
        defects = np.empty((M, n))
        jac = np.zeros((M * n, w.size))
        positions = np.empty((N - 1, 3))
        positions_jac = np.zeros((N - 1, 3, w.size))
        for j in range(1, M):
            positions[j * K - 1] = nodes[j, :3]
            positions_jac[j * K - 1, :, (j - 1) * n : (j - 1) * n + 3] = np.eye(3)
        for j in range(M):
            x = nodes[j]
            d_node = np.eye(n)
            d_controls = []
            d_tf = np.zeros(n)
            for i in range(j * K, (j + 1) * K):
                x, a, b = self._segment(x, controls[i], h)
                # Chain rule through the segments of this node's arc.
                d_node = a @ d_node
                d_controls = [a @ d for d in d_controls]
                d_controls.append(self._control_jacobian(b, angles[i]))
                if self.free_tf:
                    d_tf = a @ d_tf + self._rhs(x, pars=controls[i]).ravel() / N
                if i < (j + 1) * K - 1:  # a boundary inside the arc
                    positions[i] = x[:3]
                    if j > 0:
                        positions_jac[i, :, (j - 1) * n : j * n] = d_node[:3]
                    for i2, d in zip(range(j * K, i + 1), d_controls, strict=True):
                        positions_jac[i, :, M * n + i2 * k : M * n + (i2 + 1) * k] = d[:3]
                    if self.free_tf:
                        positions_jac[i, :, -1] = d_tf[:3]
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

    def altitude_profile(self, w_or_result, fine: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Times and altitudes (m) along the transcription, ``fine`` samples per segment
        (the check between the constrained boundaries)."""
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
        z = np.vstack(states)
        altitude = (
            self._altitude
            or __import__(
                "spacegc_envs.expert.surface", fromlist=["altitude_function"]
            ).altitude_function(self.problem.scenario.name)[0]
        )
        length = self.problem.scenario.units.length_m
        return np.concatenate(times), np.asarray(altitude(z[:, :3] * length), float).ravel()

    # -- the optimisation ---------------------------------------------------------------------
    def solve(
        self,
        nodes: np.ndarray,
        controls: np.ndarray,
        tf: float,
        maxiter: int = 400,
        ftol: float = 1e-10,
        energy: bool = False,
    ) -> DirectResult:
        """Optimise from an initial guess: node states (N + 1, n), controls (N, 4), tf.

        ``energy=True`` (mass cases) minimises sum(sigma_k^2) instead of the propellant: a smooth,
        convex-in-the-control stage that finds the right basin from a naive guess, whose result
        then starts the propellant (m_f) optimisation.
        """
        N, n, M = self.N, self.n, self.M
        p = self.problem
        if nodes.shape != (N + 1, n) or controls.shape != (N, 4):
            raise ValueError(
                f"guess shapes must be nodes {(N + 1, n)} and controls {(N, 4)}, "
                f"got {nodes.shape} and {controls.shape}"
            )
        self._tf = float(tf)
        w0 = self.pack(nodes, controls, tf)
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
        if self.free_tf:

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
        if self.min_altitude_m is not None:
            length = p.scenario.units.length_m

            def altitude_cache(w):
                key = w.tobytes()
                if cache.get("altitude_key") != key:
                    _, _, positions, positions_jac = defects(w)
                    value, gradient = self._altitude_and_gradient(positions)
                    cache["altitude_key"] = key
                    cache["altitude"] = (
                        (value - self.min_altitude_m) / length,
                        np.einsum("pi,piw->pw", gradient, positions_jac) / length,
                    )
                return cache["altitude"]

            constraints.append(
                {
                    "type": "ineq",
                    "fun": lambda w: altitude_cache(w)[0],
                    "jac": lambda w: altitude_cache(w)[1],
                }
            )
        result = minimize(
            objective,
            w0,
            jac=True,
            method="SLSQP",
            bounds=bounds,
            constraints=constraints,
            options={"maxiter": maxiter, "ftol": ftol},
        )
        _, controls_, tf_ = self.unpack(result.x)
        nodes_ = self.trajectory(result.x)
        max_defect = float(
            max(np.max(np.abs(defects(result.x)[0])), np.max(np.abs(terminal(result.x))))
        )
        if self.min_altitude_m is not None:
            # The altitude constraint's violation counts too (non-dimensional, as the defects).
            low = float(np.min(altitude_cache(result.x)[0]))
            max_defect = max(max_defect, -low)
        objective_value = tf_ if p.time_optimal else float(nodes_[-1, 6])
        if energy:
            objective_value = float(result.fun)
        return DirectResult(
            nodes=nodes_,
            controls=controls_,
            tf=tf_,
            objective=objective_value,
            max_defect=max_defect,
            success=bool(result.success and max_defect < 1e-7),
            message=str(result.message),
            iterations=int(result.nit),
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
