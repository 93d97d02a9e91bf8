"""Reproduce the stored nominal solutions: ``python -m spacegc_envs.expert.solve --all``.

For each scenario: random starts of the indirect shooting (at eps0 for the mass cases), the
eps homotopy of every distinct extremal found down to eps = 1e-7, the best kept as the nominal
(``solutions/<name>.json``), others kept where they are worth comparing. 67P is solved at the
paper's tf (15.857123 h): its best extremal above ground there is the paper's local optimum
(``67p_paper_local.json``), the better one passes through the nucleus (``67p_unconstrained.json``);
the nominal ``67p.json`` is the 0.5-revolution family at a shorter tf, found by
``spacegc-envs search-families`` (:mod:`spacegc_envs.expert.search`). Then the direct transcription (:mod:`spacegc_envs.expert.direct`) re-optimises each
nominal and the surface check runs on the landings; both are written into the file and into
``solutions/cross_check.json``. Minutes on one core (67P is the slow one).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from spacegc_envs.expert.pontryagin import Problem
from spacegc_envs.expert.shooting import Shooter, multistart
from spacegc_envs.expert.solutions import SOLUTIONS_DIR, Solution, from_shooting, load_solution
from spacegc_envs.scenarios import DAY_S, get_scenario

# Per scenario: random starts, the homotopy's starting eps and the seed (as run for the stored
# files). Psyche from eps0 = 1 falls on a poor local optimum (0.807): eps0 = 0.1
# (measured; docs/deviations.md).
SETTINGS = {
    "gtoc11": {"starts": 60, "epsilon0": 0.0, "seed": 1, "tf_range": (20.0, 40.0)},
    "earth_mars": {"starts": 30, "epsilon0": 0.1, "seed": 1},
    "psyche": {"starts": 30, "epsilon0": 0.1, "seed": 1},
    # 67P at the paper's tf, not the reference's (the nominal comes from the family search).
    "67p": {"starts": 40, "epsilon0": 0.1, "seed": 1, "tf_h": 15.857123},
}
EPSILON_FINAL = 1e-7
DIRECT_SEGMENTS = {"gtoc11": 60, "earth_mars": 40, "psyche": 40, "67p": 60}
DIRECT_NODES = {"gtoc11": 6, "earth_mars": 4, "psyche": 8, "67p": 6}
# The naive GTOC11 start needs shorter arcs (a node every 3 segments): with 6 nodes the arcs
# span ~5 TU and the defects are too nonlinear for SLSQP from a guess that far from the optimum.
NAIVE_NODES = {"gtoc11": 20}


def solve_indirect(name: str, verbose: bool = True) -> list[Solution]:
    """Distinct converged extremals of one scenario, best first (eps = EPSILON_FINAL)."""
    settings = SETTINGS[name]
    problem = Problem.of(name)
    shooter = Shooter(problem)
    scenario = problem.scenario
    tf = scenario.reference_time_of_flight_s / scenario.units.time_s
    if "tf_h" in settings:
        tf = settings["tf_h"] * 3600.0 / scenario.units.time_s
    start = time.perf_counter()
    found = multistart(
        shooter,
        settings["starts"],
        epsilon=settings["epsilon0"],
        tf=None if problem.time_optimal else tf,
        tf_range=settings.get("tf_range"),
        seed=settings["seed"],
    )
    if verbose:
        print(f"{name}: {len(found)} distinct extremals from {settings['starts']} starts")
    method = (
        f"indirect single shooting, {settings['starts']} random starts (seed {settings['seed']})"
    )
    solutions = []
    for result in found:
        if not problem.time_optimal:
            result = shooter.homotopy(result, EPSILON_FINAL)
            if not result.success or result.epsilon > 1.01 * EPSILON_FINAL:
                if verbose:
                    print(f"  homotopy stopped at eps = {result.epsilon:.3g}")
                continue
            method_here = method + f", eps homotopy {settings['epsilon0']} -> {EPSILON_FINAL}"
        else:
            method_here = method
        solution = from_shooting(problem, result, label="", method=method_here)
        if any(abs(solution.final_mass_fraction - s.final_mass_fraction) < 1e-9 for s in solutions):
            continue
        solutions.append(solution)
        if verbose:
            print(
                f"  m_f/m0 = {solution.final_mass_fraction:.6f}, tf = "
                f"{solution.time_of_flight_s / 3600:.6f} h, residual {solution.residual:.1e}"
            )
    if problem.time_optimal:
        solutions.sort(key=lambda s: s.time_of_flight)
    else:
        solutions.sort(key=lambda s: -s.final_mass_fraction)
    if verbose:
        print(f"  {time.perf_counter() - start:.1f} s")
    return solutions


def continue_in_time(solution: Solution, tf_s: float, steps: int = 10) -> Solution:
    """The same extremal at another fixed time of flight, by continuation in tf (eps fixed)."""
    problem = solution.problem
    shooter = Shooter(problem)
    guess = solution.initial_costates / shooter.scale
    tf_target = tf_s / problem.scenario.units.time_s
    result = None
    for tf in np.linspace(solution.time_of_flight, tf_target, steps + 1)[1:]:
        result = shooter.solve(guess, solution.epsilon, float(tf), tol=1e-9)
        if not result.success:
            raise RuntimeError(f"time continuation failed at tf = {tf!r}")
        guess = result.costates0 / shooter.scale
    result.history = []
    return from_shooting(
        problem,
        result,
        label="",
        method=solution.method + f", then continuation in tf to {tf_s / DAY_S:.2f} d",
    )


def direct_check(solution: Solution, segments: int | None = None) -> dict:
    """Re-optimise by direct multiple shooting, from a naive guess (coasts, or for the time-optimal
    case a coast and a braking spiral: no knowledge of the optimum) and warm-started from the
    indirect solution's nodes."""
    from spacegc_envs.expert.direct import (
        DirectTranscription,
        guess_from_indirect,
        guess_naive,
        solve_time_optimal_naive,
    )

    problem = solution.problem
    segments = segments or DIRECT_SEGMENTS[problem.scenario.name]
    transcription = DirectTranscription(
        problem, segments, nodes=DIRECT_NODES[problem.scenario.name]
    )
    if problem.time_optimal:
        indirect = solution.time_of_flight
    else:
        indirect = solution.final_mass_fraction
    naive_method = (
        "'naive': from a coast and a braking spiral with the coast length (phasing) chosen "
        "by the end's distance to the target (direct.guess_coast_spiral), minimum time with a "
        "relaxed throttle, then with constant acceleration (nodes: see 'stages')"
        if problem.time_optimal
        else "'naive': from coast arcs, minimum energy then minimum propellant"
    )
    report = {
        "method": f"direct multiple shooting, {segments} piecewise-constant segments, "
        f"{transcription.M} nodes, SLSQP (scipy); 'warm': started from the indirect solution, "
        + naive_method,
        "segments": segments,
        "objective_indirect": indirect,
    }
    guesses = {"warm": guess_from_indirect(problem, solution, segments), "naive": None}
    if not problem.time_optimal:
        guesses["naive"] = guess_naive(problem, segments, solution.time_of_flight)
    for key, guess in guesses.items():
        start = time.perf_counter()
        stages = None
        if key == "naive" and problem.time_optimal:
            # Nothing of the indirect solution is used: the guess is a coast plus a braking
            # spiral; the relaxed-throttle stage makes it feasible, the second is the problem.
            naive_nodes = NAIVE_NODES.get(problem.scenario.name, transcription.M)
            result, stage1, guess_tf = solve_time_optimal_naive(
                problem, segments, naive_nodes, maxiter=1000
            )
            stages = {
                "nodes": naive_nodes,
                "guess_tf": guess_tf,
                "relaxed_throttle_tf": stage1.tf,
                "relaxed_throttle_iterations": stage1.iterations,
                "relaxed_throttle_feasible": stage1.success,
            }
        else:
            if key == "naive":
                # Minimum energy first (smooth in the throttle) from the naive guess; straight
                # to the propellant from a naive guess ends on poorer local optima (measured:
                # Earth-Mars 0.606-0.616, the paper's 0.6039 is probably one of them).
                stage = transcription.solve(*guess, energy=True, maxiter=600)
                thrust = stage.controls[:, 1:] * stage.controls[:, :1]
                guess = (stage.nodes, np.column_stack([stage.controls[:, 0], thrust]), stage.tf)
            result = transcription.solve(*guess, maxiter=600)
        report[key] = {
            "objective_direct": result.objective,
            "relative_difference": abs(result.objective - indirect) / abs(indirect),
            "max_defect": result.max_defect,
            "feasible": result.success,
            "slsqp_message": result.message,
            "iterations": result.iterations,
            "seconds": time.perf_counter() - start,
        }
        if stages is not None:
            report[key]["stages"] = stages
        if not problem.time_optimal:
            fuel_indirect = 1.0 - indirect
            report[key]["relative_difference_in_propellant"] = (
                abs((1.0 - result.objective) - fuel_indirect) / fuel_indirect
            )
    return report


