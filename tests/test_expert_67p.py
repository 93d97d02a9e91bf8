"""67P's reference and its extremals, flown to the environment's event.

The reference (``Scenario.reference_*``, ``solutions/direct/67p.json``) is the best converged
landing found: a feasible state-constrained direct solution (piecewise-constant controls, no
costates) from the tf sweep ``families/direct_67p.json``; here its controls are re-flown from x0
through the equations of motion and checked against the shipped surface model. The extremal
nominal (``solutions/67p.json``: costates, for the BGOE bundles and the benchmark's reference
rows) is the best *extremal* that lands: a 0.5-revolution extremal at 11.40 h where the
environment's terminal event (the surface model's level set through the target) first fires
within c_r / c_v of the target; the paper's local optimum (1.5 revolutions, 15.857123 h) is kept
as ``67p_paper_local.json``. Stored surface checks are recomputed against the shipped model, so a
refitted model cannot leave them stale.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spacegc_envs.expert.solutions import SOLUTIONS_DIR, load_solution, propagate_solution
from spacegc_envs.scenarios import get_scenario

README = Path(__file__).resolve().parents[1] / "spacegc_envs" / "expert" / "README.md"
LANDINGS = sorted(
    p.stem
    for p in SOLUTIONS_DIR.glob("*.json")
    if p.stem != "cross_check" and json.loads(p.read_text()).get("surface_check")
)


def _shipped_altitude(body: str):
    from spacegc_envs import bodies

    try:
        return bodies.load_shipped_model(body)
    except (FileNotFoundError, ValueError):
        pytest.skip("no shipped surface model")


# The 60-segment control's loss against the continuous optimum, measured at 11.40 h where the
# constraint is inactive: 0.998604347 (direct) against 0.998605366 (the extremal), 1.0e-6.
DISCRETISATION_60 = 1.1e-6


def test_scenario_reference_is_the_stored_direct_reference():
    from spacegc_envs.expert.solutions import load_direct_solution

    scenario = get_scenario("67p")
    reference = load_direct_solution("67p")
    assert abs(scenario.reference_time_of_flight_s - reference.time_of_flight_s) < 1e-3
    assert abs(scenario.reference_final_mass_fraction - reference.final_mass_fraction) < 1e-6
    paper = load_solution(SOLUTIONS_DIR / "67p_paper_local.json")
    assert abs(paper.time_of_flight_s / 3600 - 15.857123) < 1e-9
    assert abs(paper.final_mass_fraction - 0.997805) < 2e-6  # the paper: 0.997804
    # The reference beats the paper's local optimum and the paper's RL (0.998204), and the best
    # converged extremal (the nominal) by more than the direct method's discretisation.
    extremal = load_solution("67p")
    assert reference.final_mass_fraction > extremal.final_mass_fraction + DISCRETISATION_60
    assert extremal.final_mass_fraction > 0.9986 > paper.final_mass_fraction


def _flown_reference():
    from spacegc_envs.expert.solutions import fly_direct_solution, load_direct_solution

    reference = load_direct_solution("67p")
    times, z = fly_direct_solution(reference, samples_per_segment=REFLOWN)
    return reference, times, z


REFLOWN = 100  # samples per segment of the re-flight


def test_reference_is_a_feasible_constrained_direct_solution_flown_from_x0():
    """Not an extremal (no costates, so no Pontryagin conditions to check): a feasible solution
    of the state-constrained direct transcription. Its piecewise-constant controls, flown once
    from x0 with no node restarts, meet the rendezvous, keep the altitude at or above the event
    level at the transcription's constraint points and above the model's zero everywhere."""
    model = _shipped_altitude("67p")
    reference, _, z = _flown_reference()
    problem = reference.problem
    units = problem.scenario.units
    controls = reference.controls
    assert np.all((controls[:, 0] >= 0.0) & (controls[:, 0] <= 1.0))
    np.testing.assert_allclose(np.linalg.norm(controls[:, 1:], axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(reference.initial_state, problem.x0)
    target = problem.target_state(reference.time_of_flight)
    # The transcription's violation (<= 1e-7: 0.1 mm, 8e-8 m/s), carried through the flight.
    assert reference.max_violation <= 1e-7
    assert np.linalg.norm(z[-1, :3] - target[:3]) * units.length_m < 1e-3
    assert np.linalg.norm(z[-1, 3:6] - target[3:6]) * units.velocity_m_s < 1e-5
    assert z[-1, 6] == pytest.approx(reference.final_mass_fraction, abs=1e-9)
    # The flight agrees with the transcription's segment boundaries (node restarts aside).
    assert np.max(np.abs(z[::REFLOWN] - reference.nodes)) * units.length_m < 1e-3
    altitude = model.altitude(z[:, :3] * units.length_m)
    level = float(model.altitude(get_scenario("67p").target_position_m))
    # The bound: the event level, or above it by a margin (the sweep's 5 cm: between the
    # constraint points the altitude may dip below them, and must not reach the level).
    bound = reference.transcription["min_altitude_constraint_m"]
    assert level - 1e-9 <= bound <= level + 0.1
    checks = reference.transcription["constraint_points_per_segment"]
    every = REFLOWN // checks
    assert REFLOWN % checks == 0
    points = altitude[every:-1:every]
    assert points.size == controls.shape[0] * checks - 1
    assert np.min(points) >= bound - 1e-3
    assert np.min(altitude) > 0.0  # above ground all the way, between the points too
    assert np.min(altitude) == pytest.approx(reference.reflown_check["min_altitude_m"], abs=1e-2)


def test_reference_fires_the_event_within_the_radii():
    """The environment's event, the first descent to the level set through the target, located
    on the re-flown samples: within c_r = 5 m and c_v = 0.05 m/s of the target, as stored."""
    model = _shipped_altitude("67p")
    reference, _, z = _flown_reference()
    scenario = get_scenario("67p")
    units = scenario.units
    altitude = model.altitude(z[:, :3] * units.length_m)
    level = float(model.altitude(scenario.target_position_m))
    first = np.nonzero(altitude[1:-1] <= level)[0]
    if first.size == 0:
        end = z[-1]
    else:
        k = first[0] + 1
        share = (altitude[k - 1] - level) / (altitude[k - 1] - altitude[k])
        end = z[k - 1] + share * (z[k] - z[k - 1])
    distance = float(np.linalg.norm(end[:3] * units.length_m - scenario.target_position_m))
    speed = float(np.linalg.norm(end[3:6] * units.velocity_m_s - scenario.target_velocity_m_s))
    assert distance <= scenario.convergence_position_m
    assert speed <= scenario.convergence_velocity_m_s
    check = reference.reflown_check
    assert check["event_converged"] and reference.landing_check["event_converged"]
    assert distance == pytest.approx(check["event_distance_to_target_m"], abs=0.05)
    assert speed == pytest.approx(check["event_speed_m_s"], abs=1e-3)
    assert check["revolutions"] == pytest.approx(0.5, abs=0.1)


def test_reference_is_the_best_converged_landing_of_the_stored_sweep():
    from spacegc_envs.expert.direct import SWEEP_PATH, best_landing, counts_as_landing
    from spacegc_envs.expert.solutions import load_direct_solution

    sweep = json.loads(SWEEP_PATH.read_text())
    points = sweep["points"]
    for point in points:
        assert point["converged_landing"] == counts_as_landing(point)
        assert point["feasible"] == (point["max_violation"] <= sweep["feasibility_tolerance"])
    best = best_landing(points)
    reference = load_direct_solution("67p")
    assert reference.time_of_flight == pytest.approx(best["solution"]["tf"], abs=1e-12)
    assert reference.final_mass_fraction == pytest.approx(best["final_mass_fraction"], abs=1e-12)
    np.testing.assert_allclose(reference.controls, best["solution"]["controls"], atol=0)
    # The sweep reaches past its best tf (m_f no longer improving, or the landings failing).
    assert max(p["tf_h"] for p in points) > best["tf_h"]


def test_nominal_flies_to_the_environments_event_within_the_radii():
    """Propagate the extremal and locate, with the environment's own event function (the
    benchmark's "optimal @ event" row), where the event first fires."""
    pytest.importorskip("gymnasium")
    from spacegc_envs.evaluation.reference import reference_episode

    row = reference_episode("SpaceGC/67P-v0", at_event=True)
    scenario = get_scenario("67p")
    assert row["outcome"] == "target_event"
    assert row["converged"]
    assert row["position_error_m"] <= scenario.convergence_position_m
    assert row["velocity_error_m_s"] <= scenario.convergence_velocity_m_s
    # It is the stored check's event.
    check = load_solution("67p").surface_check
    assert abs(row["position_error_m"] - check["event_distance_to_target_m"]) < 1e-3
    assert abs(row["velocity_error_m_s"] - check["event_speed_m_s"]) < 1e-6
    assert abs(row["final_mass_fraction"] - check["event_mass_fraction"]) < 1e-9


