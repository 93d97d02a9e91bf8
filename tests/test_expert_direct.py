"""The state-constrained direct method on 67P: a feasible landing, an upper bound on the propellant.

Coarse grid (12 segments, 4 nodes, the altitude constrained at 4 points per segment) warm-started
from the stored extremal (``solutions/67p.json``, 11.40 h). The result is re-flown here by a
separate integrator from x0 through its piecewise-constant controls, and its altitude sampled
with the shipped surface model, so feasibility is not taken from the transcription's own report.
"""

from __future__ import annotations

import json
from pathlib import Path

import heyoka as hy
import numpy as np
import pytest

from spacegc_envs.dynamics import equations_of_motion, zoh_control
from spacegc_envs.expert.solutions import load_solution

FAMILIES = Path(__file__).resolve().parents[1] / "spacegc_envs" / "expert" / "families"
SEGMENTS, NODES, CHECKS = 12, 4, 4
REFLOWN = 200  # samples per segment of the independent re-flight
# The piecewise-constant control's loss against the continuous optimum, measured on this start:
# 3.1e-5 (12 segments), 9.9e-6 (20), 1.0e-6 (60), about 4.4e-3 / N^2 (a switch inside a segment
# costs O(h^2)). The bound allows twice that.
DISCRETISATION = 2 * 4.4e-3 / SEGMENTS**2
# The other side: the direct solution cannot beat the extremal by more than its own accepted
# violation (1e-7 non-dimensional, of the defects and of the altitude bound) plus the eps = 1e-7
# smoothing of the extremal (its last homotopy steps moved m_f by < 2e-9).
UPPER_TOLERANCE = 1e-7 + 1e-8


def _model():
    from spacegc_envs import bodies

    try:
        return bodies.load_shipped_model("67p")
    except (FileNotFoundError, ValueError):
        pytest.skip("no shipped surface model")


@pytest.fixture(scope="module")
def coarse():
    _model()
    from spacegc_envs.expert.direct import constrained_landing

    return constrained_landing("67p", segments=SEGMENTS, nodes=NODES, checks=CHECKS, fine=20)


def _reflown(result, problem, fine: int = REFLOWN):
    """States at ``fine`` samples per segment, integrated once from x0 through the controls."""
    throttle, direction = zoh_control()
    system = equations_of_motion(problem.constants, throttle, direction)
    ta = hy.taylor_adaptive(system, problem.x0, pars=np.zeros(4), tol=1e-13)
    h = result.tf / len(result.controls)
    states = [problem.x0[None]]
    for i, control in enumerate(result.controls):
        ta.pars[:] = control
        grid = np.linspace(i * h, (i + 1) * h, fine + 1)
        grid[0] = ta.time  # the grid starts where the integrator is
        states.append(ta.propagate_grid(grid)[-1][1:])
    return np.vstack(states)


def test_constrained_direct_67p_is_feasible_and_lands(coarse):
    report, result = coarse
    solution = load_solution("67p")
    problem = solution.problem
    units = problem.scenario.units
    assert report["feasible"], report["slsqp_message"]
    assert report["max_violation"] < 1e-7
    assert result.controls.shape == (SEGMENTS, 4)
    assert np.all((result.controls[:, 0] >= 0.0) & (result.controls[:, 0] <= 1.0))

    z = _reflown(result, problem)
    target = problem.target_state(result.tf)
    # Boundary conditions, flown from x0 without the nodes: 1 mm and 1e-5 m/s (the 1e-7
    # non-dimensional violation is 0.1 mm and 8e-8 m/s; the flight amplifies it).
    assert np.linalg.norm(z[-1, :3] - target[:3]) * units.length_m < 1e-3
    assert np.linalg.norm(z[-1, 3:6] - target[3:6]) * units.velocity_m_s < 1e-5
    assert z[-1, 6] == pytest.approx(report["final_mass_fraction"], abs=1e-9)

    altitude = _model().altitude(z[:, :3] * units.length_m)
    level = report["event_level_m"]
    assert altitude[-1] == pytest.approx(level, abs=1e-3)  # the target is on the level
    # Above the surface model everywhere, and above the event level at the constrained points
    # (every 1/CHECKS of a segment); the report's check between them agrees.
    assert np.min(altitude) >= 0.0
    assert np.min(_constrained(altitude)) >= level - 1e-4
    assert report["min_altitude_at_constraint_points_m"] >= level - 1e-4
    assert report["min_altitude_m"] == pytest.approx(np.min(altitude), abs=1e-3)
    # The environment's event (first descent to the level) fires within the radii.
    distance, _ = _event(z, altitude, level, problem)
    assert distance <= problem.scenario.convergence_position_m
    assert report["event_converged"]
    assert report["event_distance_to_target_m"] == pytest.approx(distance, abs=0.05)


