"""The expert's natural-parameter continuation loop, on a stand-in solver."""

import itertools
from types import SimpleNamespace

import pytest

from spacegc_envs.expert.continuation import ContinuationStalled, continue_in


def recording_solver(fails_beyond=None):
    """A solver that succeeds unless the value passes ``fails_beyond``; its costates are the
    value solved, so the guess each call receives shows where the walk came from."""
    calls = []

    def solve(value, guess):
        ok = fails_beyond is None or value <= fails_beyond
        calls.append((value, guess, ok))
        return SimpleNamespace(success=ok, costates0=value)

    return solve, calls


def test_the_walk_lands_on_the_end_and_starts_each_solve_from_the_last_success():
    solve, calls = recording_solver()
    reached, result = continue_in(solve, "initial", 0.0, 1.0, 0.25, 1e-3, growth=1.5)
    assert reached == 1.0 and result.costates0 == 1.0
    # Steps 0.25, 0.375, then the last one shortened to land on 1.
    assert [value for value, _, _ in calls] == [0.25, 0.625, 1.0]
    assert [guess for _, guess, _ in calls] == ["initial", 0.25, 0.625]


def test_a_failure_halves_the_step_until_it_stalls_naming_where():
    solve, calls = recording_solver(fails_beyond=0.75)
    with pytest.raises(
        ContinuationStalled, match=r"continuation in x stalled at 0\.75 on the way to 2"
    ):
        continue_in(solve, None, 0.0, 2.0, 0.25, 0.05, what="x")
    # 0.25, 0.5, 0.75 succeed; 1, 0.875, 0.8125 fail, and the step (0.03125) falls below 0.05.
    assert [value for value, _, _ in calls] == [0.25, 0.5, 0.75, 1.0, 0.875, 0.8125]
    assert [ok for _, _, ok in calls] == [True] * 3 + [False] * 3
    # After a failure the guess is still the last success's.
    assert [guess for _, guess, _ in calls][3:] == [0.75] * 3


def test_a_walk_downwards_lands_on_its_end():
    solve, calls = recording_solver()
    reached, _ = continue_in(solve, None, 1.0, 0.8, 0.05, 1e-3)
    assert reached == 0.8
    values = [value for value, _, _ in calls]
    assert values[-1] == 0.8 and len(values) == 4
    assert all(later < earlier for earlier, later in itertools.pairwise(values))


def test_nothing_to_walk_returns_no_result():
    solve, calls = recording_solver()
    assert continue_in(solve, None, 0.5, 0.5, 0.1, 1e-3) == (0.5, None)
    assert continue_in(solve, None, 0.5, 0.5 + 1e-16, 0.1, 1e-3, close_enough=1e-15) == (0.5, None)
    assert calls == []


def test_a_caller_may_judge_the_results_and_carry_more_than_the_costates():
    # The result at 0.75 is refused (as relabelling refuses a non-positive duration): the step
    # halves there and the walk goes on; the guess carries (costates, value) pairs.
    solve, calls = recording_solver()
    reached, result = continue_in(
        solve,
        ("start", 0.0),
        0.0,
        1.0,
        0.75,
        0.1,
        growth=2.0,
        accepted=lambda r: r.success and r.costates0 != 0.75,
        next_guess=lambda r: (r.costates0, r.costates0),
    )
    assert reached == 1.0 and result.costates0 == 1.0
    assert [value for value, _, _ in calls] == [0.75, 0.375, 1.0]
    assert [guess for _, guess, _ in calls] == [("start", 0.0), ("start", 0.0), (0.375, 0.375)]
