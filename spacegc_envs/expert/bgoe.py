"""Backward generation of optimal examples (BGOE; Izzo and Origer 2023) for behavioural cloning.

Every extremal that ends at the target with the transversality conditions satisfied is optimal
for the problem that starts wherever it starts (and lasts as long as it lasts). So: take the
nominal final state and costates, perturb the costates (keeping the transversality conditions:
l_m(tf) = 0 for the mass cases; H(tf) = 0 for the time-optimal case, by solving for |l_v(tf)|,
see :meth:`Problem.transversality_velocity_costate_norm`), integrate the state-costate system
backwards for a time of flight T, and keep the trajectory if its start lies in the box the
environments' initial-condition errors cover (the paper's Table "Stochastic Errors"). A dataset is
made of bundles, each one perturbation size and one time of flight (T = factor x nominal tf).
A bundle with ``hold_hamiltonian`` also moves each perturbed l_v(tf) until H(tf) is the
nominal's, so that all its extremals share one price of time (:class:`Bundle`).
Every trajectory ends at the nominal final state: for Earth-Mars, Mars' state at the nominal
arrival epoch (as in the paper: the dataset's target does not move), so T != tf shifts the
departure epoch by tf - T.

Integration: heyoka's ``taylor_adaptive_batch`` (SIMD lanes), one ``propagate_grid`` per batch on
the 100 sample times (backwards from tf to tf - T); the control at the samples comes from the
compiled control law (:meth:`Problem.evaluate`). The sample times are evenly spaced, or with
``jitter=True`` each trajectory's interior samples are drawn uniformly within their own slot
(the k-th in [k - 1/2, k + 1/2) spacings from the start; the first and last stay at the start and at
tf): with an even grid every trajectory of a bundle is sampled at the same times, so a control
switch that happens between two of them at about the same time on every trajectory is never
sampled there (measured on Psyche: the braking burn's switch at 0.871 tf fell between samples at
0.869 and 0.879, and a cloned network switched at 0.876 tf).

On-disk format (a directory; readable without running code: JSON and ``numpy.load(...,
allow_pickle=False)``):

* ``manifest.json``: ``format`` ("spacegc-envs/bgoe"), ``version`` 1, ``scenario``, ``units``
  (length_m, time_s, mass_kg), ``state_names``, ``samples`` (points per trajectory),
  ``bundles`` (perturbation, tf_factor, count, attempted, qualified: how many of the
  attempted started in the box (and stayed above ground), accepted: those kept), ``chunks`` (file names and
  row counts), ``box`` (the initial-condition box, non-dimensional), ``epsilon``.
* ``chunk_00000.npz`` ...: per trajectory i and sample j (time increasing from the start):
  ``state`` (N, S, n) float32 (x, y, z, vx, vy, vz[, m], non-dimensional), ``throttle`` (N, S)
  float32, ``switching`` (N, S) float32 (the switching function S of the mass cases, whose sign
  the optimal throttle follows: full thrust where S < 0; absent from datasets written before
  it was added), ``direction`` (N, S, 3) float32 (unit thrust direction), ``time_to_go`` (N, S) float32
  (non-dimensional), ``bundle`` (N,) int16, and in float64 for exact reproduction:
  ``initial_state`` (N, n), ``final_costates`` (N, n), ``final_state`` (N, n) (the nominal
  final state, or a box-filling bundle's with its own final mass), ``time_of_flight`` (N,),
  ``hamiltonian`` (N,) (its mean along the trajectory) and ``hamiltonian_spread`` (N,) (max - min).
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import heyoka as hy
import numpy as np

from spacegc_envs.dynamics import STATE_NAMES
from spacegc_envs.expert.continuation import continue_in
from spacegc_envs.expert.pontryagin import Problem
from spacegc_envs.expert.shooting import Shooter
from spacegc_envs.expert.solutions import Solution, from_shooting, load_solution
from spacegc_envs.scenarios import SurfaceEvent

FORMAT = "spacegc-envs/bgoe"
VERSION = 1
SAMPLES = 100
# Measured on this 2-core machine (benchmarks/bgoe_speed.py, CPU time, 15 Dec): 8 lanes beat
# heyoka's recommended SIMD size (4) and 16 or 32 lanes. Most steps of the mass cases are spent
# resolving the eps = 1e-7 switches (~50 each, logarithmic in eps); tol 1e-9 instead of 1e-12
# takes 25 % fewer steps (Earth-Mars 170 instead of 228) at a lower Taylor order, and fast math
# gains ~20 % more: together 1.6-2.3x on the mass cases. Accuracy kept (vs tol 1e-12): states
# within 7e-9 (non-dimensional; 67P 5e-7 = 0.5 mm), at or below the float32 samples' resolution;
# H constant along every trajectory to < 4e-10 (Earth-Mars 3.4e-10, the others < 6e-11).
DEFAULT_BATCH = 8
DEFAULT_TOLERANCE = 1e-9
DEFAULT_FAST_MATH = True

# The initial-condition errors of the environments (paper, Table "Stochastic Errors"), SI:
# uniform +-dr, +-dv per component about the nominal start.
IC_BOX_SI = {
    "gtoc11": (500_000e3, 250.0),
    "earth_mars": (100_000e3, 50.0),
    "psyche": (165.0, 8.5),
    "67p": (4.5e3, 0.5),
}


@dataclass(frozen=True)
class Bundle:
    """One bundle: relative costate perturbation size, T / nominal tf and the trajectory count.

    ``initial_mass_fraction`` (mass cases): the bundle is generated about the optimum from the
    nominal start with this initial mass (a fraction of the nominal m0; see
    :func:`nominal_at_initial_mass`) instead of the nominal optimum. Bundles about one nominal
    start within about 1 % of m0, whereas the initial-condition errors reach 10 % (Psyche) and 5 %
    (67P): a network trained on them meets masses it has never seen.
    """

    perturbation: float
    tf_factor: float
    count: int
    initial_mass_fraction: float = 1.0
    # None: random final-costate perturbations of relative size ``perturbation``. A number f
    # (``perturbation`` unused): starts aimed uniformly at f x the initial-condition box
    # (position, velocity, mass), the final costates and the final mass or duration solved for
    # them (:meth:`Generator.box_filling_parameters`).
    start_box_fraction: float | None = None
    # Mass cases: each perturbed final costate is corrected along d H / d l_v so that H(tf) is
    # the nominal's (:meth:`Generator.with_nominal_hamiltonian`). Every trajectory of such a
    # bundle is then an extremal of one autonomous problem (the mass objective plus H_nom per
    # unit time), whose optimal feedback is a function of the state alone, as a G&CNET is; with
    # H free, nearby starts are extremals of problems with other time prices, and their labels
    # disagree where a switch is decided (measured on 67P, whose nominal is fixed-time:
    # docs/benchmarks.md, session 13).
    hold_hamiltonian: bool = False

    def __post_init__(self) -> None:
        if self.hold_hamiltonian and self.start_box_fraction is not None:
            raise ValueError("hold_hamiltonian applies to perturbed bundles, not box-filling ones")
        if self.start_box_fraction is not None and not (
            math.isfinite(self.start_box_fraction) and self.start_box_fraction > 0
        ):
            raise ValueError(
                f"start_box_fraction must be None or > 0, got {self.start_box_fraction!r}"
            )
        if not (
            math.isfinite(self.initial_mass_fraction) and 0.5 <= self.initial_mass_fraction <= 2
        ):
            raise ValueError(
                f"initial_mass_fraction must be in [0.5, 2], got {self.initial_mass_fraction!r}"
            )
        if not (math.isfinite(self.perturbation) and self.perturbation >= 0):
            raise ValueError(f"perturbation must be >= 0, got {self.perturbation!r}")
        if not (math.isfinite(self.tf_factor) and self.tf_factor > 0):
            raise ValueError(f"tf_factor must be > 0, got {self.tf_factor!r}")
        if not (isinstance(self.count, int) and self.count >= 1):
            raise ValueError(f"count must be a positive int, got {self.count!r}")


def bundle_kind(report: dict) -> str:
    """How a bundle (a manifest's report or ``asdict(Bundle)``) draws its trajectories: its
    costate perturbation, or its box-filling fraction."""
    fill = report.get("start_box_fraction")
    return f"perturbation {report['perturbation']:g}" if fill is None else f"box-filling x {fill:g}"


def _bundles(sizes, factors, count) -> tuple[Bundle, ...]:
    return tuple(Bundle(p, f, count) for p, f in zip(sizes, factors, strict=True))


# The paper's bundle counts (A: 4 x 100,000; B and Psyche: 7 x 50,000; 67P: 6 x 40,000); the
# perturbation sizes and tf factors are ours (the paper does not list them), chosen so that the
# starts fill the initial-condition box at a useful acceptance rate (README, measured).
DEFAULT_BUNDLES = {
    # Extremely sensitive (4.6 yr, a 500,000 km box): relative perturbations of 1e-6 .. 8e-6
    # put 89 % .. 11 % of the starts in the box (measured, 200 samples each).
    "gtoc11": _bundles((1e-6, 2e-6, 4e-6, 8e-6), (1.0, 0.99999, 1.0, 1.00001), 100_000),
    "earth_mars": _bundles(
        (5e-6, 1e-5, 2e-5, 4e-5, 1e-5, 1e-5, 2e-5),
        (1.0, 1.0, 1.0, 1.0, 0.9999, 1.0001, 1.0),
        50_000,
    ),
    "psyche": _bundles(
        (2e-5, 5e-5, 1e-4, 2e-4, 5e-5, 5e-5, 1e-4),
        (1.0, 1.0, 1.0, 1.0, 0.999, 1.001, 1.0),
        50_000,
    ),
    "67p": _bundles(
        (2.5e-4, 5e-4, 1e-3, 2e-3, 1e-3, 1e-3),
        (1.0, 1.0, 1.0, 1.0, 0.99, 1.01),
        40_000,
    ),
}


def nominal_at_initial_mass(
    solution: Solution, mass_fraction: float, step: float = 0.01
) -> Solution:
    """The extremal from the nominal start with initial mass ``mass_fraction`` x m0, at the same
    time of flight and smoothing, by continuation in the initial mass from ``solution`` (each
    shooting solve starts from the last; the step halves where one fails)."""
    problem = solution.problem
    if problem.n != 7:
        raise ValueError(f"{problem.scenario.name} has no mass equation: no initial mass to vary")
    if not (math.isfinite(mass_fraction) and 0.5 <= mass_fraction <= 2):
        raise ValueError(f"mass_fraction must be in [0.5, 2], got {mass_fraction!r}")
    start = solution.initial_state.copy()

    def solve(trial_mass, costates):
        start[6] = trial_mass
        shooter = Shooter(problem, initial_state=start)
        return shooter.solve(
            costates / shooter.scale, solution.epsilon, solution.time_of_flight, tol=1e-9
        )

    mass, result = continue_in(
        solve,
        solution.initial_costates.copy(),
        float(start[6]),
        mass_fraction * float(problem.x0[6]),
        step,
        min_step=1e-5,
        close_enough=1e-15,
        what="initial mass",
    )
    if result is None:
        return solution
    start[6] = mass
    return from_shooting(
        problem,
        result,
        label=f"{solution.label} m0 x {mass_fraction:g}".strip(),
        method=solution.method + f", then continuation in m0 to {mass_fraction:g} m0",
        initial_state=start,
    )


# The initial-mass error of the environments (same table), a fraction of m0 (no mass: None).
IC_MASS_FRACTION = {"gtoc11": None, "earth_mars": 0.0, "psyche": 0.10, "67p": 0.05}
# The box-filling bundles' continuation: stages from the nominal start to the aimed ones, and
# Broyden iterations per stage (each one backward integration of all starts).
BOX_FILLING_STAGES = 20
BOX_FILLING_ITERATIONS = 2


def ic_box(problem: Problem) -> tuple[float, float]:
    """(dr, dv) of the initial-condition box, non-dimensional."""
    dr, dv = IC_BOX_SI[problem.scenario.name]
    units = problem.scenario.units
    return dr / units.length_m, dv / units.velocity_m_s


class Generator:
    """Backward generation from one nominal solution, on a compiled batch integrator."""

    def __init__(
        self,
        solution: Solution | str,
        batch_size: int | None = None,
        tolerance: float | None = DEFAULT_TOLERANCE,
        samples: int = SAMPLES,
        fast_math: bool = DEFAULT_FAST_MATH,
        jitter: bool = False,
        box_scale: float = 1.0,
    ) -> None:
        self.solution = load_solution(solution) if isinstance(solution, str) else solution
        self.problem = self.solution.problem
        self.n = self.problem.n
        if samples < 2:
            raise ValueError(f"samples must be >= 2, got {samples!r}")
        self.samples = samples
        self.jitter = bool(jitter)
        self.batch_size = batch_size or DEFAULT_BATCH
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        self.ta = self.problem.batch_integrator(
            self.batch_size, tolerance=tolerance, fast_math=fast_math
        )
        # box_scale > 1 keeps starts in a larger box than the environments' initial-condition
        # errors (still optimal examples): wide perturbations fill the tube about the nominal
        # late in the transfer, where a box-limited bundle is metres wide.
        if not (math.isfinite(box_scale) and box_scale > 0):
            raise ValueError(f"box_scale must be > 0, got {box_scale!r}")
        self.box_scale = float(box_scale)
        self.box = tuple(self.box_scale * b for b in ic_box(self.problem))
        # Landings: drop trajectories that dip below the surface before the end (the problem
        # has no altitude constraint, see expert/surface.py). None: no model installed.
        self.altitude = None
        if isinstance(self.problem.scenario.event, SurfaceEvent):
            from spacegc_envs.expert.surface import altitude_function

            try:
                self.altitude = altitude_function(self.problem.scenario.name)[0]
            except FileNotFoundError:
                self.altitude = None

    def about(self, solution: Solution) -> Generator:
        """This generator (its compiled integrator shared) about another extremal of the same
        problem, e.g. :func:`nominal_at_initial_mass`."""
        if solution.scenario != self.solution.scenario:
            raise ValueError(
                f"a {self.solution.scenario} generator cannot generate about a "
                f"{solution.scenario} solution"
            )
        if solution.thrust_fraction != self.solution.thrust_fraction:
            raise ValueError(
                f"a generator at {self.solution.thrust_fraction:g} T_max cannot generate about "
                f"an extremal planned at {solution.thrust_fraction:g} T_max"
            )
        other = copy.copy(self)
        other.solution = solution
        return other

    # -- perturbing the final costates ---------------------------------------------------------
    def perturbed_final_costates(
        self, perturbation: float, count: int, rng: np.random.Generator
    ) -> np.ndarray:
        """(count, n) final costates near the nominal, transversality kept."""
        n = self.n
        nominal = self.solution.final_costates
        lam = np.tile(nominal, (count, 1))
        # Relative to each block's size, so that both blocks move by comparable fractions.
        for block in (slice(0, 3), slice(3, 6)):
            size = np.linalg.norm(nominal[block])
            lam[:, block] += perturbation * size * rng.normal(size=(count, 3))
        if n == 7:
            lam[:, 6] = 0.0  # free final mass
        if self.problem.time_optimal:
            final = np.tile(self.solution.final_state, (count, 1))
            norm = self.problem.transversality_velocity_costate_norm(lam[:, :3], lam[:, 3:6], final)
            lam[:, 3:6] *= (norm / np.linalg.norm(lam[:, 3:6], axis=1))[:, None]
        return lam

    def with_nominal_hamiltonian(self, final_costates: np.ndarray, iterations: int = 4):
        """``final_costates`` (count, n) with l_v(tf) moved along d H / d l_v (the acceleration,
        by the envelope theorem) until H(tf) is the nominal's (``Solution.hamiltonian``), by
        Newton's method; rows whose correction does not settle to 1e-9 of H's own scale
        (|H_nom| + |l_v| |a|) are NaN (the bundle drops them)."""
        if self.problem.time_optimal:
            raise ValueError("the time-optimal cases hold H(tf) = 0 by transversality already")
        n = self.n
        lam = np.array(final_costates, dtype=float)
        final = np.tile(self.solution.final_state, (len(lam), 1))
        target = self.solution.hamiltonian
        for _ in range(iterations):
            ev = self.problem.evaluate(np.hstack([final, lam]), self.solution.epsilon)
            gradient = ev["rhs"][:, 3:6]
            step = (target - ev["hamiltonian"]) / np.einsum("ij,ij->i", gradient, gradient)
            lam[:, 3:6] += step[:, None] * gradient
        ev = self.problem.evaluate(np.hstack([final, lam]), self.solution.epsilon)
        scale = abs(target) + np.linalg.norm(lam[:, 3:6], axis=1) * np.linalg.norm(
            ev["rhs"][:, 3:6], axis=1
        )
        lam[~(np.abs(ev["hamiltonian"] - target) <= 1e-9 * scale)] = np.nan
        if n == 7:
            lam[:, 6] = np.where(np.isnan(lam[:, 0]), np.nan, 0.0)
        return lam

    # -- one batch of backward integrations ----------------------------------------------------
    def sample_times(self, count: int, duration: float, rng: np.random.Generator | None):
        """(count, samples) increasing sample times from tf - duration to tf (module doc)."""
        tf, S = self.solution.time_of_flight, self.samples
        slots = np.tile(np.arange(S, dtype=float), (count, 1))
        if self.jitter:
            if rng is None:
                raise ValueError("jittered sample times need a random generator")
            slots[:, 1:-1] += rng.uniform(-0.5, 0.5, size=(count, S - 2))
        times = tf - duration + duration * slots / (S - 1)
        times[:, -1] = tf
        return times

    def integrate(
        self,
        final_costates: np.ndarray,
        duration: float,
        times: np.ndarray | None = None,
        final_states: np.ndarray | None = None,
    ):
        """Backward integration of len(final_costates) extremals over ``duration``, sampled at
        ``times`` ((count, samples) increasing, ending at tf; default: the even grid), from the
        nominal final state or from ``final_states`` ((count, n): a box-filling bundle's final
        masses).

        Returns (z (count, samples, 2n) in increasing time, ok (count,) bool).
        """
        B, n = self.batch_size, self.n
        count = len(final_costates)
        tf = self.solution.time_of_flight
        if times is None:
            grid_1d = tf - duration + np.linspace(0.0, duration, self.samples)
            grid_1d[-1] = tf
            times = np.tile(grid_1d, (count, 1))
        out = np.empty((count, self.samples, 2 * n))
        ok = np.zeros(count, dtype=bool)
        # All initial states at once (padding lanes repeat the first real one of their batch).
        padded = -(-count // B) * B
        lam = np.empty((padded, n))
        lam[:count] = final_costates
        lam[count:] = final_costates[(count - 1) // B * B]
        initial = np.empty((padded // B, 2 * n, B))
        if final_states is None:
            initial[:, :n, :] = self.solution.final_state[None, :, None]
        else:
            finals = np.empty((padded, n))
            finals[:count] = final_states
            finals[count:] = final_states[(count - 1) // B * B]
            initial[:, :n, :] = finals.reshape(padded // B, B, n).transpose(0, 2, 1)
        initial[:, n:, :] = lam.reshape(padded // B, B, n).transpose(0, 2, 1)
        timeout = hy.taylor_outcome.time_limit
        start_times = np.full(B, tf)
        # Per-lane grids, backwards (samples, B); padding lanes repeat the batch's first grid.
        padded_times = np.empty((padded, self.samples))
        padded_times[:count] = times
        padded_times[count:] = times[(count - 1) // B * B]
        grids = padded_times[:, ::-1].reshape(padded // B, B, self.samples).transpose(0, 2, 1)
        epsilon = None if self.problem.time_optimal else self.solution.epsilon
        for k, start in enumerate(range(0, count, B)):
            lanes = min(B, count - start)
            self.ta.set_time(start_times)
            self.ta.state[:] = initial[k]
            if epsilon is not None:
                self.ta.pars[0, :] = epsilon
            values = self.ta.propagate_grid(np.ascontiguousarray(grids[k]))[
                -1
            ]  # (samples, 2n, B), backwards
            ok[start : start + lanes] = [res[0] == timeout for res in self.ta.propagate_res[:lanes]]
            out[start : start + lanes] = np.moveaxis(values[::-1, :, :lanes], 2, 0)
        ok &= np.all(np.isfinite(out), axis=(1, 2))
        return out, ok

    def box_filling_parameters(
        self, fraction: float, count: int, duration: float, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(final_costates (count, n), final_states (count, n), durations (count,)) of extremals
        whose starts are aimed at ``count`` points drawn uniformly in ``fraction`` x the
        initial-condition box (position, velocity and, where the preset draws one, mass).

        Random costate perturbations put the starts on a thin sheet of the box: the backward map
        from final costates to starts stretches a few directions by orders of magnitude more
        than the others (measured: Earth-Mars' starts in the box have singular values 0.58,
        0.34, 0.04, 0.02, 0.01, 0.005 box half-widths against 0.58 each for a uniform fill; a
        uniform draw lies 0.96 half-widths from the nearest start, 0.31 for as many uniform
        points). Here the unknowns are the final position and velocity costates and, for the
        mass cases, the final mass (l_m(tf) = 0 stays), for the time-optimal case the duration
        (H(tf) = 0 fixes |l_v(tf)|, so one of the seven unknowns is idle and the steps are least
        squares). From the nominal start (one central-difference Jacobian there) each start is
        continued towards its aim in stages, with Broyden updates of its own Jacobian (no
        further integrations): the landings' map bends too much over the box for one Jacobian.
        Starts need not be hit exactly (every extremal is optimal from where it starts); the
        iteration only spreads them over the box."""
        n, problem = self.n, self.problem
        nominal_lam = self.solution.final_costates.copy()
        nominal_final = self.solution.final_state.copy()
        tf = self.solution.time_of_flight
        unknowns = 7
        scales = np.empty(unknowns)
        scales[:3] = np.linalg.norm(nominal_lam[:3])
        scales[3:6] = np.linalg.norm(nominal_lam[3:6])
        scales[6] = duration if problem.time_optimal else nominal_final[6]

        def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            lam = np.tile(nominal_lam, (len(p), 1))
            final = np.tile(nominal_final, (len(p), 1))
            durations = np.full(len(p), duration)
            lam[:, :6] += p[:, :6] * scales[:6]
            if problem.time_optimal:
                norm = problem.transversality_velocity_costate_norm(lam[:, :3], lam[:, 3:6], final)
                lam[:, 3:6] *= (norm / np.linalg.norm(lam[:, 3:6], axis=1))[:, None]
                durations += p[:, 6] * scales[6]
            else:
                lam[:, 6] = 0.0  # free final mass
                final[:, 6] += p[:, 6] * scales[6]
            return lam, final, durations

        def starts(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            lam, final, durations = unpack(p)
            grid = np.linspace(0.0, 1.0, self.samples)
            times = tf - durations[:, None] * (1.0 - grid[None, :])
            times[:, -1] = tf
            finite = np.all(np.isfinite(lam), axis=1) & (durations > 0)
            x = np.full((len(p), n), np.nan)
            ok = np.zeros(len(p), dtype=bool)
            if finite.any():
                z, ok[finite] = self.integrate(lam[finite], duration, times[finite], final[finite])
                x[finite] = z[:, 0, :n]
            return x, ok & np.all(np.isfinite(x), axis=1)

        h = 1e-7
        probes = np.vstack([h * np.eye(unknowns), -h * np.eye(unknowns)])
        x_probe, ok = starts(probes)
        if not ok.all():
            raise RuntimeError("the backward map's finite differences failed to integrate")
        jacobian = (x_probe[:unknowns] - x_probe[unknowns:]).T / (2 * h)
        x_nominal, _ = starts(np.zeros((1, unknowns)))
        dr, dv = self.box
        half = [dr] * 3 + [dv] * 3
        if n == 7:
            mass_error = IC_MASS_FRACTION[problem.scenario.name] or 0.0
            half.append(mass_error * problem.x0[6] * self.box_scale)
        aims = problem.x0 + fraction * np.array(half) * rng.uniform(-1.0, 1.0, size=(count, n))
        jacobians = np.tile(jacobian, (count, 1, 1))
        p = np.zeros((count, unknowns))
        x = np.tile(x_nominal, (count, 1))
        for k in range(1, BOX_FILLING_STAGES + 1):
            aim = x_nominal + (aims - x_nominal) * (k / BOX_FILLING_STAGES)
            for _ in range(BOX_FILLING_ITERATIONS):
                step = np.einsum("ijk,ik->ij", np.linalg.pinv(jacobians), aim - x)
                x_new, moved = starts(p + step)
                # Broyden's rank-one update where the step integrated; elsewhere the trajectory
                # stays where it was.
                denominator = np.einsum("ij,ij->i", step, step)
                update = moved & (denominator > 0)
                correction = x_new - x - np.einsum("ijk,ik->ij", jacobians, step)
                jacobians[update] += (
                    correction[update, :, None]
                    * step[update, None, :]
                    / denominator[update, None, None]
                )
                p[moved] += step[moved]
                x[moved] = x_new[moved]
        return unpack(p)

    def in_box(self, z: np.ndarray) -> np.ndarray:
        """Whether each trajectory's start lies in the initial-condition box."""
        x0 = self.problem.x0
        dr, dv = self.box
        start = z[:, 0, :6]
        inside_r = np.all(np.abs(start[:, :3] - x0[:3]) <= dr, axis=1)
        inside_v = np.all(np.abs(start[:, 3:6] - x0[3:6]) <= dv, axis=1)
        return inside_r & inside_v & np.all(np.isfinite(start), axis=1)

    def above_surface(self, z: np.ndarray) -> np.ndarray:
        """Whether each trajectory stays above the surface (all samples but the last)."""
        if self.altitude is None or len(z) == 0:
            return np.ones(len(z), dtype=bool)
        points = z[:, :-1, :3].reshape(-1, 3) * self.problem.scenario.units.length_m
        h = np.asarray(self.altitude(points), dtype=float).reshape(len(z), -1)
        return np.all(h > -1.0, axis=1)

    def bundle(
        self,
        bundle: Bundle,
        rng: np.random.Generator,
        batch: int = 256,
        max_attempts: int | None = None,
        progress=None,
    ) -> Iterator[tuple[dict[str, np.ndarray], dict[str, int]]]:
        """Yield (arrays, tally) for accepted trajectories, ``batch`` candidates at a time.

        ``tally``: ``attempted`` candidates so far and how many of them ``qualified`` (start in
        the box, above ground), before the last batch is cut to the bundle's count.
        """
        duration = bundle.tf_factor * self.solution.time_of_flight
        accepted = 0
        attempted = 0
        qualified = 0
        limit = max_attempts if max_attempts is not None else 200 * bundle.count
        while accepted < bundle.count and attempted < limit:
            finals, durations = None, None
            if bundle.start_box_fraction is None:
                lam = self.perturbed_final_costates(bundle.perturbation, batch, rng)
                if bundle.hold_hamiltonian:
                    lam = self.with_nominal_hamiltonian(lam)
            else:
                lam, finals, durations = self.box_filling_parameters(
                    bundle.start_box_fraction, batch, duration, rng
                )
            valid = np.all(np.isfinite(lam), axis=1)
            if finals is not None:
                valid &= np.all(np.isfinite(finals), axis=1) & (durations > 0)
                finals, durations = finals[valid], durations[valid]
            times = self.sample_times(
                int(np.count_nonzero(valid)),
                duration if durations is None else durations[:, None],
                rng,
            )
            z, ok = self.integrate(lam[valid], duration, times, finals)
            attempted += batch
            keep = ok & self.in_box(z)
            keep[keep] = self.above_surface(z[keep])
            qualified += int(np.count_nonzero(keep))
            z, lam_kept, times = z[keep], lam[valid][keep], times[keep]
            room = bundle.count - accepted
            z, lam_kept, times = z[:room], lam_kept[:room], times[:room]
            finals_kept = None if finals is None else finals[keep][:room]
            durations_kept = duration if durations is None else durations[keep][:room]
            accepted += len(z)
            if progress is not None:
                progress.update(len(z))
            if len(z):
                tally = {"attempted": attempted, "qualified": qualified}
                yield self.arrays(z, lam_kept, durations_kept, times, finals_kept), tally

    def arrays(
        self,
        z: np.ndarray,
        final_costates: np.ndarray,
        duration: float,
        times: np.ndarray | None = None,
        final_states: np.ndarray | None = None,
    ) -> dict:
        """The stored arrays of trajectories z (N, samples, 2n) sampled at ``times``
        ((N, samples) absolute; default the even grid), ending at ``final_states`` (default:
        the nominal final state)."""
        n = self.n
        ev = self.problem.evaluate(z, self.solution.epsilon, with_rhs=False)
        tf = self.solution.time_of_flight
        if times is None:
            time_to_go = np.tile(duration - np.linspace(0.0, duration, self.samples), (len(z), 1))
        else:
            time_to_go = tf - times
        h = ev["hamiltonian"]
        return {
            "state": z[:, :, :n].astype(np.float32),
            "throttle": ev["throttle"].astype(np.float32),
            "switching": ev["switching"].astype(np.float32),
            "direction": ev["direction"].astype(np.float32),
            "time_to_go": time_to_go.astype(np.float32),
            "initial_state": z[:, 0, :n].copy(),
            "final_costates": final_costates.copy(),
            "final_state": np.tile(self.solution.final_state, (len(z), 1))
            if final_states is None
            else np.array(final_states, dtype=float),
            "time_of_flight": np.broadcast_to(np.asarray(duration, dtype=float), (len(z),)).copy(),
            "hamiltonian": h.mean(axis=1),
            "hamiltonian_spread": h.max(axis=1) - h.min(axis=1),
        }


def generate(
    solution: Solution | str,
    out_dir: str | Path,
    bundles: tuple[Bundle, ...] | None = None,
    seed: int = 0,
    chunk_size: int = 50_000,
    batch_size: int | None = None,
    progress: bool = True,
    max_attempts_factor: int = 200,
    samples: int = SAMPLES,
    jitter: bool = False,
    box_scale: float = 1.0,
) -> dict:
    """Write a BGOE dataset to ``out_dir`` (chunks + manifest); returns the manifest.

    ``samples`` per trajectory; ``jitter``: random interior sample times (module doc);
    ``box_scale``: accept starts in the initial-condition box scaled by this factor."""
    generator = Generator(
        solution, batch_size=batch_size, samples=samples, jitter=jitter, box_scale=box_scale
    )
    problem = generator.problem
    name = problem.scenario.name
    bundles = DEFAULT_BUNDLES[name] if bundles is None else tuple(bundles)
    if not bundles:
        raise ValueError("bundles must not be empty")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    chunks: list[dict] = []
    pending: list[dict] = []
    pending_rows = 0

    def flush() -> None:
        nonlocal pending, pending_rows
        if not pending:
            return
        merged = {k: np.concatenate([p[k] for p in pending]) for k in pending[0]}
        filename = f"chunk_{len(chunks):05d}.npz"
        np.savez(out / filename, **merged)
        chunks.append({"file": filename, "rows": len(merged["state"])})
        pending, pending_rows = [], 0

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(b.count for b in bundles), desc=f"BGOE {name}", unit="traj")
    bundle_reports = []
    about_mass: dict[float, Generator] = {1.0: generator}
    for index, bundle in enumerate(bundles):
        tally = {"attempted": 0, "qualified": 0}
        accepted = 0
        fraction = bundle.initial_mass_fraction
        if fraction not in about_mass:
            about_mass[fraction] = generator.about(
                nominal_at_initial_mass(generator.solution, fraction)
            )
        for arrays, latest in about_mass[fraction].bundle(
            bundle, rng, max_attempts=max_attempts_factor * bundle.count, progress=bar
        ):
            tally = latest
            arrays["bundle"] = np.full(len(arrays["state"]), index, dtype=np.int16)
            # Split at chunk boundaries so that every chunk has chunk_size rows but the last.
            while arrays is not None:
                room = chunk_size - pending_rows
                head = {k: v[:room] for k, v in arrays.items()}
                rest = {k: v[room:] for k, v in arrays.items()}
                pending.append(head)
                pending_rows += len(head["state"])
                accepted += len(head["state"])
                if pending_rows >= chunk_size:
                    flush()
                arrays = rest if len(rest["state"]) else None
        bundle_reports.append({**asdict(bundle), **tally, "accepted": accepted})
    flush()
    if bar is not None:
        bar.close()
    units = problem.scenario.units
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "scenario": name,
        "units": {"length_m": units.length_m, "time_s": units.time_s, "mass_kg": units.mass_kg},
        "state_names": list(STATE_NAMES[: problem.n]),
        "samples": generator.samples,
        "sample_times": "jittered" if generator.jitter else "even",
        "epsilon": generator.solution.epsilon,
        "box": {"dr": generator.box[0], "dv": generator.box[1]},
        "box_scale": generator.box_scale,
        "nominal_time_of_flight": generator.solution.time_of_flight,
        "nominal": generator.solution.label,
        "thrust_fraction": generator.solution.thrust_fraction,
        "seed": seed,
        "bundles": bundle_reports,
        "chunks": chunks,
        "arrays": {
            "state": "float32 (N, samples, n)",
            "throttle": "float32 (N, samples)",
            "switching": "float32 (N, samples)",
            "direction": "float32 (N, samples, 3)",
            "time_to_go": "float32 (N, samples)",
            "bundle": "int16 (N,)",
            "initial_state": "float64 (N, n)",
            "final_costates": "float64 (N, n)",
            "final_state": "float64 (N, n)",
            "time_of_flight": "float64 (N,)",
            "hamiltonian": "float64 (N,)",
            "hamiltonian_spread": "float64 (N,)",
        },
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def read_manifest(directory: str | Path) -> dict:
    path = Path(directory) / "manifest.json"
    manifest = json.loads(path.read_text())
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        raise ValueError(
            f"{path}: format {manifest.get('format')!r} v{manifest.get('version')!r}, "
            f"expected {FORMAT!r} v{VERSION}"
        )
    return manifest


def load_arrays(directory: str | Path) -> dict[str, np.ndarray]:
    """All chunks of a dataset, concatenated (numpy, no pickle)."""
    manifest = read_manifest(directory)
    parts = []
    for chunk in manifest["chunks"]:
        with np.load(Path(directory) / chunk["file"], allow_pickle=False) as data:
            parts.append({k: data[k] for k in data.files})
    if not parts:
        raise ValueError(f"{directory}: the dataset has no chunks")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def torch_dataset(
    directory: str | Path, with_mass: bool | None = None, with_switching: bool = False
):
    """A ``torch.utils.data.Dataset`` of (observation, target) samples (torch imported here).

    Observation: the state (n,) at a sample point; target: (throttle, direction) (4,) for the
    mass cases, the direction (3,) for the time-optimal case; ``with_switching`` appends the
    switching function S (mass cases: (throttle, direction, S), 5 columns). Every sample point
    of every trajectory is one item, as behavioural cloning uses them.
    """
    import torch

    arrays = load_arrays(directory)
    manifest = read_manifest(directory)
    n = len(manifest["state_names"])
    with_mass = (n == 7) if with_mass is None else with_mass
    states = torch.from_numpy(arrays["state"].reshape(-1, n))
    direction = torch.from_numpy(arrays["direction"].reshape(-1, 3))
    if with_mass:
        throttle = torch.from_numpy(arrays["throttle"].reshape(-1, 1))
        targets = torch.cat([throttle, direction], dim=1)
        if with_switching:
            if "switching" not in arrays:
                raise ValueError(
                    f"{directory}: the dataset has no 'switching' array (written before it was "
                    "stored); generate it again"
                )
            switching = torch.from_numpy(arrays["switching"].reshape(-1, 1))
            targets = torch.cat([targets, switching], dim=1)
    else:
        targets = direction
    time_to_go = torch.from_numpy(arrays["time_to_go"].reshape(-1))

    class BGOEDataset(torch.utils.data.Dataset):
        """State -> optimal control pairs of a BGOE dataset (``.time_to_go`` alongside)."""

        def __init__(self) -> None:
            self.states, self.targets, self.time_to_go = states, targets, time_to_go

        def __len__(self) -> int:
            return int(self.states.shape[0])

        def __getitem__(self, index):
            return self.states[index], self.targets[index]

    return BGOEDataset()