def test_nominal_is_above_ground_until_the_event():
    model = _shipped_altitude("67p")
    solution = load_solution("67p")
    check = solution.surface_check
    t_event = check["event_time_s"] / solution.problem.scenario.units.time_s
    times = np.linspace(0.0, t_event, 8001)
    _, z = propagate_solution(solution, times)
    altitude = model.altitude(z[:, :3] * solution.problem.scenario.units.length_m)
    level = float(model.altitude(get_scenario("67p").target_position_m))
    assert np.min(altitude) > 0.0  # above the model's zero
    assert np.all(altitude[:-1] > level)  # the event has not fired before
    assert abs(altitude[-1] - level) < 1e-3
    assert not check["passes_through_body"] and check["event_converged"]


def test_nominal_satisfies_pontryagins_conditions():
    solution = load_solution("67p")
    problem = solution.problem
    _, z = propagate_solution(solution, 401)
    assert np.max(np.abs(z[-1, :6] - problem.target_state(solution.time_of_flight))) < 1e-8
    assert abs(z[-1, 13]) < 1e-8  # free final mass
    h = problem.evaluate(z, solution.epsilon)["hamiltonian"]
    assert np.ptp(h) < 1e-8
    assert solution.epsilon <= 1.01e-7
    # Fixed tf below the family's free-time optimum: m_f still grows with tf (dm_f/dtf = -H).
    assert h[0] < 0
    assert solution.surface_check["revolutions"] == pytest.approx(0.5, abs=0.1)


