"""Screening of near-surface Taylor steps: proof that a step stays above the surface event.

The landings' near-surface stage carries the surface network as a heyoka event, and heyoka
computes the event's Taylor expansion through the whole network at every Taylor step: in
zero-order hold a step costs 43 us with it and 3 us without on Psyche, 3,220 us and 10 us on 67P
(whose network is eight times larger). Most near-surface steps end far from the surface, so the
environment takes each one first in a twin integrator without the surface event (the stage's
other events, the same equations, tolerance and compact mode), and keeps it when :meth:`SurfaceScreen.clears` proves from the step's Taylor
polynomial that the altitude stays above the event's level all along it. A step that is not
cleared (the landing step, steps within a few step lengths of the surface, a step that ends on
one of the twin's events) is taken again from its start by the stage's integrator with the
surface event, which locates the landing as before.

Not bit for bit the unscreened episode: heyoka sizes a step on the Taylor coefficients of the
event functions as well as of the state, so near the surface, where the network varies faster
than the trajectory, the integrator with the event can take a shorter step than the twin. Both
are heyoka's machine-epsilon steps; the episodes agree to rounding with the same outcomes
(tests/test_surface_screen.py; docs/step_cost.md: the protocol's 1,200 landing episodes in
zero-order hold are the same bit for bit; 2,000 random Psyche flights differ in 41, by at most
4e-15). Screened episodes are deterministic, and
``integrator_surface_screening=False`` gives the unscreened ones.

The proof: the altitude is Lipschitz with the rigorous constant ``L`` of
:meth:`~spacegc_envs.bodies.surface_model.SurfaceModel.gradient_bound`, and on ``[0, h]`` the
position polynomial ``x(tau) = sum_k c_k tau^k`` moves at most at ``V = |(sum_k k |c_k|
h^(k-1))_xyz|``. Every time in the step is within ``h / (2K)`` of one of the ``K + 1`` samples
``tau_j = j h / K``, so the altitude stays above the level if every sample's excess over it is
above ``L V h / (2K)`` plus a margin (``1e-8`` mean radii, for the rounding of the evaluations).
One compiled heyoka function evaluates the polynomial and the altitude at all samples of all
steps, in SIMD lanes. A step whose ``K + 1 = 16`` samples are all above the level, but not all by
the reach, gets a second pass with ``K = 63``: on 67P (``L`` = 34, steps of up to 1,116 s) the
first pass alone leaves most descending steps to the event integrator.
"""

from __future__ import annotations

import heyoka as hy
import numpy as np

# Sample intervals per Taylor step, first and second pass. On Psyche with random actions (509
# near-surface steps), cleared: 84 % at 4 intervals, 86 % at 8, 90 % at 16, 93 % at 32; the rest
# are the landing steps and steps within a few step lengths of the surface. 16 samples fill two
# AVX-512 vectors. The second pass, four times finer, is for steps whose samples are all above
# the level but not by the first pass's reach: long steps over 67P, whose bound is 34.
SCREEN_INTERVALS = 15
REFINED_INTERVALS = 63
# Altitude margin in mean radii (Psyche: 1.1 mm; 67P: 16 um).
SCREEN_MARGIN = 1e-8


