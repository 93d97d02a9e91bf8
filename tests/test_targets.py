"""The moving Earth-Mars target: its numbers and its event expression, against an integration."""

from __future__ import annotations

import heyoka as hy
import numpy as np
import pytest

from spacegc_envs.scenarios import DAY_S, EARTH_MARS
from spacegc_envs.targets import FixedTarget, KeplerTarget, make_target

UNITS = EARTH_MARS.units
MARS_R0 = np.array(EARTH_MARS.target_position_m) / UNITS.length_m
MARS_V0 = np.array(EARTH_MARS.target_velocity_m_s) / UNITS.velocity_m_s


def integrated_mars(times):
    """Mars by a Taylor integration of the two-body problem (mu = 1), independent of elements."""
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    r3 = hy.sum([x * x, y * y, z * z]) ** -1.5
    ta = hy.taylor_adaptive(
        [(x, vx), (y, vy), (z, vz), (vx, -x * r3), (vy, -y * r3), (vz, -z * r3)],
        [*MARS_R0, *MARS_V0],
    )
    _, _, _, _, _, states = ta.propagate_grid(np.asarray(times, dtype=float))
    return states


def test_kepler_target_matches_two_body_integration_over_a_mars_year():
    times = np.linspace(0.0, 700 * DAY_S / UNITS.time_s, 37)
    target = KeplerTarget(MARS_R0, MARS_V0)
    reference = integrated_mars(times)
    for t, expected in zip(times, reference, strict=True):
        r, v = target.state_at(t)
        np.testing.assert_allclose(r, expected[:3], rtol=0, atol=2e-14)
        np.testing.assert_allclose(v, expected[3:], rtol=0, atol=2e-14)


def test_event_expression_equals_numeric_state():
    target = KeplerTarget(MARS_R0, MARS_V0)
    t_var = hy.make_vars("t")
    expressions = target.position_expression(t_var)
    evaluate = hy.cfunc(list(expressions), [t_var])
    for t in np.linspace(-3.0, 12.0, 31):
        np.testing.assert_allclose(evaluate([t]), target.state_at(t)[0], rtol=0, atol=1e-14)


def test_fixed_target_does_not_move():
    target = make_target("fixed", [1.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert isinstance(target, FixedTarget)
    np.testing.assert_array_equal(target.state_at(123.0)[0], [1.3, 0.0, 0.0])


def test_kepler_target_refuses_non_elliptic_orbits_and_unknown_motion():
    with pytest.raises(ValueError, match="ellipse"):
        KeplerTarget([1.0, 0.0, 0.0], [0.0, 1.5, 0.0])  # hyperbolic
    with pytest.raises(ValueError, match="unknown target motion"):
        make_target("spiral", [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


@pytest.mark.parametrize("motion", ["kepler", "fixed"])
def test_states_at_many_equals_state_at_bit_for_bit(motion):
    target = make_target(motion, MARS_R0, MARS_V0)
    times = np.concatenate([np.linspace(-40.0, 40.0, 57), [0.0, 1e-9, np.pi]])
    positions, velocities = target.states_at_many(times)
    assert positions.shape == velocities.shape == (times.size, 3)
    for t, r_many, v_many in zip(times, positions, velocities, strict=True):
        r, v = target.state_at(float(t))
        np.testing.assert_array_equal(r_many, r)
        np.testing.assert_array_equal(v_many, v)
