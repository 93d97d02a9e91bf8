"""Stored nominal solutions: a small JSON file per extremal, readable without running code.

Format (``format = "spacegc-envs/expert-solution"``, ``version = 1``), all numbers non-dimensional
in the listed ``units`` (mu = 1; mass unit = m0) unless the key names an SI unit:

* ``scenario``, ``label``, ``objective`` ("time" | "mass"), ``frame``, ``units`` (``length_m``,
  ``time_s``, ``mass_kg``), ``constants`` (``omega``, ``thrust_acceleration``, ``mass_flow``);
* ``epsilon`` (log-barrier smoothing at which it was solved; 0 for the time-optimal case) and
  ``smoothing`` (the law, in words);
* ``time_of_flight`` and ``time_of_flight_s``; ``initial_state`` (x, y, z, vx, vy, vz[, m]),
  ``initial_costates`` (same order, cost multiplier 1), ``final_state``, ``final_costates``;
* ``final_mass_fraction``, ``hamiltonian`` (constant along the extremal), ``residual``
  (max-norm of the boundary conditions), ``homotopy`` ([[eps, m_f/m0], ...]),
  ``method`` (how it was found), ``notes`` and, optionally, ``surface_check``,
  ``target_offset`` (an aim point, :mod:`~spacegc_envs.expert.aim_point`) and
  ``thrust_fraction`` (a thrust margin, :mod:`~spacegc_envs.expert.thrust_margin`);
* ``trajectory``: ``t`` (101 times) and ``z`` (101 x 2n states and costates), for plots only.

Everything else (the control, the dense trajectory) follows from ``initial_costates`` by
:func:`propagate_solution`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spacegc_envs.expert.pontryagin import Problem
from spacegc_envs.scenarios import Scenario, get_scenario

FORMAT = "spacegc-envs/expert-solution"
VERSION = 1
SOLUTIONS_DIR = Path(__file__).resolve().parent / "solutions"
# The nominal file of each scenario (others, e.g. the paper's local optimum, sit beside them).
NOMINAL = {
    "gtoc11": "gtoc11.json",
    "earth_mars": "earth_mars.json",
    "psyche": "psyche.json",
    "67p": "67p.json",
}
SMOOTHING = (
    "log barrier: L = c_m (alpha - eps log(alpha (1 - alpha))), "
    "alpha* = 2 eps / (S + 2 eps + sqrt(S^2 + 4 eps^2))"
)


class SolutionFileError(ValueError):
    """A solution file that is not in the documented format."""


@dataclass
class Solution:
    """One stored extremal (non-dimensional)."""

    scenario: str
    label: str
    epsilon: float
    time_of_flight: float
    initial_state: np.ndarray
    initial_costates: np.ndarray
    final_state: np.ndarray
    final_costates: np.ndarray
    hamiltonian: float
    residual: float
    homotopy: list = field(default_factory=list)
    method: str = ""
    notes: str = ""
    surface_check: dict | None = None
    trajectory_t: np.ndarray | None = None
    trajectory_z: np.ndarray | None = None
    # A fixed-time extremal that ends off the target: its final position and velocity are the
    # target's state at tf plus this (6,) offset (spacegc_envs.expert.aim_point); None: on it.
    target_offset: np.ndarray | None = None
    # The fraction of the scenario's maximum thrust the extremal is optimal for: below 1, it is
    # planned with a thrust margin (spacegc_envs.expert.thrust_margin); 1: the scenario's engine.
    thrust_fraction: float = 1.0

    @property
    def problem(self) -> Problem:
        scenario = get_scenario(self.scenario)
        if self.thrust_fraction != 1.0:
            scenario = dataclasses.replace(
                scenario, thrust_newton=scenario.thrust_newton * self.thrust_fraction
            )
        return Problem.of(scenario)

    def final_target(self) -> np.ndarray:
        """The position and velocity (6,) the extremal ends at: the target's state at tf, plus
        :attr:`target_offset` where it aims off the target."""
        target = self.problem.target_state(self.time_of_flight)
        return target if self.target_offset is None else target + self.target_offset

    @property
    def final_mass_fraction(self) -> float:
        return float(self.final_state[6]) if self.final_state.size == 7 else 1.0

    @property
    def time_of_flight_s(self) -> float:
        return self.time_of_flight * get_scenario(self.scenario).units.time_s

    def to_json(self) -> dict[str, Any]:
        scenario: Scenario = get_scenario(self.scenario)
        c = self.problem.constants
        data = {
            **_record_header(FORMAT, VERSION, scenario, self.label),
            "constants": {
                "omega": c.omega,
                "thrust_acceleration": c.thrust_acceleration,
                "mass_flow": c.mass_flow,
            },
            "epsilon": self.epsilon,
            "smoothing": SMOOTHING if scenario.objective == "mass" else "none (bang: alpha = 1)",
            "time_of_flight": self.time_of_flight,
            "time_of_flight_s": self.time_of_flight_s,
            "initial_state": self.initial_state.tolist(),
            "initial_costates": self.initial_costates.tolist(),
            "final_state": self.final_state.tolist(),
            "final_costates": self.final_costates.tolist(),
            "final_mass_fraction": self.final_mass_fraction,
            "hamiltonian": self.hamiltonian,
            "residual": self.residual,
            "homotopy": [list(map(float, h)) for h in self.homotopy],
            "method": self.method,
            "notes": self.notes,
        }
        if self.surface_check is not None:
            data["surface_check"] = self.surface_check
        if self.target_offset is not None:
            data["target_offset"] = self.target_offset.tolist()
        if self.thrust_fraction != 1.0:
            data["thrust_fraction"] = self.thrust_fraction
        if self.trajectory_t is not None:
            data["trajectory"] = {
                "t": self.trajectory_t.tolist(),
                "z": np.round(self.trajectory_z, 12).tolist(),
            }
        return data

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path


def _record_header(fmt: str, version: int, scenario: Scenario, label: str) -> dict[str, Any]:
    """The fields every solution record starts with (read back by :func:`_read_record`)."""
    return {
        "format": fmt,
        "version": version,
        "scenario": scenario.name,
        "label": label,
        "objective": scenario.objective,
        "frame": scenario.frame,
        "units": {
            "length_m": scenario.units.length_m,
            "time_s": scenario.units.time_s,
            "mass_kg": scenario.units.mass_kg,
        },
    }


def _read_record(path: str | Path, fmt: str, version: int) -> dict[str, Any]:
    """The JSON record at ``path``, checked to be of format ``fmt`` and ``version``."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise
    except (OSError, json.JSONDecodeError) as exc:
        raise SolutionFileError(f"{path}: not a JSON solution file ({exc})") from exc
    if data.get("format") != fmt or data.get("version") != version:
        raise SolutionFileError(
            f"{path}: format {data.get('format')!r} version {data.get('version')!r}, "
            f"expected {fmt!r} version {version}"
        )
    return data