class SurfaceScreen:
    """Clears Taylor steps that stay above the surface event's level (see the module doc).

    ``model``: the :class:`~spacegc_envs.bodies.surface_model.SurfaceModel`; ``level_m``: the
    event's altitude; ``length_m``: the integrator's length unit (its positions and Taylor
    coefficients are non-dimensional); ``intervals``: ``K`` of the first pass, ``refined`` of
    the second (0: none)."""

    def __init__(
        self,
        model,
        level_m: float,
        length_m: float,
        intervals: int = SCREEN_INTERVALS,
        refined: int = REFINED_INTERVALS,
    ):
        for name, value, least in (("intervals", intervals, 1), ("refined", refined, 0)):
            if not isinstance(value, int) or value < least:
                raise ValueError(f"{name} must be an int >= {least}, got {value!r}")
        self.model, self.level_m, self.length_m = model, float(level_m), float(length_m)
        self.lipschitz = float(model.gradient_bound())
        self.margin_m = SCREEN_MARGIN * model.mean_radius_m
        self.intervals, self.refined = intervals, refined
        self._fractions = {k: np.linspace(0.0, 1.0, k + 1) for k in (intervals, refined) if k}
        # Compiled at the first screening of a Taylor order (a fraction of a second), not when
        # an environment is made; not pickled.
        self._functions: dict[int, object] = {}
        self._buffers: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray]] = {}

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_functions": {}, "_buffers": {}}

    def _function(self, order: int):
        """cfunc of one sample: inputs the 3 (order + 1) position coefficients (x's first),
        parameters (tau, h); outputs the altitude's excess over the level less the margin, and
        the step's travel bound ``L V h``: a sample clears its neighbourhood of ``h / (2K)``
        when the first exceeds the second over 2K."""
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
            travel = self.lipschitz * self.length_m * hy.sqrt(hy.sum([v * v for v in speed])) * h
            excess = self.model.altitude_expression(*position) - self.level_m - self.margin_m
            function = hy.cfunc([excess, travel], list(c), compact_mode=True)
            self._functions[order] = function
        return function

    def _buffers_for(self, rows: int, columns: int, intervals: int):
        """The function's (inputs, pars) arrays for ``columns`` steps of ``intervals``, kept
        between calls."""
        key = (rows, columns, intervals)
        buffers = self._buffers.get(key)
        if buffers is None:
            samples = columns * (intervals + 1)
            buffers = (np.empty((rows, samples)), np.empty((2, samples)))
            self._buffers[key] = buffers
        return buffers

    def _margins(self, function, coefficients: np.ndarray, h: np.ndarray, intervals: int):
        """(excess (columns, K + 1), travel / 2K (columns,)) at the samples of ``intervals`` of
        each column, in buffers kept between calls (views: read before the next call).
        ``coefficients``: (3 (order + 1), columns)."""
        rows, columns = coefficients.shape
        samples = intervals + 1
        inputs, pars = self._buffers_for(rows, columns, intervals)
        inputs.reshape(rows, columns, samples)[:] = coefficients[:, :, None]
        np.multiply.outer(h, self._fractions[intervals], out=pars[0].reshape(columns, samples))
        pars[1].reshape(columns, samples)[:] = h[:, None]
        out = function(inputs, pars=pars)
        return out[0].reshape(columns, samples), out[1, ::samples] / (2 * intervals)

    def clears(self, tc: np.ndarray, h: np.ndarray | float) -> np.ndarray | bool:
        """Whether each step stays above the level: ``tc`` the integrator's Taylor coefficients,
        (variables, order + 1) for one step or (variables, order + 1, columns) for a batch's;
        ``h`` the steps' lengths (non-dimensional; a float or one per column)."""
        order = tc.shape[1] - 1
        function = self._function(order)
        coefficients = tc[:3].reshape(3 * (order + 1), -1)
        if tc.ndim == 2:
            return self._clears_one(function, coefficients, float(h))
        h = np.asarray(h, dtype=float)
        excess, reach = self._margins(function, coefficients, h, self.intervals)
        # NaN compares False: not cleared.
        cleared = (excess > reach[:, None]).all(axis=1)
        if self.refined and not cleared.all():
            # Every sample above the level, but not by the reach: look closer.
            closer = ~cleared & (excess > 0.0).all(axis=1)
            if closer.any():
                excess, reach = self._margins(
                    function, coefficients[:, closer], h[closer], self.refined
                )
                cleared[closer] = (excess > reach[:, None]).all(axis=1)
        return cleared

    def _clears_one(self, function, coefficients: np.ndarray, h: float) -> bool:
        """:meth:`clears` of one step (the scalar environment's every near-surface step), in
        fewer numpy calls than the batch path."""
        inputs, pars = self._buffers_for(len(coefficients), 1, self.intervals)
        inputs[:] = coefficients
        np.multiply(self._fractions[self.intervals], h, out=pars[0])
        pars[1] = h
        out = function(inputs, pars=pars)
        excess = out[0]
        # NaN compares False: not cleared.
        if (excess > out[1, 0] / (2 * self.intervals)).all():
            return True
        if not self.refined or not (excess > 0.0).all():
            return False
        excess, reach = self._margins(function, coefficients, np.array([h]), self.refined)
        return bool((excess > reach[:, None]).all())
