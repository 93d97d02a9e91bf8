"""How an action becomes the control inside the integrator: one class per control mode.

==============  ==========================================================================
mode            what one step does with the action a_i, taken at the state x_i
==============  ==========================================================================
``zoh``         holds the control of a_i constant over the step (zero-order hold)
``integrated``  integrates the G&CNET u_NN(x(t)) inside the equations of motion and holds only
                the exploration perturbation a_i - u_NN(x_i) (the paper's Eq. "IntegrateRHS"),
                so the control is continuous in the step and a deterministic policy
                (a_i = u_NN(x_i)) flies the pure network
``impulsive``   applies a_i as an impulse at the start of the step, bounded by T_max dt / m
                (Sims-Flanagan-like, as in Zavoli and Federici's Earth-Mars problem), then coasts
==============  ==========================================================================

The action's meaning is the same in every mode (see :mod:`spacegc_envs.control`). Each mode gives
the integrator its control expressions once, at construction, and sets runtime parameters (and,
for impulses, the state) at each step: the integrator is compiled once per environment.

Actuator faults (:meth:`ControlMode.set_actuator_error`) act in every mode: an outage sets the
engine factor to 0; a thrust-execution error adds a relative vector to the thrust direction.
"""

from __future__ import annotations

import functools
import math

import heyoka as hy
import numpy as np

from spacegc_envs import control
from spacegc_envs.dynamics import NonDimensionalConstants, state_variables
from spacegc_envs.gcnet import GCNet, flat_parameters


class ControlMode:
    """Base class: the control expressions and the per-step parameter updates of one mode."""

    name: str = ""
    # The integrator tolerance when the environment is given none (None: heyoka's, machine eps).
    default_tolerance: float | None = None

    def __init__(self, constants: NonDimensionalConstants, fuel_optimal: bool) -> None:
        self.constants = constants
        self.fuel_optimal = fuel_optimal
        self.action_dim = 4 if fuel_optimal else 3
        self.engine_on = True
        self.thrust_error = (0.0, 0.0, 0.0)
        # Whether an actuator fault is set (the batched vector env's array path has none).
        self.faulted = False

    def expressions(self):
        """``(throttle, (ux, uy, uz))`` heyoka expressions for the equations of motion."""
        raise NotImplementedError

    def parameter_count(self) -> int:
        raise NotImplementedError

    def bind(self, integrator) -> None:
        """Keep the integrator's parameter and state views (called once, after compiling)."""
        self.bind_views(integrator)

    def bind_views(self, integrator) -> None:
        """Point the parameter and state views at ``integrator``'s buffers, as they are."""
        self.pars = integrator.pars
        self.state = integrator.state
        self.integrator = integrator

    def __getstate__(self) -> dict:
        # Views of an integrator's buffers: rebound by the environment that owns the copy.
        return {k: v for k, v in self.__dict__.items() if k not in ("pars", "state", "integrator")}

    def rebind(self, integrator) -> None:
        """Move to another integrator of the same system (an event stage), parameters included."""
        integrator.pars[:] = self.pars
        self.pars = integrator.pars
        self.state = integrator.state
        self.integrator = integrator

    def apply(self, action: np.ndarray, step_duration: float, pre_activation=None) -> None:
        """Set the integrator up for one step of ``action`` taken at the current state
        (``pre_activation``: see :meth:`IntegratedPolicy.apply`; other modes ignore it)."""
        raise NotImplementedError

    def set_actuator_error(self, engine_on: bool, thrust_error: tuple[float, float, float]) -> None:
        self.engine_on = engine_on
        self.thrust_error = thrust_error
        self.faulted = not engine_on or any(c != 0.0 for c in thrust_error)


class ZeroOrderHold(ControlMode):
    """Parameters ``[throttle, ux, uy, uz]`` held for the step."""

    name = "zoh"

    def expressions(self):
        return hy.par[0], (hy.par[1], hy.par[2], hy.par[3])

    def parameter_count(self) -> int:
        return 4

    def apply(self, action, step_duration, pre_activation=None) -> None:
        throttle, (ux, uy, uz) = control.action_to_control(action, self.fuel_optimal)
        pars = self.pars
        if throttle == 0.0 or not self.engine_on:
            pars[0] = 0.0
            pars[1], pars[2], pars[3] = 1.0, 0.0, 0.0
            return
        ex, ey, ez = self.thrust_error
        pars[0] = throttle
        pars[1], pars[2], pars[3] = ux + ex, uy + ey, uz + ez