def load_solution(path_or_scenario: str | Path) -> Solution:
    """Load a solution file, or the stored nominal of a scenario name ("psyche", ...)."""
    key = str(path_or_scenario)
    if key.lower().replace("-", "_") in NOMINAL:
        path = SOLUTIONS_DIR / NOMINAL[key.lower().replace("-", "_")]
    else:
        path = Path(path_or_scenario)
    data = _read_record(path, FORMAT, VERSION)
    try:
        trajectory = data.get("trajectory")
        solution = Solution(
            scenario=data["scenario"],
            label=data["label"],
            epsilon=float(data["epsilon"]),
            time_of_flight=float(data["time_of_flight"]),
            initial_state=np.array(data["initial_state"], dtype=float),
            initial_costates=np.array(data["initial_costates"], dtype=float),
            final_state=np.array(data["final_state"], dtype=float),
            final_costates=np.array(data["final_costates"], dtype=float),
            hamiltonian=float(data["hamiltonian"]),
            residual=float(data["residual"]),
            homotopy=data.get("homotopy", []),
            method=data.get("method", ""),
            notes=data.get("notes", ""),
            surface_check=data.get("surface_check"),
            trajectory_t=None if trajectory is None else np.array(trajectory["t"]),
            trajectory_z=None if trajectory is None else np.array(trajectory["z"]),
            target_offset=(
                None if data.get("target_offset") is None else np.array(data["target_offset"])
            ),
            thrust_fraction=float(data.get("thrust_fraction", 1.0)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SolutionFileError(f"{path}: missing or malformed field ({exc})") from exc
    if not 0.0 < solution.thrust_fraction <= 1.0:
        raise SolutionFileError(
            f"{path}: thrust_fraction must lie in (0, 1], got {solution.thrust_fraction!r}"
        )
    return solution


def propagate_solution(
    solution: Solution, times: np.ndarray | int = 101, tolerance: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """States and costates (len(times), 2n) along the stored extremal, from its initial costates.

    ``times`` is an array of non-dimensional times in [0, tf] or a number of equally spaced ones.
    """
    problem = solution.problem
    tf = solution.time_of_flight
    if np.isscalar(times):
        count = int(times)
        if count < 2:
            raise ValueError(f"times must be >= 2 points, got {times!r}")
        grid = np.linspace(0.0, tf, count)
    else:
        grid = np.asarray(times, dtype=float)
    ta = problem.integrator(tolerance=tolerance)
    ta.time = 0.0
    ta.state[:] = np.concatenate([solution.initial_state, solution.initial_costates])
    if not problem.time_optimal:
        ta.pars[0] = solution.epsilon
    out = ta.propagate_grid(grid)
    return grid, out[-1]


def from_shooting(
    problem: Problem,
    result,
    label: str,
    method: str,
    notes: str = "",
    initial_state: np.ndarray | None = None,
) -> Solution:
    """A :class:`Solution` from a converged :class:`~spacegc_envs.expert.shooting.ShootingResult`
    shot from ``initial_state`` (default: the scenario's start)."""
    n = problem.n
    start = problem.x0 if initial_state is None else np.asarray(initial_state, dtype=float)
    engine = get_scenario(problem.scenario.name).thrust_newton
    sol = Solution(
        scenario=problem.scenario.name,
        label=label,
        epsilon=float(result.epsilon),
        time_of_flight=float(result.tf),
        initial_state=start.copy(),
        initial_costates=np.asarray(result.costates0, dtype=float).copy(),
        final_state=result.final[:n].copy(),
        final_costates=result.final[n:].copy(),
        hamiltonian=0.0,
        residual=float(result.residual),
        homotopy=list(result.history),
        method=method,
        notes=notes,
        thrust_fraction=problem.scenario.thrust_newton / engine,
    )
    t, z = propagate_solution(sol)
    sol.trajectory_t, sol.trajectory_z = t, z
    sol.hamiltonian = float(np.mean(problem.evaluate(z, sol.epsilon)["hamiltonian"]))
    return sol


# -- direct solutions (piecewise-constant controls, no costates) -------------------------------

DIRECT_FORMAT = "spacegc-envs/direct-solution"
DIRECT_VERSION = 1
# The scenario's reference trajectory where it is a direct solution rather than an extremal
# (``Scenario.reference_*`` follow it); the extremal nominal (:data:`NOMINAL`, with costates, for
# the BGOE bundles and the reference benchmark rows) stays beside it. In a subfolder: what globs
# solutions/*.json (solve --direct-only, the tests of the extremals) expects extremal files.
REFERENCE = {"67p": "direct/67p.json"}


@dataclass
class DirectSolution:
    """A stored direct (multiple-shooting) solution: what re-flies it and what checks it.

    Format (``format = "spacegc-envs/direct-solution"``, ``version = 1``), non-dimensional in the
    listed ``units`` as the extremals: ``scenario``, ``label``, ``time_of_flight`` (and ``_s``),
    ``initial_state``, ``controls`` (N x 4: throttle in [0, 1] and the unit thrust direction, each
    held constant over one of N equal segments of tf, the environments' zero-order-hold control),
    ``nodes`` (N + 1 x n: the transcription's states at the segment boundaries, each arc
    restarted at its shooting node; a re-flight from x0 carries the defects on instead),
    ``final_mass_fraction`` (the transcription's), ``max_violation`` (of its defects, the
    rendezvous and the state constraint), ``transcription`` (segments, shooting nodes, constraint
    points per segment, altitude bound), ``landing_check`` (on the transcription's arcs) and
    ``reflown_check`` (the controls flown once from x0), ``method``, ``notes``."""

    scenario: str
    label: str
    time_of_flight: float
    initial_state: np.ndarray
    controls: np.ndarray
    nodes: np.ndarray
    max_violation: float
    transcription: dict = field(default_factory=dict)
    landing_check: dict | None = None
    reflown_check: dict | None = None
    method: str = ""
    notes: str = ""

    @property
    def problem(self) -> Problem:
        return Problem.of(self.scenario)

    @property
    def final_mass_fraction(self) -> float:
        return float(self.nodes[-1, 6]) if self.nodes.shape[1] == 7 else 1.0

    @property
    def time_of_flight_s(self) -> float:
        return self.time_of_flight * get_scenario(self.scenario).units.time_s

    def to_json(self) -> dict[str, Any]:
        scenario = get_scenario(self.scenario)
        return {
            **_record_header(DIRECT_FORMAT, DIRECT_VERSION, scenario, self.label),
            "time_of_flight": self.time_of_flight,
            "time_of_flight_s": self.time_of_flight_s,
            "initial_state": self.initial_state.tolist(),
            "final_mass_fraction": self.final_mass_fraction,
            "max_violation": self.max_violation,
            "transcription": self.transcription,
            "method": self.method,
            "notes": self.notes,
            "landing_check": self.landing_check,
            "reflown_check": self.reflown_check,
            "controls": self.controls.tolist(),
            "nodes": self.nodes.tolist(),
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path


def load_direct_solution(path_or_scenario: str | Path) -> DirectSolution:
    """Load a direct solution file, or the stored direct reference of a scenario ("67p")."""
    key = str(path_or_scenario).lower().replace("-", "_")
    path = SOLUTIONS_DIR / REFERENCE[key] if key in REFERENCE else Path(path_or_scenario)
    data = _read_record(path, DIRECT_FORMAT, DIRECT_VERSION)
    try:
        solution = DirectSolution(
            scenario=data["scenario"],
            label=data["label"],
            time_of_flight=float(data["time_of_flight"]),
            initial_state=np.array(data["initial_state"], dtype=float),
            controls=np.array(data["controls"], dtype=float),
            nodes=np.array(data["nodes"], dtype=float),
            max_violation=float(data["max_violation"]),
            transcription=dict(data.get("transcription", {})),
            landing_check=data.get("landing_check"),
            reflown_check=data.get("reflown_check"),
            method=data.get("method", ""),
            notes=data.get("notes", ""),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SolutionFileError(f"{path}: missing or malformed field ({exc})") from exc
    n = solution.initial_state.size
    segments = solution.controls.shape[0]
    if solution.controls.shape != (segments, 4) or solution.nodes.shape != (segments + 1, n):
        raise SolutionFileError(
            f"{path}: controls {solution.controls.shape} and nodes {solution.nodes.shape} do not "
            f"match ({segments} segments, {n} states)"
        )
    return solution


def fly_direct_solution(
    solution: DirectSolution, samples_per_segment: int = 50, tolerance: float = 1e-13
) -> tuple[np.ndarray, np.ndarray]:
    """Times and states ((N samples + 1), n): the stored controls flown once from the initial
    state through the equations of motion (heyoka, the environments' zero-order-hold control),
    no node restarts."""
    import heyoka as hy

    from spacegc_envs.dynamics import equations_of_motion, zoh_control

    if not (isinstance(samples_per_segment, int) and samples_per_segment >= 1):
        raise ValueError(f"samples_per_segment must be an int >= 1, got {samples_per_segment!r}")
    problem = solution.problem
    throttle, direction = zoh_control()
    system = equations_of_motion(problem.constants, throttle, direction)
    ta = hy.taylor_adaptive(system, solution.initial_state, pars=np.zeros(4), tol=tolerance)
    segments = solution.controls.shape[0]
    h = solution.time_of_flight / segments
    times, states = [np.zeros(1)], [solution.initial_state[None].copy()]
    for i, control in enumerate(solution.controls):
        ta.pars[:] = control
        grid = np.linspace(i * h, (i + 1) * h, samples_per_segment + 1)
        grid[0] = ta.time  # the grid starts where the integrator is
        states.append(ta.propagate_grid(grid)[-1][1:])
        times.append(grid[1:])
    return np.concatenate(times), np.vstack(states)