@pytest.mark.parametrize("stem", LANDINGS)
def test_stored_surface_checks_match_the_shipped_model(stem):
    """Recompute each stored surface check (cheaply: at the stored trajectory's points)."""
    solution = load_solution(SOLUTIONS_DIR / f"{stem}.json")
    scenario = solution.problem.scenario
    model = _shipped_altitude(scenario.name)
    check = solution.surface_check
    length = scenario.units.length_m
    altitude = model.altitude(solution.trajectory_z[:, :3] * length)
    np.testing.assert_allclose(altitude, check["trajectory_altitudes_m"], atol=1e-3)
    assert (
        abs(model.altitude(solution.initial_state[:3] * length) - check["start_altitude_m"]) < 1e-3
    )
    assert abs(model.altitude(solution.final_state[:3] * length) - check["final_altitude_m"]) < 1e-3
    # The dense minimum lies at or below the sampled one, and not far (the sampling).
    assert check["min_altitude_m"] <= np.min(altitude) + 1e-6
    if scenario.event.altitude_m is None:
        level = float(model.altitude(scenario.target_position_m))
        assert abs(check["event_level_m"] - level) < 1e-6


def test_readme_states_the_stored_67p_surface_numbers():
    text = README.read_text()
    for stem in ("67p", "67p_paper_local", "67p_unconstrained"):
        check = load_solution(SOLUTIONS_DIR / f"{stem}.json").surface_check
        assert f"{check['min_altitude_m']:.1f} m" in text, stem


def test_free_time_shooting_finds_the_paper_local_stationary_point():
    from spacegc_envs.expert.shooting import Shooter

    paper = load_solution(SOLUTIONS_DIR / "67p_paper_local.json")
    shooter = Shooter(paper.problem, free_time=True)
    guess = np.append(paper.initial_costates / shooter.scale, paper.time_of_flight)
    result = shooter.solve(guess, paper.epsilon, tol=1e-9)
    assert result.success
    tf_h = result.tf * paper.problem.scenario.units.time_s / 3600
    assert abs(tf_h - 15.8587) < 1e-3
    # Stationary: the same m_f as at the paper's tf to 1e-7, H = 0.
    assert abs(result.final_mass - paper.final_mass_fraction) < 1e-7
    z0 = np.concatenate([paper.problem.x0, result.costates0])
    assert abs(paper.problem.evaluate(z0, paper.epsilon)["hamiltonian"]) < 1e-12
    with pytest.raises(ValueError, match="fixed target"):
        Shooter(load_solution("earth_mars").problem, free_time=True)