def _constrained(altitude: np.ndarray) -> np.ndarray:
    """The reflown altitudes at the constraint points (every 1/CHECKS of a segment, not the
    start nor the end)."""
    every = REFLOWN // CHECKS
    points = altitude[every:-1:every]
    assert points.size == SEGMENTS * CHECKS - 1
    return points


def _event(z: np.ndarray, altitude: np.ndarray, level: float, problem) -> tuple[float, float]:
    """Distance (m) and speed (m/s) to the target where the reflown altitude first reaches the
    level (linear between the samples around the crossing)."""
    units, scenario = problem.scenario.units, problem.scenario
    first = np.nonzero(altitude[1:-1] <= level)[0]
    if first.size == 0:
        end = z[-1]
    else:
        k = first[0] + 1
        share = (altitude[k - 1] - level) / (altitude[k - 1] - altitude[k])
        end = z[k - 1] + share * (z[k] - z[k - 1])
    distance = np.linalg.norm(end[:3] * units.length_m - scenario.target_position_m)
    return float(distance), float(np.linalg.norm(end[3:6]) * units.velocity_m_s)


def test_constrained_direct_67p_is_an_upper_bound_near_the_extremal(coarse):
    report, _ = coarse
    extremal = load_solution("67p").final_mass_fraction
    assert report["start_final_mass_fraction"] == extremal
    assert report["tf_h"] == pytest.approx(11.40, abs=1e-9)
    # A feasible piecewise-constant control cannot do better than the continuous optimum...
    assert report["final_mass_fraction"] <= extremal + UPPER_TOLERANCE
    # ...and falls short of it by no more than the discretisation error.
    assert report["final_mass_fraction"] >= extremal - DISCRETISATION


def test_where_the_extremal_dips_the_constraint_binds_and_the_check_sees_between(coarse):
    """At 11.8477 h the 0.5-revolution extremal (families/67p_0.5rev.json) sinks below the event
    level before the target; the constrained transcription rides the level at its points, stays
    below the extremal's m_f (an upper bound on the propellant of the unconstrained problem as
    well), and its check between the points finds the dip the points miss (coarse grid)."""
    from spacegc_envs.expert.direct import constrained_landing

    family = json.loads((FAMILIES / "67p_0.5rev.json").read_text())
    point = min(family["points"], key=lambda p: abs(p["tf_h"] - 11.85))
    assert not point["event_converged"]  # the extremal itself lands early there
    _, warm = coarse
    report, result = constrained_landing(
        "67p", segments=SEGMENTS, nodes=NODES, checks=CHECKS, fine=20, tf_h=point["tf_h"]
    )
    assert report["feasible"], report["slsqp_message"]
    level = report["event_level_m"]
    problem = load_solution("67p").problem
    z = _reflown(result, problem)
    altitude = _model().altitude(z[:, :3] * problem.scenario.units.length_m)
    at_points = _constrained(altitude)
    assert np.min(at_points) >= level - 1e-4
    assert np.min(at_points) <= level + 1e-3  # active
    assert report["final_mass_fraction"] <= point["final_mass_fraction"] + UPPER_TOLERANCE
    assert report["final_mass_fraction"] > warm.final_mass_fraction  # longer, cheaper
    # Between the points: the reflown minimum and first crossing, as the report found them.
    assert report["min_altitude_m"] == pytest.approx(np.min(altitude), abs=1e-3)
    distance, _ = _event(z, altitude, level, problem)
    assert report["event_distance_to_target_m"] == pytest.approx(distance, abs=0.05)


