"""Natural-parameter continuation of an extremal: the loop that the expert's variants share.

A variant of a solved problem (another initial mass, a weaker engine, an aim point inside the
event sphere) is reached by walking one scalar of the problem from the solved value to the
wanted one, each shooting solve started from the last one's costates; expert relabelling
(``baselines/dagger.py``) walks the start state from a known extremal point to a visited one the
same way. Each caller keeps its own schedule (first step, growth after a success, smallest step)
because the BGOE datasets and relabelled examples made through them are reproduced bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any


class ContinuationStalled(RuntimeError):
    """The step fell below its smallest size before the walk reached its end."""


def continue_in(
    solve: Callable[[float, Any], Any],
    guess: Any,
    start: float,
    end: float,
    step: float,
    min_step: float,
    growth: float = 1.0,
    close_enough: float = 0.0,
    what: str = "the parameter",
    accepted: Callable[[Any], bool] = lambda attempt: attempt.success,
    next_guess: Callable[[Any], Any] = lambda attempt: attempt.costates0,
):
    """Walk from ``start`` to ``end`` in steps of ``step`` (the last one shortened to land on
    ``end``), calling ``solve(value, guess)`` at each: ``accepted(result)`` (by default its
    ``success``) decides, and ``next_guess`` of an accepted result (by default its
    ``costates0``) is the next guess. The step grows by ``growth`` after a success and halves
    after a failure; below ``min_step`` a :class:`ContinuationStalled` names where it stalled.
    Stops within ``close_enough`` of ``end``. Returns ``(reached, result)``, the last value
    solved and its result (``None`` if no step was needed)."""
    done, result = start, None
    while abs(end - done) > close_enough:
        trial = end if abs(end - done) <= step else done + math.copysign(step, end - done)
        attempt = solve(trial, guess)
        if accepted(attempt):
            done, guess, result = trial, next_guess(attempt), attempt
            step *= growth
        else:
            step /= 2.0
            if step < min_step:
                raise ContinuationStalled(
                    f"continuation in {what} stalled at {done!r} on the way to {end!r}"
                )
    return done, result
