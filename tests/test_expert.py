"""The expert solutions: stored extremals verified, re-solved, cross-checked; formats; errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from spacegc_envs.expert.pontryagin import Problem
from spacegc_envs.expert.shooting import Shooter
from spacegc_envs.expert.solutions import (
    SOLUTIONS_DIR,
    SolutionFileError,
    load_solution,
    propagate_solution,
)
from spacegc_envs.scenarios import DAY_S, YEAR_S

NOMINAL_67P, NOMINAL_67P_TF_H = 0.998605, 11.40  # the 0.5-revolution family

# What each stored file must reproduce (the earlier solves of docs/deviations.md; our own solves
# where those give none).
EXPECTED = {
    "gtoc11": ("time_yr", 4.61939, 2e-5),
    "earth_mars": ("mass", 0.6279, 1e-4),
    "earth_mars_358d": ("mass", 0.6443, 1e-4),
    "psyche": ("mass", 0.944064, 2e-6),
    # 67P: the nominal is the best extremal found that the environment scores as converged (the
    # 0.5-revolution family at a shorter tf, tests/test_expert_67p.py); at the paper's tf the
    # paper's local optimum (1.5 revolutions) and a better extremal through the nucleus.
    "67p": ("mass", NOMINAL_67P, 2e-6),
    "67p_paper_local": ("mass", 0.997805, 2e-6),
    "67p_unconstrained": ("mass", 0.998878, 2e-6),
}
STORED = sorted(p.stem for p in SOLUTIONS_DIR.glob("*.json") if p.stem in EXPECTED)


def test_all_nominals_are_stored():
    assert {"gtoc11", "earth_mars", "psyche", "67p"} <= set(STORED)


@pytest.mark.parametrize("stem", STORED)
def test_stored_solution_satisfies_the_optimality_conditions(stem):
    solution = load_solution(SOLUTIONS_DIR / f"{stem}.json")
    problem = solution.problem
    n = problem.n
    _, z = propagate_solution(solution, 201)
    # Rendezvous with the target state at tf (Mars' Kepler state for Earth-Mars).
    target = problem.target_state(solution.time_of_flight)
    assert np.max(np.abs(z[-1, :6] - target)) < 1e-8
    np.testing.assert_allclose(z[0, :n], problem.x0, atol=0)
    # The stored final state and costates are those the propagation reaches.
    np.testing.assert_allclose(z[-1, :n], solution.final_state, atol=1e-9)
    np.testing.assert_allclose(z[-1, n:], solution.final_costates, atol=1e-9, rtol=1e-8)
    h = problem.evaluate(z, solution.epsilon)["hamiltonian"]
    assert np.ptp(h) < 1e-8 * max(1.0, float(np.max(np.abs(h))))  # autonomous: H constant
    _, value, tolerance = EXPECTED[stem]
    if problem.time_optimal:
        assert abs(h[0]) < 1e-9  # free tf: H(tf) = 0 with the cost multiplier 1 (> 0)
        assert abs(solution.time_of_flight_s / YEAR_S - value) < tolerance
    else:
        assert solution.epsilon <= 1.01e-7
        assert abs(z[-1, 2 * n - 1]) < 1e-8  # free final mass: l_m(tf) = 0
        assert abs(solution.final_mass_fraction - value) < tolerance
        throttle = problem.evaluate(z, solution.epsilon)["throttle"]
        # eps = 1e-7: bang-bang to within the sampling (switch points aside). The 67P nominal
        # has a ~1 h stretch (3.3-4.3 h) where the switching function lingers at 1e-5..1e-4
        # (throttle eps/S ~ 1e-3..1e-2, a nearly singular coast): hence 1e-2 there.
        low = 1e-2 if stem == "67p" else 1e-3
        assert np.mean((throttle > low) & (throttle < 1 - low)) < 0.02


def test_times_of_flight_are_the_reference_ones():
    for stem, days in (("earth_mars", 348.79), ("earth_mars_358d", 358.79)):
        s = load_solution(SOLUTIONS_DIR / f"{stem}.json")
        assert abs(s.time_of_flight_s / DAY_S - days) < 1e-9
    assert abs(load_solution("psyche").time_of_flight_s / 3600 - 0.822918) < 1e-9
    paper_local = load_solution(SOLUTIONS_DIR / "67p_paper_local.json")
    assert abs(paper_local.time_of_flight_s / 3600 - 15.857123) < 1e-9
    assert abs(load_solution("67p").time_of_flight_s / 3600 - NOMINAL_67P_TF_H) < 1e-9


def test_psyche_resolves_from_a_perturbed_start():
    solution = load_solution("psyche")
    shooter = Shooter(solution.problem)
    rng = np.random.default_rng(3)
    guess = solution.initial_costates * (1 + 0.02 * rng.normal(size=7)) / shooter.scale
    result = shooter.solve(guess, solution.epsilon, solution.time_of_flight, tol=1e-9)
    assert result.success
    assert abs(result.final_mass - solution.final_mass_fraction) < 1e-9
    np.testing.assert_allclose(result.costates0, solution.initial_costates, rtol=1e-5)


def test_gtoc11_resolves_from_a_perturbed_start():
    solution = load_solution("gtoc11")
    shooter = Shooter(solution.problem)
    rng = np.random.default_rng(4)
    lam = solution.initial_costates * (1 + 0.01 * rng.normal(size=6))
    guess = np.concatenate([lam / np.linalg.norm(lam), [solution.time_of_flight * 1.01]])
    result = shooter.solve(guess)
    assert result.success
    assert abs(result.tf - solution.time_of_flight) < 1e-8
    np.testing.assert_allclose(result.costates0, solution.initial_costates, rtol=1e-6)


def test_direct_method_agrees_on_a_coarse_grid():
    from spacegc_envs.expert.direct import DirectTranscription, guess_from_indirect

    solution = load_solution("psyche")
    problem = solution.problem
    transcription = DirectTranscription(problem, 10, nodes=2)
    result = transcription.solve(*guess_from_indirect(problem, solution, 10), maxiter=150)
    assert result.success
    # Piecewise-constant control cannot beat the continuous optimum, and is close to it.
    assert result.objective <= solution.final_mass_fraction + 1e-9
    assert (
        abs(result.objective - solution.final_mass_fraction) < 0.005 * solution.final_mass_fraction
    )


def test_stored_cross_check_agrees_within_half_a_percent():
    path = SOLUTIONS_DIR / "cross_check.json"
    cross = json.loads(path.read_text())
    for stem in ("gtoc11", "earth_mars", "psyche", "67p", "67p_paper_local"):
        assert stem in cross, stem
        for key in ("warm", "naive"):
            if key in cross[stem]:
                assert cross[stem][key]["relative_difference"] < 0.005, (stem, key)


def test_stored_gtoc11_naive_direct_solution_finds_the_indirect_optimum():
    """The direct method from a guess without knowledge of the optimum (a coast and a braking
    spiral; the long solve is ``solve.py``'s, its record is checked here)."""
    gtoc11 = json.loads((SOLUTIONS_DIR / "cross_check.json").read_text())["gtoc11"]
    naive, warm = gtoc11["naive"], gtoc11["warm"]
    assert naive["feasible"] and naive["max_defect"] < 1e-7
    assert naive["relative_difference"] < 0.005
    # Piecewise-constant directions cannot beat the continuous optimum.
    assert naive["objective_direct"] >= gtoc11["objective_indirect"] - 1e-9
    # The guess is no optimum: the spiral is longer; the relaxed stage is already close.
    stages = naive["stages"]
    assert stages["guess_tf"] > 1.05 * gtoc11["objective_indirect"]
    assert stages["relaxed_throttle_feasible"]
    assert (
        abs(naive["objective_direct"] - warm["objective_direct"]) < 1e-3 * warm["objective_direct"]
    )
    assert "braking spiral" in gtoc11["method"]


def test_coast_spiral_guess_is_consistent_and_knows_nothing_of_the_optimum():
    from spacegc_envs.expert.direct import fill_coast_directions, guess_coast_spiral

    problem = Problem.of("gtoc11")
    nodes, controls, tf = guess_coast_spiral(problem, 20, coasts=np.arange(0.0, 20.0, 1.0))
    assert nodes.shape == (21, 6) and controls.shape == (20, 4)
    np.testing.assert_array_equal(nodes[0], problem.x0)
    np.testing.assert_allclose(np.linalg.norm(controls[:, 1:], axis=1), 1.0, rtol=1e-12)
    assert np.all((controls[:, 0] >= 0) & (controls[:, 0] <= 1))
    assert controls[0, 0] < 0.5 < controls[-1, 0]  # a coast, then thrust
    assert 25.0 < tf < 40.0
    filled = fill_coast_directions(controls)
    assert np.all(filled[controls[:, 0] >= 0.5] == controls[controls[:, 0] >= 0.5])
    np.testing.assert_allclose(filled[0, 1:], controls[np.argmax(controls[:, 0] >= 0.5), 1:])
    with pytest.raises(ValueError, match="time-optimal"):
        guess_coast_spiral(Problem.of("psyche"), 10)


@pytest.mark.parametrize("stem", ["psyche", "67p"])
def test_landing_nominals_stay_above_the_surface(stem):
    check = load_solution(stem).surface_check
    assert check is not None
    assert not check["passes_through_body"]
    assert check["min_altitude_approach_m"] > 0  # Psyche's end is on the surface itself
    assert check["event_converged"]


def test_the_unconstrained_67p_optimum_is_flagged_as_passing_through_the_body():
    check = load_solution(SOLUTIONS_DIR / "67p_unconstrained.json").surface_check
    assert check["passes_through_body"] and check["min_altitude_m"] < -100


def test_surface_check_recomputes_with_the_shipped_model():
    pytest.importorskip("spacegc_envs.bodies")
    from spacegc_envs.expert.surface import surface_check

    try:
        check = surface_check(load_solution("psyche"), samples=201)
    except FileNotFoundError:
        pytest.skip("no surface model installed")
    assert not check["passes_through_body"]
    # The earlier solve (91 deg orientation, docs/deviations.md): the 1 km event at 0.786 h,
    # 1.5 km from the target, 0.9595.
    assert abs(check["event_time_s"] / 3600 - 0.786) < 0.01
    assert abs(check["event_mass_fraction"] - 0.9595) < 0.002


def test_solution_file_format_is_plain_json(tmp_path):
    data = json.loads((SOLUTIONS_DIR / "psyche.json").read_text())
    assert data["format"] == "spacegc-envs/expert-solution" and data["version"] == 1
    assert len(data["initial_costates"]) == 7 and data["units"]["mass_kg"] == pytest.approx(
        353.405305
    )
    roundtrip = load_solution("psyche").save(tmp_path / "x.json")
    assert load_solution(roundtrip).final_mass_fraction == data["final_mass_fraction"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "other", "version": 1}))
    with pytest.raises(SolutionFileError, match="format"):
        load_solution(bad)