def test_altitude_constraint_jacobian_with_points_inside_segments():
    """The constraint points inside segments (sub-steps) are chained correctly: analytic Jacobian
    against finite differences; the segment boundaries are the same points as with one check."""
    _model()
    from spacegc_envs.expert.direct import DirectTranscription, guess_from_indirect

    solution = load_solution("67p")
    problem = solution.problem
    nodes, controls, tf = guess_from_indirect(problem, solution, 6)
    one = DirectTranscription(problem, 6, nodes=2, min_altitude_m=30.0)
    three = DirectTranscription(problem, 6, nodes=2, min_altitude_m=30.0, checks=3)
    one._tf = three._tf = tf
    w = one.pack(nodes, controls, tf)
    defects1, _, positions1, _ = one._evaluate(w)
    defects3, _, positions, jacobian = three._evaluate(w)
    assert positions.shape == (6 * 3 - 1, 3)
    np.testing.assert_allclose(positions[2::3], positions1, atol=1e-12)
    np.testing.assert_allclose(defects3, defects1, atol=1e-12)
    value, gradient = three._altitude_and_gradient(positions)
    analytic = np.einsum("pi,piw->pw", gradient, jacobian)
    step = np.random.default_rng(1).normal(size=w.size) * 1e-6
    moved = three._altitude_and_gradient(three._evaluate(w + step)[2])[0]
    np.testing.assert_allclose(analytic @ step, moved - value, rtol=1e-3, atol=1e-6)


def test_a_start_through_the_body_is_refused():
    """The failure of the earlier attempt: SLSQP from an arc inside the nucleus. Refused up front,
    with the depth found."""
    _model()
    from spacegc_envs.expert.direct import constrained_landing

    with pytest.raises(ValueError, match=r"67p_unconstrained.*passes through the body.*-\d+\.\d m"):
        constrained_landing("67p_unconstrained", segments=12, nodes=4)


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"start": "nowhere"}, "'nowhere'"),
        ({"start": "earth_mars"}, "'earth_mars'"),
        ({"guess": "random"}, "'random'"),
        ({"fine": 1}, "fine.*1"),
        ({"tf_h": -2.0}, "-2.0"),
        ({"min_altitude_m": float("nan")}, "nan"),
        ({"segments": 1}, "segments.*1"),
        ({"segments": 12, "nodes": 5}, "nodes.*5"),
        ({"checks": 0}, "checks.*0"),
    ],
)
def test_bad_inputs_name_the_value(kwargs, named):
    _model()
    from spacegc_envs.expert.direct import constrained_landing

    args = {"start": "67p", "segments": 12, "nodes": 4, **kwargs}
    with pytest.raises(ValueError, match=named):
        constrained_landing(**args)


def test_command_line_reports_a_bad_value(capsys):
    from spacegc_envs.expert.direct import main

    with pytest.raises(SystemExit) as stop:
        main(["--scenario", "67p", "--segments", "7", "--nodes", "2"])
    assert stop.value.code == 2
    assert "nodes must be an int >= 1 dividing segments, got 2" in capsys.readouterr().err


def test_restoration_pass_makes_an_unfinished_solve_feasible():
    """Stopped at its iteration limit (3 iterations), SLSQP leaves the constraints violated;
    the feasibility-restoring pass projects its last iterate onto them, moving m_f by no more
    than the violation it removed could be worth, and the report counts it as feasible."""
    _model()
    from spacegc_envs.expert.direct import FEASIBILITY_TOL, constrained_landing

    args = {"segments": SEGMENTS, "nodes": NODES, "checks": CHECKS, "fine": 20, "maxiter": 3}
    report, result = constrained_landing("67p", tf_h=12.0, **args)
    restoration = report["restoration"]
    assert not report["slsqp_converged"]
    assert restoration["violation_before"] > FEASIBILITY_TOL  # unfinished
    assert restoration["kept"] and restoration["violation_after"] <= FEASIBILITY_TOL
    assert report["feasible"] and result.max_defect == restoration["violation_after"]
    assert (
        abs(restoration["final_mass_fraction_after"] - restoration["final_mass_fraction_before"])
        < 1e-4
    )
    raw, _ = constrained_landing("67p", tf_h=12.0, restore=False, **args)
    assert raw["restoration"] is None and not raw["feasible"]
    assert raw["max_violation"] == pytest.approx(restoration["violation_before"], rel=1e-9)