def _landing_files(name: str, solutions: list[Solution]) -> dict[str, Solution]:
    """The nominal of a landing is the best extremal that stays above the surface.

    The problem has no altitude constraint (point-mass gravity; the shape is only the event), so
    its best extremal may pass through the body: 67P's 0.998878 at 15.857123 h goes 661 m inside
    the nucleus (shipped model). Such a solution is kept, labelled, as ``<name>_unconstrained``
    (never used for datasets); the best one above ground is the nominal (Psyche) or, for 67P,
    the paper's local optimum 0.997805 (``67p_paper_local``): 67P's nominal is the search's
    (module docstring).
    """
    from spacegc_envs.expert.surface import surface_check

    nominal = "67p_paper_local" if name == "67p" else name
    files: dict[str, Solution] = {}
    for solution in solutions:  # best first
        solution.surface_check = surface_check(solution)
        if solution.surface_check["passes_through_body"]:
            if f"{name}_unconstrained" not in files and nominal not in files:
                solution.label = "best unconstrained extremal: passes through the body"
                files[f"{name}_unconstrained"] = solution
        elif nominal not in files:
            solution.label = (
                "the paper's local optimum (1.5 revolutions in the body frame), tf = 15.857123 h"
                if name == "67p"
                else "nominal (best extremal found that stays above the surface)"
            )
            files[nominal] = solution
    return files


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", help="scenario names (default: --all)")
    parser.add_argument("--all", action="store_true", help="all four scenarios")
    parser.add_argument("--no-direct", action="store_true", help="skip the direct cross-check")
    parser.add_argument("--direct-only", action="store_true", help="re-run only the direct check")
    parser.add_argument(
        "--out", default=str(SOLUTIONS_DIR), help="output folder (default: the stored files')"
    )
    args = parser.parse_args(argv)
    out_dir = Path(args.out)
    names = list(SETTINGS) if args.all or not args.scenarios else args.scenarios
    for name in names:
        if name not in SETTINGS:
            raise ValueError(f"unknown scenario {name!r}; expected one of {sorted(SETTINGS)}")
    cross_path = out_dir / "cross_check.json"
    cross = json.loads(cross_path.read_text()) if cross_path.exists() else {}
    for name in names:
        files: dict[str, Solution] = {}
        if args.direct_only:
            for path in sorted(out_dir.glob(f"{name}*.json")):
                if path.name != "cross_check.json":
                    files[path.stem] = load_solution(path)
        else:
            solutions = solve_indirect(name)
            if not solutions:
                print(f"{name}: no solution found")
                continue
            if name in ("psyche", "67p"):
                files.update(_landing_files(name, solutions))
            else:
                best = solutions[0]
                best.label = "nominal"
                files[name] = best
            if name == "earth_mars":
                later = continue_in_time(files[name], 358.79 * DAY_S)
                later.label = "tf = 358.79 d (Zavoli and Federici's time)"
                files["earth_mars_358d"] = later
        for stem, solution in files.items():
            if name in ("psyche", "67p") and solution.surface_check is None:
                from spacegc_envs.expert.surface import surface_check

                solution.surface_check = surface_check(solution)
            if not args.no_direct:
                check = direct_check(solution)
                cross[stem] = check
                print(f"  {stem}: direct {check}")
            solution.save(out_dir / f"{stem}.json")
            print(f"  wrote {stem}.json ({get_scenario(name).name}, {solution.label})")
        cross_path.write_text(json.dumps(cross, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
