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
  ``method`` (how it was found), ``notes`` and, optionally, ``surface_check``;
* ``trajectory``: ``t`` (101 times) and ``z`` (101 x 2n states and costates), for plots only.

Everything else (the control, the dense trajectory) follows from ``initial_costates`` by
:func:`propagate_solution`.
"""

from __future__ import annotations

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

    @property
    def problem(self) -> Problem:
        return Problem.of(self.scenario)

    @property
    def final_mass_fraction(self) -> float:
        return float(self.final_state[6]) if self.final_state.size == 7 else 1.0

    @property
    def time_of_flight_s(self) -> float:
        return self.time_of_flight * get_scenario(self.scenario).units.time_s

    def to_json(self) -> dict[str, Any]:
        scenario: Scenario = get_scenario(self.scenario)
        problem = Problem.of(scenario)
        c = problem.constants
        data = {
            "format": FORMAT,
            "version": VERSION,
            "scenario": scenario.name,
            "label": self.label,
            "objective": scenario.objective,
            "frame": scenario.frame,
            "units": {
                "length_m": scenario.units.length_m,
                "time_s": scenario.units.time_s,
                "mass_kg": scenario.units.mass_kg,
            },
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


def load_solution(path_or_scenario: str | Path) -> Solution:
    """Load a solution file, or the stored nominal of a scenario name ("psyche", ...)."""
    key = str(path_or_scenario)
    if key.lower().replace("-", "_") in NOMINAL:
        path = SOLUTIONS_DIR / NOMINAL[key.lower().replace("-", "_")]
    else:
        path = Path(path_or_scenario)
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise
    except (OSError, json.JSONDecodeError) as exc:
        raise SolutionFileError(f"{path}: not a JSON solution file ({exc})") from exc
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        raise SolutionFileError(
            f"{path}: format {data.get('format')!r} version {data.get('version')!r}, "
            f"expected {FORMAT!r} version {VERSION}"
        )
    try:
        trajectory = data.get("trajectory")
        return Solution(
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
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SolutionFileError(f"{path}: missing or malformed field ({exc})") from exc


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
    )
    t, z = propagate_solution(sol)
    sol.trajectory_t, sol.trajectory_z = t, z
    sol.hamiltonian = float(np.mean(problem.evaluate(z, sol.epsilon)["hamiltonian"]))
    return sol
