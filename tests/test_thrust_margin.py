"""spacegc_envs.expert.thrust_margin: the extremal planned for a fraction of the maximum thrust.

Checked as an extremal of the weaker engine's problem (the boundary conditions read off its own
propagation, the Hamiltonian constant along it), against the nominal it was continued from (same
start, time of flight and target, more propellant, the same burn-coast-burn shape), and as the
BGOE generator's nominal (the dataset is made with the weaker engine and says so).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from spacegc_envs.expert.bgoe import Bundle, Generator, generate, load_arrays
from spacegc_envs.expert.solutions import SolutionFileError, load_solution, propagate_solution
from spacegc_envs.expert.thrust_margin import with_thrust_margin

FRACTION = 0.9


@pytest.fixture(scope="module")
def nominal():
    return load_solution("psyche")


@pytest.fixture(scope="module")
def margin(nominal):
    return with_thrust_margin(nominal, FRACTION)


def test_the_margin_extremal_lands_at_the_target_with_the_weaker_engine(nominal, margin):
    problem = margin.problem
    assert margin.thrust_fraction == FRACTION
    assert problem.constants.thrust_acceleration == pytest.approx(
        FRACTION * nominal.problem.constants.thrust_acceleration, rel=1e-15
    )
    assert problem.constants.mass_flow == pytest.approx(
        FRACTION * nominal.problem.constants.mass_flow, rel=1e-15
    )
    t, z = propagate_solution(margin, 2001)
    assert t[-1] == nominal.time_of_flight
    np.testing.assert_array_equal(z[0, :7], nominal.initial_state)
    np.testing.assert_allclose(z[-1, :6], nominal.final_target(), rtol=0, atol=1e-9)
    assert abs(z[-1, 13]) < 1e-9  # l_m(tf) = 0: free final mass
    # The body-fixed problem is autonomous: H is constant along an extremal.
    h = problem.evaluate(z, margin.epsilon)["hamiltonian"]
    assert np.ptp(h) < 1e-8 * np.abs(h).max()


def test_the_margin_costs_propellant_and_keeps_the_burns_full(nominal, margin):
    # Measured: m_f/m0 0.943090 planned at 0.9 T_max against the nominal's 0.944064.
    assert nominal.final_mass_fraction - 2e-3 < margin.final_mass_fraction
    assert margin.final_mass_fraction < nominal.final_mass_fraction - 5e-4
    _, z = propagate_solution(margin, 2001)
    throttle = margin.problem.evaluate(z, margin.epsilon)["throttle"]
    # Still bang-bang at the planned engine's full throttle: what the network learns to command.
    assert throttle.max() > 0.999 and throttle.min() < 1e-3
    assert np.mean(throttle > 0.5) > np.mean(
        nominal.problem.evaluate(propagate_solution(nominal, 2001)[1], nominal.epsilon)["throttle"]
        > 0.5
    )


def test_the_thrust_fraction_travels_with_the_solution_file(margin, tmp_path):
    loaded = load_solution(margin.save(tmp_path / "margin.json"))
    assert loaded.thrust_fraction == FRACTION
    assert loaded.problem.constants == margin.problem.constants
    assert load_solution("psyche").thrust_fraction == 1.0
    record = json.loads((tmp_path / "margin.json").read_text())
    for bad in (0.0, 1.5, float("nan")):
        (tmp_path / "bad.json").write_text(json.dumps({**record, "thrust_fraction": bad}))
        with pytest.raises(SolutionFileError, match="thrust_fraction"):
            load_solution(tmp_path / "bad.json")


def test_a_generator_keeps_to_its_engine(margin):
    with pytest.raises(ValueError, match="T_max"):
        Generator(margin, batch_size=4).about(load_solution("psyche"))


def test_the_bgoe_dataset_about_the_margin_is_made_with_the_weaker_engine(margin, tmp_path):
    manifest = generate(
        margin, tmp_path, bundles=(Bundle(1e-4, 1.0, 8),), seed=0, progress=False, samples=20
    )
    assert manifest["thrust_fraction"] == FRACTION
    arrays = load_arrays(tmp_path)
    np.testing.assert_allclose(
        arrays["final_state"][:, :6], np.tile(margin.final_target(), (8, 1)), rtol=0, atol=1e-9
    )
    # Each trajectory's final state and costates, integrated back over its time of flight with
    # the weaker engine, give its start (to the BGOE integrator's tolerance); with the
    # scenario's own engine they do not.
    nominal = load_solution("psyche")
    for solution, expect_match in ((margin, True), (nominal, False)):
        problem = solution.problem
        ta = problem.integrator()
        ta.pars[0] = margin.epsilon
        misses = []
        for k in range(3):
            ta.time = arrays["time_of_flight"][k]
            ta.state[:] = np.concatenate([arrays["final_state"][k], arrays["final_costates"][k]])
            ta.propagate_until(0.0)
            misses.append(np.abs(ta.state[:7] - arrays["initial_state"][k]).max())
        assert (max(misses) < 1e-7) if expect_match else (min(misses) > 1e-4), misses


@pytest.mark.parametrize("fraction", [0.0, -0.5, 1.5, float("nan"), "0.9"])
def test_a_thrust_fraction_outside_0_1_is_refused(nominal, fraction):
    with pytest.raises(ValueError, match="fraction"):
        with_thrust_margin(nominal, fraction)


def test_a_margin_is_for_the_mass_cases_and_is_not_stacked(nominal, margin):
    assert with_thrust_margin(nominal, 1.0) is nominal
    with pytest.raises(ValueError, match="time-optimal"):
        with_thrust_margin(load_solution("gtoc11"), 0.9)
    with pytest.raises(ValueError, match="already planned"):
        with_thrust_margin(margin, 0.8)