class IntegratedPolicy(ControlMode):
    """The network in the right-hand side; parameters ``[delta (n_a), engine, error (3), weights]``.

    The held perturbation lives in the network's pre-activation space: the control is
    ``tanh(z(x) + delta)`` mapped as an action, with ``delta = atanh(a_i) - z(x_i)``. At x_i it
    equals a_i exactly; everywhere it stays inside the action box, so the throttle is in
    (0, 1) and the direction a unit vector at every instant, and the right-hand side stays smooth
    (no clipping). Actions are first pulled inside [-1 + 1e-9, 1 - 1e-9] so atanh is finite.

    A clock network (``network.time_input``, see :mod:`spacegc_envs.gcnet`) takes heyoka's
    ``hy.time`` as its last input: the integrator's time is the episode's non-dimensional time of
    flight, so the network sees the same clock inside the dynamics as in zero-order hold.
    """

    name = "integrated"
    ACTION_MARGIN = 1e-9
    # Heyoka's Taylor order follows the tolerance (20 at machine eps, 15 at 1e-12), and with a
    # network in the right-hand side each order costs thousands of operations. Measured over
    # whole episodes (benchmarks/integrated_speed.py), 1e-12 takes 24-43 % less time per step than
    # machine eps and its states differ from eps's by at most 7.6e-12 (GTOC11), 1.1e-12
    # (Earth-Mars), 0 (Psyche: bit for bit) and 3.6e-10 (67P) relative: far below the float32
    # observations (6e-8) and any physical tolerance (a 67P episode: under a micrometre).
    default_tolerance = 1e-12

    def __init__(self, constants, fuel_optimal, network: GCNet | None, network_parameters) -> None:
        super().__init__(constants, fuel_optimal)
        n_inputs = constants.dimension
        if network is None:
            network = GCNet.for_rl(n_inputs, self.action_dim)
        if (network.n_state_inputs, network.n_outputs) != (n_inputs, self.action_dim):
            clock = " and the clock" if network.time_input else ""
            raise ValueError(
                f"the network maps {network.n_state_inputs} state inputs{clock} to "
                f"{network.n_outputs} outputs; this environment needs {n_inputs} -> "
                f"{self.action_dim}"
            )
        if network.output_activation != "tanh":
            raise ValueError("integrated mode needs a network with a tanh output (the action box)")
        self.network = network
        self._weights_offset = self.action_dim + 4
        self._initial_weights = network.validate_parameters(
            network.initial_parameters()
            if network_parameters is None
            else flat_parameters(network_parameters)
        )

    def expressions(self):
        net, n_a = self.network, self.action_dim
        z = net.heyoka_outputs(
            _network_inputs(net, self.constants.dimension),
            self._weights_offset,
            pre_activation=True,
        )
        outputs = [hy.tanh(z[k] + hy.par[k]) for k in range(n_a)]
        throttle, direction = control.control_expressions(outputs, self.fuel_optimal)
        engine = hy.par[n_a]
        error = (hy.par[n_a + 1], hy.par[n_a + 2], hy.par[n_a + 3])
        return engine * throttle, tuple(d + e for d, e in zip(direction, error, strict=True))

    def parameter_count(self) -> int:
        return self._weights_offset + self.network.n_parameters

    def bind(self, integrator) -> None:
        super().bind(integrator)
        self._z_function = self.pre_activation_function(1)
        self._z_buffer = np.empty(self.action_dim)
        self.set_network_parameters(self._initial_weights)

    def set_network_parameters(self, flat) -> None:
        weights = self.network.validate_parameters(flat_parameters(flat))
        self.pars[self._weights_offset :] = weights
        # The per-step mean uses the same numbers as the integrator: a copy split into layers.
        self._layers = self.network.unflatten(weights.copy())

    def network_parameters(self) -> np.ndarray:
        return np.array(self.pars[self._weights_offset :])

    def mean_action(self, observation_state: np.ndarray, time: float | None = None) -> np.ndarray:
        """The network's action (mean) at a non-dimensional state (and, for a clock network,
        non-dimensional time of flight)."""
        inputs = self.network.inputs(observation_state, time)
        return self.network.numpy_forward_layers(inputs, self._layers)

    def pre_activation_function(self, batch_size: int):
        """A compiled heyoka function of the network's pre-activations z(x) for ``batch_size``
        states at once, with this mode's parameter layout: call it as
        ``f(states (dimension, batch_size), pars=pars, outputs=z)`` with an integrator's ``pars``
        (and ``time=t``, the states' times, for a clock network)."""
        return _pre_activation_cfunc(
            self.network, self.constants.dimension, self._weights_offset, batch_size
        )

    def apply(self, action, step_duration, pre_activation=None) -> None:
        """Hold the perturbation of ``action``; ``pre_activation`` is z at the current state (a
        list) when the caller has already computed it (the batched vector env), else computed here."""
        n_a = self.action_dim
        if pre_activation is None:
            # The compiled function (5 us) rather than numpy (8 us): the step's fixed cost.
            clock = {"time": self.integrator.time} if self.network.time_input else {}
            self._z_function(
                np.ascontiguousarray(self.state),
                pars=np.ascontiguousarray(self.pars),
                outputs=self._z_buffer,
                **clock,
            )
            z = self._z_buffer.tolist()
        else:
            z = pre_activation
        # A zero direction needs no special case: the coast rule fades the thrust out smoothly
        # (spacegc_envs.control), as in zero-order hold.
        values = control.checked_action_values(action)
        bound = 1.0 - self.ACTION_MARGIN
        pars = self.pars
        for k in range(n_a):
            pars[k] = math.atanh(min(max(values[k], -bound), bound)) - z[k]
        pars[n_a] = 1.0 if self.engine_on else 0.0
        pars[n_a + 1], pars[n_a + 2], pars[n_a + 3] = self.thrust_error