def test_bad_inputs_name_the_value():
    problem = Problem.of("psyche")
    with pytest.raises(ValueError, match="initial_state"):
        Shooter(problem, initial_state=np.zeros(3))
    with pytest.raises(ValueError, match="states_costates"):
        problem.evaluate(np.zeros(5))
    with pytest.raises(ValueError, match="H\\(tf\\) = 0"):
        problem.transversality_velocity_costate_norm(np.zeros(3), np.ones(3), np.zeros(7))
    with pytest.raises(ValueError, match="unknown scenario"):
        Problem.of("mars-sample-return")


def test_mass_optimal_control_law_is_the_smoothed_bang_bang():
    problem = Problem.of("psyche")
    z = np.zeros((3, 14))
    z[:, 0] = 1.8
    z[:, 6] = 1.0
    c = problem.exhaust_velocity
    # S = 1 - c |lv| / m: lv chosen for S = +1, 0, -1.
    for row, s in enumerate((1.0, 0.0, -1.0)):
        z[row, 10] = (1.0 - s) / c
    ev = problem.evaluate(z, 1e-3)
    np.testing.assert_allclose(ev["switching"], [1.0, 0.0, -1.0], atol=1e-12)
    assert ev["throttle"][0] < 1e-3 and ev["throttle"][1] == pytest.approx(0.5)
    assert ev["throttle"][2] > 1 - 1e-3
    np.testing.assert_allclose(ev["direction"][2], [-1, 0, 0], atol=1e-12)  # -lv / |lv|
    assert math.isclose(problem.evaluate(z, 0.0)["throttle"][2], 1.0)


@pytest.mark.parametrize("name", ["gtoc11", "earth_mars", "psyche", "67p"])
def test_costate_equations_are_minus_dh_dx(name):
    problem = Problem.of(name)
    solution = load_solution(name)
    _, z = propagate_solution(solution, 7)
    point = z[3]
    eps = max(solution.epsilon, 1e-3)  # smooth enough for finite differences
    rhs = problem.evaluate(point, eps)["rhs"]
    n = problem.n
    for k in range(n):
        step = 1e-6 * max(1.0, abs(point[k]))
        up, down = point.copy(), point.copy()
        up[k] += step
        down[k] -= step
        dh = (
            problem.evaluate(up, eps)["hamiltonian"] - problem.evaluate(down, eps)["hamiltonian"]
        ) / (2 * step)
        # dx/dt = dH/dl (checked through the costate index) and dl/dt = -dH/dx.
        assert rhs[n + k] == pytest.approx(-dh, rel=1e-5, abs=1e-8 * np.max(np.abs(rhs)))