def test_free_time_shooting_at_the_nominals_h_returns_the_fixed_time_nominal():
    """67P's nominal is a fixed-time extremal (11.40 h, H != 0). Solved with a free time and the
    condition H = H_nom, started 1e-4 off in tf and 1e-5 off in the costates (its map is so
    sensitive that 1e-4 in the costates is out of Newton's reach), it is found again:
    the re-solve that DAgger's held-H relabelling uses."""
    from spacegc_envs.expert.shooting import Shooter

    nominal = load_solution("67p")
    problem = nominal.problem
    z0 = np.concatenate([problem.x0, nominal.initial_costates])
    h = float(problem.evaluate(z0, nominal.epsilon)["hamiltonian"])
    assert abs(h) > 1e-6  # not a free-time optimum
    shooter = Shooter(problem, free_time=True, hamiltonian=h)
    guess = np.append(
        nominal.initial_costates * (1 + 1e-5) / shooter.scale, nominal.time_of_flight * (1 + 1e-4)
    )
    result = shooter.solve(guess, nominal.epsilon, tol=1e-10)
    assert result.success
    assert abs(result.tf - nominal.time_of_flight) < 1e-6 * nominal.time_of_flight
    np.testing.assert_allclose(result.costates0, nominal.initial_costates, rtol=1e-5, atol=1e-9)
    with pytest.raises(ValueError, match="free-time problem only"):
        Shooter(problem, hamiltonian=h)


def test_family_search_records_and_the_reference_is_the_best_converged():
    from spacegc_envs.expert.search import _verdict, load_families

    families = load_families()
    assert {"0.5rev", "1.5rev"} <= set(families)
    nominal = load_solution("67p")
    best = max(
        (p for f in families.values() for p in f["points"] if _verdict(p)),
        key=lambda p: p["final_mass_fraction"],
    )
    # The reference is at (or within 1e-5 of) the best converged point found, not below it.
    assert nominal.final_mass_fraction >= best["final_mass_fraction"] - 1e-5
    for family in families.values():
        for point in family["points"]:
            assert point["residual"] < 1e-9
        revs = [p["revolutions"] for p in family["points"]]
        assert np.ptp(revs) < 0.2, family["family"]


def test_constrained_direct_method_altitude_constraint():
    """The state-constrained transcription: the altitude constraint's Jacobian (chained through
    the segments) against finite differences, and a coarse solve (Psyche, where the bound is
    inactive) that stays feasible and agrees with the unconstrained one."""
    _shipped_altitude("67p")
    from spacegc_envs.expert.direct import DirectTranscription, guess_from_indirect

    solution = load_solution("67p")
    problem = solution.problem
    transcription = DirectTranscription(problem, 6, nodes=2, min_altitude_m=30.0)
    nodes, controls, tf = guess_from_indirect(problem, solution, 6)
    transcription._tf = tf
    w = transcription.pack(nodes, controls, tf)
    _, _, positions, jacobian = transcription._evaluate(w)
    value, gradient = transcription._altitude_and_gradient(positions)
    analytic = np.einsum("pi,piw->pw", gradient, jacobian)
    rng = np.random.default_rng(0)
    direction = rng.normal(size=w.size) * 1e-6
    _, _, moved, _ = transcription._evaluate(w + direction)
    numeric = transcription._altitude_and_gradient(moved)[0] - value
    np.testing.assert_allclose(analytic @ direction, numeric, rtol=1e-3, atol=1e-6)

    psyche = load_solution("psyche")
    coarse = DirectTranscription(psyche.problem, 10, nodes=2, min_altitude_m=0.0)
    result = coarse.solve(*guess_from_indirect(psyche.problem, psyche, 10), maxiter=150)
    assert result.success, result.message
    assert result.objective <= psyche.final_mass_fraction + 1e-9
    _, h = coarse.altitude_profile(result, fine=10)
    assert np.all(h[:-1][::10][1:] >= -1e-6)