@functools.lru_cache(maxsize=32)
def _pre_activation_cfunc(network: GCNet, dimension: int, offset: int, batch_size: int):
    # Stateless once compiled, so one per architecture and size serves every environment.
    z = network.heyoka_outputs(_network_inputs(network, dimension), offset, pre_activation=True)
    return hy.cfunc(z, state_variables(dimension), compact_mode=True, batch_size=batch_size)


def _network_inputs(network: GCNet, dimension: int) -> list:
    """The network's input expressions: the state variables, and ``hy.time`` for a clock net."""
    inputs = list(state_variables(dimension))
    return [*inputs, hy.time] if network.time_input else inputs


class Impulsive(ControlMode):
    """An impulse of up to T_max dt / m along the action's direction at the step's start, then a coast."""

    name = "impulsive"

    def expressions(self):
        return hy.expression(0.0), (hy.expression(1.0), hy.expression(0.0), hy.expression(0.0))

    def parameter_count(self) -> int:
        return 0

    def apply(self, action, step_duration, pre_activation=None) -> None:
        throttle, (ux, uy, uz) = control.action_to_control(action, self.fuel_optimal)
        if throttle == 0.0 or not self.engine_on:
            return
        c, state = self.constants, self.state
        mass = state[6] if c.mass_flow is not None else 1.0
        # The delta-v the engine could deliver over the step at the current mass.
        delta_v = throttle * c.thrust_acceleration * step_duration / mass
        ex, ey, ez = self.thrust_error
        state[3] += delta_v * (ux + ex)
        state[4] += delta_v * (uy + ey)
        state[5] += delta_v * (uz + ez)
        if c.mass_flow is not None:
            exhaust_velocity = c.thrust_acceleration / c.mass_flow
            state[6] = mass * math.exp(-delta_v / exhaust_velocity)


def make_control_mode(
    name: str,
    constants: NonDimensionalConstants,
    fuel_optimal: bool,
    network: GCNet | None = None,
    network_parameters=None,
) -> ControlMode:
    if name == "zoh":
        mode: ControlMode = ZeroOrderHold(constants, fuel_optimal)
    elif name == "integrated":
        return IntegratedPolicy(constants, fuel_optimal, network, network_parameters)
    elif name == "impulsive":
        mode = Impulsive(constants, fuel_optimal)
    else:
        raise ValueError(
            f"control_mode {name!r} is unknown; use one of ('zoh', 'integrated', 'impulsive')"
        )
    if network is not None or network_parameters is not None:
        raise ValueError(
            f"network and network_parameters apply to control_mode='integrated' only, not {name!r}"
        )
    return mode
