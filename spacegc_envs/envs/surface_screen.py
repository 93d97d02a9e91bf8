"""Screening of near-surface Taylor steps: proof that a step stays above the surface event.

The landings' near-surface stage carries the surface network as a heyoka event, and heyoka
computes the event's Taylor expansion through the whole network at every Taylor step: on Psyche
in zero-order hold about 40 us of a 43 us step, on 67P (a network eight times larger) more. Most
near-surface steps end far from the surface, so the environment takes each one first in a twin
integrator without the surface event (the stage's other events, the same equations, tolerance
and compact mode), and keeps it when :meth:`SurfaceScreen.clears` proves from the step's Taylor
polynomial that the altitude stays above the event's level all along it. A step that is not
cleared (the landing step, steps within a few step lengths of the surface, a step that ends on
one of the twin's events) is taken again from its start by the stage's integrator with the
surface event, which locates the landing as before.

Not bit for bit the unscreened episode: heyoka sizes a step on the Taylor coefficients of the
event functions as well as of the state, so near the surface, where the network varies faster
than the trajectory, the integrator with the event can take a shorter step than the twin. Both
are heyoka's machine-epsilon steps; the episodes agree to rounding with the same outcomes
(tests/test_surface_screen.py; docs/step_cost.md). Screened episodes are deterministic, and
``integrator_surface_screening=False`` gives the unscreened ones.

The proof: the altitude is Lipschitz with the rigorous constant ``L`` of
:meth:`~spacegc_envs.bodies.surface_model.SurfaceModel.gradient_bound`, and on ``[0, h]`` the
position polynomial ``x(tau) = sum_k c_k tau^k`` moves at most at ``V = |(sum_k k |c_k|
h^(k-1))_xyz|``. Every time in the step is within ``h / (2K)`` of one of the ``K + 1`` samples
``tau_j = j h / K``, so the altitude stays above the level if every sample's excess over it is
above ``L V h / (2K)`` plus a margin (``1e-8`` mean radii, for the rounding of the evaluations).
One compiled heyoka function evaluates the polynomial and the altitude at all samples of all
steps, in SIMD lanes.
"""

from __future__ import annotations

import heyoka as hy
import numpy as np

# Sample intervals per Taylor step. On Psyche with random actions (509 near-surface steps),
# cleared: 84 % at 4 intervals, 86 % at 8, 90 % at 16, 93 % at 32; the rest are the landing steps
# and steps within a few step lengths of the surface.
SCREEN_INTERVALS = 15
# Altitude margin in mean radii (Psyche: 1.1 mm; 67P: 16 um).
SCREEN_MARGIN = 1e-8
COMPACT = True


class SurfaceScreen:
    """Clears Taylor steps that stay above the surface event's level (see the module doc).

    ``model``: the :class:`~spacegc_envs.bodies.surface_model.SurfaceModel`; ``level_m``: the
    event's altitude; ``length_m``: the integrator's length unit (its positions and Taylor
    coefficients are non-dimensional); ``intervals``: ``K``."""

    def __init__(self, model, level_m: float, length_m: float, intervals: int = SCREEN_INTERVALS):
        if not isinstance(intervals, int) or intervals < 1:
            raise ValueError(f"intervals must be a positive int, got {intervals!r}")
        self.model, self.level_m, self.length_m = model, float(level_m), float(length_m)
        self.lipschitz = float(model.gradient_bound())
        self.margin_m = SCREEN_MARGIN * model.mean_radius_m
        self.intervals = intervals
        self._fractions = np.linspace(0.0, 1.0, intervals + 1)
        # Compiled at the first screening of a Taylor order (about a second), not when an
        # environment is made; not pickled.
        self._functions: dict[int, object] = {}

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_functions": {}}

    def _function(self, order: int):
        """cfunc of one sample: inputs the 3 (order + 1) position coefficients (x's first),
        parameters (tau, h); output the altitude's excess over the level less the reach
        ``L V h / (2K)`` and the margin: positive at every sample clears the step."""
        function = self._functions.get(order)
        if function is None:
            n = order + 1
            c = hy.make_vars(*[f"c_{d}_{k}" for d in "xyz" for k in range(n)])
            tau, h = hy.par[0], hy.par[1]
            position, speed = [], []
            for d in range(3):
                coefficients = c[d * n : (d + 1) * n]
                value = coefficients[-1]
                for coefficient in reversed(coefficients[:-1]):
                    value = value * tau + coefficient
                position.append(self.length_m * value)
                # sum_k k |c_k| h^(k-1), by Horner in h; |c| as sqrt(c^2).
                bound = order * hy.sqrt(coefficients[-1] * coefficients[-1])
                for k in range(order - 1, 0, -1):
                    bound = bound * h + k * hy.sqrt(coefficients[k] * coefficients[k])
                speed.append(bound)
            reach = (
                self.lipschitz
                * self.length_m
                * hy.sqrt(hy.sum([s * s for s in speed]))
                * h
                / (2 * self.intervals)
            )
            excess = self.model.altitude_expression(*position) - self.level_m
            function = hy.cfunc([excess - reach - self.margin_m], list(c), compact_mode=COMPACT)
            self._functions[order] = function
        return function

    def clears(self, tc: np.ndarray, h: np.ndarray | float) -> np.ndarray | bool:
        """Whether each step stays above the level: ``tc`` the integrator's Taylor coefficients,
        (variables, order + 1) for one step or (variables, order + 1, columns) for a batch's;
        ``h`` the steps' lengths (non-dimensional; a float or one per column)."""
        order = tc.shape[1] - 1
        function = self._function(order)
        samples = self.intervals + 1
        if tc.ndim == 2:
            inputs = np.empty((3 * (order + 1), samples))
            inputs[:] = tc[:3].reshape(-1, 1)
            pars = np.empty((2, samples))
            np.multiply(self._fractions, h, out=pars[0])
            pars[1] = h
            # NaN compares False: not cleared.
            return bool((function(inputs, pars=pars) > 0.0).all())
        columns = tc.shape[2]
        h = np.asarray(h, dtype=float)
        inputs = np.repeat(tc[:3].reshape(3 * (order + 1), columns), samples, axis=1)
        pars = np.empty((2, columns * samples))
        pars[0] = np.multiply.outer(h, self._fractions).ravel()
        pars[1] = np.repeat(h, samples)
        margins = function(inputs, pars=pars).reshape(columns, samples)
        return (margins > 0.0).all(axis=1)