def test_sweep_is_stored_resumed_and_its_best_written_as_a_direct_solution(tmp_path):
    """The sweep command (coarse grid): stored with each point's controls, resumed without
    redoing a tf, its best converged landing written as a direct solution that re-flies (from x0,
    through the stored controls, by an integrator of its own) to the target."""
    _model()
    from spacegc_envs.expert.direct import SWEEP_FORMAT, best_landing, counts_as_landing, main
    from spacegc_envs.expert.solutions import fly_direct_solution, load_direct_solution

    store = tmp_path / "sweep.json"
    common = ["--segments", str(SEGMENTS), "--nodes", str(NODES), "--checks", str(CHECKS)]
    common += ["--fine", "20", "--store", str(store)]
    main([*common, "--tf-h", "11.3", "11.4"])
    main(
        [*common, "--tf-h", "11.3", "11.4", "11.45", "--resume", "--plot", str(tmp_path / "p.png")]
    )
    sweep = json.loads(store.read_text())
    assert sweep["format"] == SWEEP_FORMAT and len(sweep["runs"]) == 2
    assert [p["tf_h"] for p in sweep["points"]] == pytest.approx([11.3, 11.4, 11.45])  # once each
    assert (tmp_path / "p.png").stat().st_size > 0
    for point in sweep["points"]:
        assert point["converged_landing"] == counts_as_landing(point)
        assert len(point["solution"]["controls"]) == SEGMENTS
    best = best_landing(sweep["points"])
    assert best is not None
    assert best["final_mass_fraction"] == max(
        p["final_mass_fraction"] for p in sweep["points"] if p["converged_landing"]
    )
    out = tmp_path / "ref.json"
    assert main([*common, "--write-reference", str(out)]) == 0
    solution = load_direct_solution(out)
    assert solution.final_mass_fraction == pytest.approx(best["final_mass_fraction"], abs=1e-15)
    problem = solution.problem
    units = problem.scenario.units
    _, z = fly_direct_solution(solution, samples_per_segment=20)
    target = problem.target_state(solution.time_of_flight)
    assert np.linalg.norm(z[-1, :3] - target[:3]) * units.length_m < 1e-3
    assert np.linalg.norm(z[-1, 3:6] - target[3:6]) * units.velocity_m_s < 1e-5
    assert z[-1, 6] == pytest.approx(solution.final_mass_fraction, abs=1e-9)
    assert solution.reflown_check["event_converged"]


def test_working_set_of_altitude_points_gives_the_same_landing(coarse):
    """Only the points within 200 m of the bound as SLSQP constraints (most are kilometres up):
    the same solution as with all of them, and the violation still measured at every point."""
    report, _ = coarse
    from spacegc_envs.expert.direct import constrained_landing

    few, _ = constrained_landing(
        "67p", segments=SEGMENTS, nodes=NODES, checks=CHECKS, fine=20, active_margin_m=200.0
    )
    assert few["feasible"] and few["converged_landing"]
    assert 0 < few["active_points"] < SEGMENTS * CHECKS - 1
    assert few["final_mass_fraction"] == pytest.approx(report["final_mass_fraction"], abs=1e-8)
    assert few["min_altitude_at_constraint_points_m"] >= few["event_level_m"] - 1e-4
    with pytest.raises(ValueError, match=r"active_margin_m.*-1"):
        constrained_landing("67p", segments=SEGMENTS, nodes=NODES, active_margin_m=-1.0)
