"""spacegc_envs.expert.aim_point: the Earth-Mars extremal that stops inside the event sphere.

It is checked as an extremal (the boundary conditions it was solved for, read off its own
propagation; the Hamiltonian constant along it, which the solver does not impose) and against the
nominal it was continued from (same start and time of flight, a slower entry into the sphere).
"""

from __future__ import annotations

import numpy as np
import pytest

from spacegc_envs.expert.aim_point import aim_inside_sphere, sphere_crossing
from spacegc_envs.expert.solutions import load_solution, propagate_solution
from spacegc_envs.scenarios import get_scenario

SCENARIO = get_scenario("earth_mars")
RADIUS = SCENARIO.event.radius_m / SCENARIO.units.length_m


@pytest.fixture(scope="module")
def nominal():
    return load_solution("earth_mars")


@pytest.fixture(scope="module")
def aimed(nominal):
    return aim_inside_sphere(nominal, 0.6)


def test_the_aimed_extremal_ends_at_rest_relative_to_mars_at_the_aim_point(nominal, aimed):
    problem = aimed.problem
    t, z = propagate_solution(aimed, 2001)
    assert t[-1] == nominal.time_of_flight
    np.testing.assert_array_equal(z[0, :7], nominal.initial_state)
    mars = problem.target_state(t[-1])
    relative = z[-1, :6] - mars
    assert np.linalg.norm(relative[:3]) == pytest.approx(0.6 * RADIUS, rel=1e-8)
    assert np.linalg.norm(relative[3:]) < 1e-9 * np.linalg.norm(mars[3:])
    assert abs(z[-1, 13]) < 1e-9  # l_m(tf) = 0: free final mass
    np.testing.assert_allclose(z[-1, :6], aimed.final_target(), rtol=0, atol=1e-9)
    # On the side the nominal comes from.
    _, entry = sphere_crossing(nominal)
    cosine = relative[:3] @ entry[:3] / np.linalg.norm(relative[:3]) / np.linalg.norm(entry[:3])
    assert cosine > 1 - 1e-12
    # The Hamiltonian of the autonomous heliocentric problem is constant along an extremal.
    h = problem.evaluate(z, aimed.epsilon)["hamiltonian"]
    assert np.ptp(h) < 1e-8 * np.abs(h).max()


def test_the_aimed_extremal_enters_the_sphere_slower_and_later(nominal, aimed):
    velocity = SCENARIO.units.velocity_m_s
    t_nominal, nominal_entry = sphere_crossing(nominal)
    t_aimed, aimed_entry = sphere_crossing(aimed)
    # Measured: 943.6 m/s for the nominal, 599.0 m/s aimed 0.6 c_r inside (c_v = 1,000 m/s).
    assert np.linalg.norm(nominal_entry[3:]) * velocity > 900.0
    assert np.linalg.norm(aimed_entry[3:]) * velocity < 650.0
    assert t_nominal < t_aimed < aimed.time_of_flight


def test_the_target_offset_travels_with_the_solution_file(aimed, tmp_path):
    loaded = load_solution(aimed.save(tmp_path / "aimed.json"))
    np.testing.assert_array_equal(loaded.target_offset, aimed.target_offset)
    np.testing.assert_array_equal(loaded.final_target(), aimed.final_target())
    assert load_solution("earth_mars").target_offset is None


@pytest.mark.parametrize("fraction", [0.0, 1.0, -0.2, float("nan"), "0.5"])
def test_an_aim_point_outside_the_open_sphere_is_refused(nominal, fraction):
    with pytest.raises(ValueError, match="fraction"):
        aim_inside_sphere(nominal, fraction)


def test_aim_points_are_for_the_moving_target_and_are_not_stacked(aimed):
    with pytest.raises(ValueError, match="psyche"):
        aim_inside_sphere(load_solution("psyche"), 0.5)
    with pytest.raises(ValueError, match="already aims"):
        aim_inside_sphere(aimed, 0.5)
