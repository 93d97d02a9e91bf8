"""The one environment class: a thrusting spacecraft flown to a target, for any :class:`Scenario`.

Data flow of one step (each arrow one call in :meth:`SpacecraftGuidanceEnv.step`)::

    action -> control (throttle, direction) -> integrator (dynamics + terminal events)
           -> state -> observation, reward, termination

The four registered environments (:mod:`spacegc_envs.envs.scenario_envs`) are this class with a
scenario record; nothing else differs.
"""

from __future__ import annotations

import copy
import math
from typing import Any, ClassVar

import gymnasium as gym
import heyoka as hy
import numpy as np

from spacegc_envs.dynamics import NonDimensionalConstants, make_integrator
from spacegc_envs.envs.control_modes import IntegratedPolicy, make_control_mode
from spacegc_envs.envs.events import STAGE_SWITCH_PREFIX, build_terminal_events
from spacegc_envs.gcnet import GCNet
from spacegc_envs.rewards import fuel_optimal_terminal_reward, scenario_time_optimal_terminal_reward
from spacegc_envs.scenarios import Scenario, get_scenario
from spacegc_envs.targets import scenario_target

# heyoka reports a terminal event i as the outcome -1 - i; its named outcomes are all below this.
_TIME_LIMIT = int(hy.taylor_outcome.time_limit)
_STEP_LIMIT = int(hy.taylor_outcome.step_limit)
# The outcome of an environment step whose integration took ``integrator_step_limit`` Taylor
# steps without reaching the step's end: the episode is truncated there, so that no step can
# take unbounded time (a stiff or singular right-hand side, a grazing trajectory).
INTEGRATION_STEP_LIMIT = "integration_step_limit"
DEFAULT_INTEGRATOR_STEP_LIMIT = 10_000
# The ``info`` keys of every step; the episode's last step adds the others (``_final_info``).
STEP_INFO_KEYS = (
    "time_of_flight_s",
    "position_error_m",
    "velocity_error_m_s",
    "mass_kg",
    "final_mass_fraction",
)
# Residual slack for position convergence on a sphere event, whose residual equals c_r by design.
SPHERE_EVENT_SLACK = 1e-9
# Integrators built in this process, by everything that determines them (scenario, control mode,
# network architecture, tolerance, compact mode, stage, batch size). Another environment of the
# same kind gets a copy, in 2-5 ms, instead of building its own: 70-150 ms with a network, even
# when heyoka's caches spare the compilation (decomposition and code generation remain). This is
# what makes an 8-lane vector env cheap to construct.
_INTEGRATOR_TEMPLATES: dict = {}
_MAX_TEMPLATES = 64


def _code(outcome) -> int:
    """heyoka's outcome as an int (``.value`` of its enum; a batch lane already gives an int).
    ``int()`` on the enum costs ten times as much, at every step."""
    return outcome if isinstance(outcome, int) else outcome.value


def _shipped_network(method: str, scenario: str, network_parameters) -> tuple[GCNet, np.ndarray]:
    """``network="bc"`` (or another method): the G&CNET shipped for ``scenario``."""
    if network_parameters is not None:
        raise ValueError(
            f"network={method!r} names a shipped network, which brings its own weights; "
            "leave network_parameters out"
        )
    from spacegc_envs.policies import load

    shipped = load(method, scenario)
    return shipped.network, shipped.parameters


class SpacecraftGuidanceEnv(gym.Env):
    """A spacecraft guided to a target under a point-mass gravity field (see the scenario classes).

    Arguments: ``scenario`` (a name or :class:`Scenario`), ``render_mode`` (``None`` or
    ``"rgb_array"``), ``control_mode`` (``"zoh"``, ``"integrated"`` or ``"impulsive"``: see
    :mod:`spacegc_envs.envs.control_modes`), ``network`` and ``network_parameters`` (the
    integrated mode's :class:`~spacegc_envs.gcnet.GCNet` and its flat weights or torch module;
    default the paper's RL architecture with deterministic initial weights; ``network="bc"``
    flies the package's trained network of that method for this scenario,
    :mod:`spacegc_envs.policies`), ``observation_dtype``
    (default float32), ``observation_clock`` (default off: the observation is the state; on, the
    non-dimensional time of flight is appended, the last input of a clock network,
    :mod:`spacegc_envs.gcnet`),
    ``integrator_tolerance`` (heyoka's ``tol``; default machine epsilon, and 1e-12 in integrated
    mode, where each Taylor order of the network is expensive: see
    :attr:`~spacegc_envs.envs.control_modes.IntegratedPolicy.default_tolerance`),
    ``integrator_compact_mode`` (heyoka's compact mode for the control; default on in integrated
    mode, where it compiles the network in ~1 s; ``False`` there compiles for ~30 s once per
    machine, kept in heyoka's disk cache, for steps about twice as fast; the landings'
    near-surface stage, with its surface-network event, is always compact),
    ``integrator_step_limit`` (Taylor steps per environment step before the episode ends with
    ``"integration_step_limit"``), ``integrator_surface_screening`` (default on: a landing's
    near-surface Taylor steps that provably stay above the surface event's level are taken
    without the surface network's event: 67P's landing episodes in zero-order hold two to four
    times faster; the episodes agree with unscreened ones to rounding: see
    :mod:`spacegc_envs.envs.surface_screen`; not in integrated mode, where it does not pay),
    and any field of :class:`Scenario` as a keyword (``thrust_newton=...``, ``action_interval_s=...``,
    ``time_of_flight_limit_s=...``, ...), validated when the environment is made.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}
    default_scenario: ClassVar[str | None] = None

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        render_mode: str | None = None,
        control_mode: str = "zoh",
        network: GCNet | None = None,
        network_parameters=None,
        observation_dtype: type = np.float32,
        observation_clock: bool = False,
        integrator_tolerance: float | None = None,
        integrator_compact_mode: bool | None = None,
        integrator_step_limit: int = DEFAULT_INTEGRATOR_STEP_LIMIT,
        integrator_surface_screening: bool = True,
        **scenario_options: Any,
    ) -> None:
        if scenario is None:
            scenario = self.default_scenario
        if scenario is None:
            raise TypeError("SpacecraftGuidanceEnv needs a scenario (a name or a Scenario record)")
        self.scenario = get_scenario(scenario).replace(**scenario_options)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; use one of "
                f"{self.metadata['render_modes']} or None"
            )
        dtype = np.dtype(observation_dtype)
        if dtype.kind != "f":
            raise ValueError(f"observation_dtype must be a floating type, got {dtype}")
        if (
            not isinstance(integrator_step_limit, int)
            or isinstance(integrator_step_limit, bool)
            or integrator_step_limit < 1
        ):
            raise ValueError(
                f"integrator_step_limit must be a positive int, got {integrator_step_limit!r}"
            )
        self._taylor_step_limit = integrator_step_limit
        if not isinstance(observation_clock, bool):
            raise ValueError(f"observation_clock must be True or False, got {observation_clock!r}")
        self._observation_clock = observation_clock
        if not isinstance(integrator_surface_screening, bool):
            raise ValueError(
                f"integrator_surface_screening must be True or False, got "
                f"{integrator_surface_screening!r}"
            )
        self.render_mode = render_mode
        self.control_mode = control_mode

        s = self.scenario
        self.units = s.units
        self.constants = NonDimensionalConstants.of(s)
        self._check_propellant_suffices()
        u = self.units
        self._target = scenario_target(s)
        self._fuel_optimal = s.objective == "mass"
        if isinstance(network, str):
            network, network_parameters = _shipped_network(network, s.name, network_parameters)
        self._control = make_control_mode(
            control_mode, self.constants, self._fuel_optimal, network, network_parameters
        )
        self.terminal_events = build_terminal_events(s, self._target)
        # One integrator per event stage (two for the landings, see envs/events.py), each
        # compiled once. A network in the right-hand side is thousands of operations: compact
        # mode compiles it in about a second (non-compact: 90 s cold); see docs/benchmarks.md.
        integrated = self._control.name == "integrated"
        self._integrator_tolerance = (
            self._control.default_tolerance
            if integrator_tolerance is None
            else integrator_tolerance
        )
        # The option decides for the control (a network in the right-hand side or not); a stage
        # with a network event (the landings' near-surface stage) is always compact: non-compact,
        # its surface network would compile for hours.
        compact_control = (
            integrated if integrator_compact_mode is None else bool(integrator_compact_mode)
        )
        self._stage_compact_modes = [
            stage.compact_mode or compact_control for stage in self.terminal_events.stages
        ]
        self._integrators = [
            self._make_stage_integrator(stage) for stage in range(len(self.terminal_events.stages))
        ]
        # A screened stage's twin without the surface event (envs/surface_screen.py). Not with
        # a network in the equations of motion: there the twin's Taylor step costs as much as
        # the one with the event (measured: docs/step_cost.md).
        self._surface_screening = integrator_surface_screening and not integrated
        self._twins = [
            self._make_stage_integrator(stage, screened=True)
            if stage_events.screen is not None and self._surface_screening
            else None
            for stage, stage_events in enumerate(self.terminal_events.stages)
        ]
        self._stage = 0
        self._integrator = self._integrators[0]
        self._control.bind(self._integrator)
        self._state = self._integrator.state
        self._dimension = self.constants.dimension
        self._initial_state = np.array(
            [
                *(np.array(s.initial_position_m) / u.length_m),
                *(np.array(s.initial_velocity_m_s) / u.velocity_m_s),
                1.0,
            ][: self._dimension]
        )

        self._action_dim = 4 if self._fuel_optimal else 3
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(self._action_dim,), dtype=np.float32)
        position_bound = s.escape_radius_m / u.length_m
        speed_bound = self._speed_bound()
        # Mass up to 2 m0: initial-condition errors may start an episode heavier than nominal.
        low = [-position_bound] * 3 + [-speed_bound] * 3 + [0.0]
        high = [position_bound] * 3 + [speed_bound] * 3 + [2.0]
        low, high = low[: self._dimension], high[: self._dimension]
        self._step_interval = s.action_interval_s / u.time_s
        self._time_limit = s.time_of_flight_limit_s / u.time_s
        if observation_clock:
            low, high = [*low, 0.0], [*high, self._time_limit]
        self.observation_space = gym.spaces.Box(
            np.array(low, dtype=dtype), np.array(high, dtype=dtype), dtype=dtype
        )
        self._observation_dtype = dtype
        self._step_limit = s.step_limit
        self._time_reward_scale = u.time_s / s.objective_time_scale_s
        self._exhaust_velocity_m_s = s.exhaust_velocity_m_s if s.has_mass else math.inf
        self._info_scales = (u.time_s, u.length_m, u.velocity_m_s, u.mass_kg, s.mass_kg)
        self._needs_reset = True
        self._steps = 0
        self._trajectory: list[np.ndarray] = []

    # Copies (copy.deepcopy, pickle: vector envs, SubprocVecEnv, checkpoints). The state and the
    # control's parameters are numpy views of the active integrator's buffers, which a copy
    # detaches: they are left out and rebound to the copied integrator, so a copy steps exactly
    # as the original would from the copied state.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_state"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._state = self._integrator.state
        self._control.bind_views(self._integrator)

    # ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start at the scenario's initial state, or at one given in ``options``.

        ``options`` may hold ``initial_position_m``, ``initial_velocity_m_s`` (scenario frame) and
        ``initial_mass_kg``; the uncertainty wrappers use them.
        """
        super().reset(seed=seed)
        state = self._initial_state_from(options or {})
        self._enter_stage(self.terminal_events.stage_of(state[:3]), 0.0, state)
        self._needs_reset = False
        self._steps = 0
        self._control.set_actuator_error(True, (0.0, 0.0, 0.0))
        if self.render_mode is not None:
            self._trajectory = [state.copy()]
        return self._observation(), {"time_of_flight_s": 0.0}

    def step(self, action):
        start = self._begin_step(action)
        return self._finish_step(start, self._propagate(start[1]))

    def _propagate(self, t: float) -> int:
        """Integrate the active stage to ``t`` (at most ``integrator_step_limit`` Taylor steps);
        heyoka's outcome. When rendering, the path in between is kept, sampled densely."""
        if self._twins[self._stage] is not None:
            return self._propagate_screened(t)
        return self._propagate_in(self._integrator, t, self._taylor_step_limit)

    def _propagate_in(self, integrator, t: float, max_steps: int) -> int:
        """:meth:`_propagate` in ``integrator``, in at most ``max_steps`` Taylor steps."""
        # A batched vector env's lane has no continuous output: its path is kept per step only.
        if self.render_mode is None or not getattr(integrator, "continuous_output", True):
            return _code(integrator.propagate_until(t, max_steps=max_steps)[0])
        t0 = integrator.time
        result = integrator.propagate_until(t, max_steps=max_steps, c_output=True)
        self._keep_path(result, t0, integrator.time)
        return _code(result[0])

    def _keep_path(self, result, t0: float, t1: float) -> None:
        """Append the path of a propagation from ``t0`` to ``t1`` (heyoka's ``result``, with its
        continuous output) to the rendered trajectory."""
        if result[4] is not None and t1 > t0:
            # Eight points per Taylor step: smooth at any zoom of the figure.
            count = min(8 * max(int(result[3]), 1), 512)
            times = np.linspace(t0, t1, count + 1)[1:-1]
            self._trajectory.extend(result[4](times))

    def _propagate_screened(self, t: float) -> int:
        """:meth:`_propagate` in a screened stage (envs/surface_screen.py): Taylor step by
        Taylor step in the twin integrator without the surface event while the screen clears
        each step; from the first step it does not clear (or that ends on one of the twin's
        events), the rest of the integration in the stage's own integrator, from that step's
        start."""
        exact, twin = self._integrator, self._twins[self._stage]
        screen = self.terminal_events.stages[self._stage].screen
        rendering = self.render_mode is not None
        twin.pars[:] = exact.pars
        twin.dtime = exact.dtime
        twin.state[:] = exact.state
        start = None  # the step's start, once the twin has moved past the stage integrator
        for taken in range(self._taylor_step_limit):
            t0 = twin.time
            result = twin.propagate_until(t, max_steps=1, write_tc=True, c_output=rendering)
            outcome = _code(result[0])
            stepped = outcome == _TIME_LIMIT or outcome == _STEP_LIMIT
            if not stepped or not screen.clears(twin.tc, twin.last_h):
                if not stepped:
                    # A fired event's cooldown would hide it at the next use of the twin.
                    twin.reset_cooldowns()
                if start is not None:
                    exact.dtime, exact.state[:] = start
                return self._propagate_in(exact, t, self._taylor_step_limit - taken)
            if rendering:
                self._keep_path(result, t0, twin.time)
                if outcome == _STEP_LIMIT:
                    self._trajectory.append(twin.state.copy())
            if outcome == _TIME_LIMIT:
                break
            start = (twin.dtime, twin.state.copy())
        else:
            outcome = _STEP_LIMIT
        exact.dtime = twin.dtime
        exact.state[:] = twin.state
        return outcome

    # The three parts of a step, so that the batched vector environment can integrate many
    # environments' first part in one SIMD integrator (envs/batched_vector_env.py).
    def _begin_step(self, action, pre_activation=None) -> tuple[float, float, float]:
        """Validate ``action`` and set the integrator up; ``(t0, t_next, mass_before)``."""
        if self._needs_reset:
            raise RuntimeError(
                "step() called on a finished episode (or before reset()); call reset() first"
            )
        action = self._validated_action(action)
        t0 = self._integrator.time
        mass_before = self._state[6] if self._fuel_optimal else 1.0
        t_next = min(t0 + self._step_interval, self._time_limit)
        self._control.apply(action, t_next - t0, pre_activation)
        return t0, t_next, mass_before

    def _finish_step(self, start: tuple[float, float, float], outcome: int):
        """The step's result, once the active integrator stopped with heyoka ``outcome``."""
        t0, t_next, mass_before = start
        event = self._resolve(outcome, t_next)
        self._steps += 1
        t1 = self._integrator.time
        if self._fuel_optimal:
            reward = self._exhaust_velocity_m_s * math.log(self._state[6] / mass_before)
        else:
            reward = -(t1 - t0) * self._time_reward_scale

        end = self._episode_end(event, t1)
        if self.render_mode is not None:
            self._trajectory.append(self._state.copy())
        observation = self._observation()
        if end is None:
            return observation, reward, False, False, self._step_info(t1)
        self._needs_reset = True
        info = self._final_info(end, t1)
        reward += info["terminal_reward"]
        terminated = end in self.terminal_events.episode_outcomes
        return observation, reward, terminated, not terminated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() called with render_mode=None; make the env with render_mode='rgb_array'"
            )
            return None
        from spacegc_envs.rendering import plot_trajectory

        return plot_trajectory(
            self.scenario,
            self.rendered_path(),
            self._target,
            self.surface_for_plots(),
            time=self._integrator.time,
        )

    def rendered_path(self) -> np.ndarray:
        """The episode's path so far (non-dimensional states, one row each), sampled densely from
        the integrator's continuous output: kept only with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            raise RuntimeError("the path is kept only with render_mode='rgb_array'")
        return np.array(self._trajectory)

    def surface_for_plots(self):
        """``(surface model, event level in m)`` for the landings, else ``None``."""
        events = self.terminal_events
        return (
            None if events.surface_model is None else (events.surface_model, events.surface_level_m)
        )

    def set_actuator_error(
        self, *, engine_on: bool = True, thrust_error: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> None:
        """Actuator faults applied from the next step on, until changed (or until reset).

        ``engine_on=False`` is a thrust outage: no thrust and no mass flow. ``thrust_error`` is a
        thrust-execution error relative to the commanded thrust: the applied thrust vector is
        ``alpha T_max (u + thrust_error)`` while the mass flow follows the commanded throttle.
        Works in every control mode; the uncertainty wrappers use it.
        """
        error = tuple(float(c) for c in thrust_error)
        if len(error) != 3 or not all(math.isfinite(c) for c in error):
            raise ValueError(f"thrust_error must be 3 finite numbers, got {thrust_error!r}")
        self._control.set_actuator_error(bool(engine_on), error)

    def set_network_parameters(self, parameters) -> None:
        """Load G&CNET weights (a flat array in torch ``parameters()`` order, or a torch module)
        into the integrated-mode integrator, without recompiling. Callable through Gymnasium
        vector envs (``envs.call("set_network_parameters", w)``) and SB3 ``env_method``."""
        self._integrated_policy("set_network_parameters").set_network_parameters(parameters)

    def network_parameters(self) -> np.ndarray:
        """A copy of the integrated-mode network's flat parameters."""
        return self._integrated_policy("network_parameters").network_parameters()

    def network_action(self, observation=None, time_of_flight_s: float | None = None) -> np.ndarray:
        """The integrated-mode network's action (its mean) at ``observation`` (default: now).

        A clock network (``time_input``) also needs the time of flight: now's by default; with
        an ``observation`` give ``time_of_flight_s`` too, or an observation of an environment
        with ``observation_clock``, whose last component is the clock."""
        policy = self._integrated_policy("network_action")
        clock = policy.network.time_input
        if observation is None:
            state = self._state[: self._dimension]
            time = self._integrator.time if clock else None
        else:
            state, time = np.asarray(observation, dtype=np.float64), None
            if self._observation_clock and state.shape[-1:] == (self._dimension + 1,):
                state, seen = state[..., : self._dimension], state[..., self._dimension]
                time = seen if clock else None
        if time_of_flight_s is not None:  # a given clock wins over now's or the observation's
            if not clock:
                raise ValueError("time_of_flight_s is for a clock network; this one has no clock")
            time = float(time_of_flight_s) / self.units.time_s
        return policy.mean_action(state, time)

    def _make_stage_integrator(
        self, stage: int, batch_size: int | None = None, screened: bool = False
    ):
        """A (batch) integrator of event stage ``stage`` with this environment's options
        (``screened``: the screened twin, without the surface event)."""
        events = self.terminal_events.stages[stage]
        key = (
            self.scenario,
            self.control_mode,
            getattr(self._control, "network", None),
            self._integrator_tolerance,
            self._stage_compact_modes[stage],
            stage,
            batch_size,
            screened,
        )
        template = _INTEGRATOR_TEMPLATES.get(key)
        if template is None:
            throttle, direction = self._control.expressions()
            template = make_integrator(
                self.constants,
                throttle=throttle,
                direction=direction,
                terminal_events=events.screened_events if screened else events.events,
                tolerance=self._integrator_tolerance,
                compact_mode=self._stage_compact_modes[stage],
                batch_size=batch_size,
            )
            if len(_INTEGRATOR_TEMPLATES) >= _MAX_TEMPLATES:
                _INTEGRATOR_TEMPLATES.pop(next(iter(_INTEGRATOR_TEMPLATES)))
            _INTEGRATOR_TEMPLATES[key] = template
        return copy.deepcopy(template)

    def _use_stage_integrator(self, stage: int, integrator) -> None:
        """Replace stage ``stage``'s integrator (the batched vector env puts a lane of its batch
        integrator here), keeping the current state, time and parameters."""
        previous = self._integrators[stage]
        integrator.pars[:] = previous.pars
        integrator.state[:] = previous.state
        integrator.time = previous.time
        self._integrators[stage] = integrator
        if self._stage == stage:
            self._activate(integrator)

    def _integrated_policy(self, method: str) -> IntegratedPolicy:
        if not isinstance(self._control, IntegratedPolicy):
            raise RuntimeError(
                f"{method} needs control_mode='integrated' (a network), not {self.control_mode!r}"
            )
        return self._control

    # ----------------------------------------------------------------------------------------
    def _validated_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self._action_dim,):
            raise ValueError(
                f"action must have shape ({self._action_dim},) for scenario "
                f"{self.scenario.name!r}, got shape {a.shape}"
            )
        return a

    def _observation(self) -> np.ndarray:
        if self._observation_clock:
            return np.append(self._state, self._integrator.time).astype(self._observation_dtype)
        return self._state.astype(self._observation_dtype)

    def _resolve(self, outcome: int, t_next: float) -> str | None:
        """The event that ended the integration to ``t_next`` (``None``: it reached ``t_next``),
        given the active integrator's heyoka ``outcome``; stage hand-overs continue it."""
        while True:
            if outcome == _TIME_LIMIT:
                return None
            if outcome == _STEP_LIMIT:
                return INTEGRATION_STEP_LIMIT
            outcomes = self.terminal_events.stages[self._stage].outcomes
            if not -len(outcomes) <= outcome < 0:
                raise RuntimeError(
                    f"the integration failed (heyoka outcome {outcome}) at t = "
                    f"{self._integrator.time * self.units.time_s} s in event stage {self._stage} "
                    f"of {len(self.terminal_events.stages)}{self._altitude_note()} with state "
                    f"{self._state.tolist()}"
                )
            name = outcomes[-outcome - 1]
            if not name.startswith(STAGE_SWITCH_PREFIX):
                return name
            stage = int(name.removeprefix(STAGE_SWITCH_PREFIX))
            self._enter_stage(stage, self._integrator.time, self._state)
            outcome = self._propagate(t_next)

    def _altitude_note(self) -> str:
        """For a failed landing integration: the altitude of the last finite position."""
        model = self.terminal_events.surface_model
        position = np.asarray(self._state[:3], dtype=float) * self.units.length_m
        if model is None or not np.isfinite(position).all():
            return ""
        altitude = float(model.altitude(position))
        level = self.terminal_events.surface_level_m
        return f", at altitude {altitude:.1f} m (the surface event's level: {level:.1f} m)"

    def _enter_stage(self, stage: int, t: float, state: np.ndarray) -> None:
        """Make ``stage``'s integrator the active one, at time ``t`` and ``state``."""
        integrator = self._integrators[stage]
        integrator.time = t
        integrator.state[:] = state
        # An event that fired earlier (last episode, or last time in this stage) would otherwise
        # still be in its cooldown.
        integrator.reset_cooldowns()
        if integrator is not self._integrator:
            self._activate(integrator)
        self._stage = stage

    def _activate(self, integrator) -> None:
        """Make ``integrator`` the one that steps, with the control's parameters moved to it."""
        self._control.rebind(integrator)
        self._integrator = integrator
        self._state = integrator.state

    def _episode_end(self, event: str | None, t: float) -> str | None:
        """The outcome that ends the episode after this step, or ``None``."""
        if event is not None:
            return event
        if t >= self._time_limit:
            return "time_limit"
        if self._steps >= self._step_limit:
            return "step_limit"
        return None

    def _step_info(self, t: float) -> dict[str, Any]:
        """The ``info`` of every step (:data:`STEP_INFO_KEYS`): enough to score an episode that
        something outside the environment truncates (``TimeLimit``, a training loop)."""
        time_s, length_m, velocity_m_s, mass_kg, scenario_mass_kg = self._info_scales
        state = self._state.tolist()
        e_r, e_v = self._target.errors(state, t)
        mass = (state[6] if self._fuel_optimal else 1.0) * mass_kg
        return {
            "time_of_flight_s": t * time_s,
            "position_error_m": e_r * length_m,
            "velocity_error_m_s": e_v * velocity_m_s,
            "mass_kg": mass,
            "final_mass_fraction": mass / scenario_mass_kg,
        }

    def _final_info(self, outcome: str, t: float) -> dict[str, Any]:
        s = self.scenario
        position, velocity = self._state[:3], self._state[3:6]
        info: dict[str, Any] = {"outcome": outcome, "steps": self._steps, **self._step_info(t)}
        e_r, e_v, mass_kg = info["position_error_m"], info["velocity_error_m_s"], info["mass_kg"]
        converged_position = e_r <= s.convergence_position_m * (1.0 + SPHERE_EVENT_SLACK)
        info["mass_used_kg"] = s.mass_kg - mass_kg
        info["converged_position"] = converged_position
        info["converged"] = converged_position and e_v <= s.convergence_velocity_m_s
        if self._fuel_optimal:
            lambert = fuel_optimal_terminal_reward(
                s, self._target, t, position.copy(), velocity.copy(), mass_kg
            )
            info["terminal_reward"] = lambert.reward_m_s
            info["lambert_delta_v_m_s"] = (lambert.delta_v_1_m_s, lambert.delta_v_2_m_s)
            info["lambert_arc_duration_s"] = lambert.arc_duration_s
        else:
            info["terminal_reward"] = scenario_time_optimal_terminal_reward(s, e_r, e_v)
        return info

    def _initial_state_from(self, options: dict[str, Any]) -> np.ndarray:
        known = {"initial_position_m", "initial_velocity_m_s", "initial_mass_kg"}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {unknown}; known options are {sorted(known)}"
            )
        u = self.units
        state = self._initial_state.copy()
        for key, start, scale in (
            ("initial_position_m", 0, u.length_m),
            ("initial_velocity_m_s", 3, u.velocity_m_s),
        ):
            if key in options:
                value = np.asarray(options[key], dtype=float)
                if value.shape != (3,) or not np.all(np.isfinite(value)):
                    raise ValueError(
                        f"reset option {key} must be 3 finite numbers, got {options[key]!r}"
                    )
                state[start : start + 3] = value / scale
        if "initial_mass_kg" in options:
            mass = float(options["initial_mass_kg"])
            if not self._fuel_optimal:
                raise ValueError(f"scenario {self.scenario.name!r} has no mass state")
            if not (math.isfinite(mass) and mass > 0):
                raise ValueError(f"initial_mass_kg must be positive, got {mass!r}")
            state[6] = mass / u.mass_kg
        return state

    def _speed_bound(self) -> float:
        """A speed no trajectory within the scenario's limits reaches (non-dimensional).

        Twice the initial speed plus the escape speed at the closest approach allowed (the crash
        radius, or a tenth of the target's distance for the landings) plus the engine's whole
        delta-v over the time limit.
        """
        s, c = self.scenario, self.constants
        closest = s.crash_radius_m or 0.1 * float(np.linalg.norm(s.target_position_m))
        escape_speed = math.sqrt(2.0 * self.units.length_m / closest)
        t_limit = s.time_of_flight_limit_s / self.units.time_s
        if c.mass_flow is None:
            delta_v = c.thrust_acceleration * t_limit
        else:
            delta_v = -c.thrust_acceleration / c.mass_flow * math.log(1.0 - c.mass_flow * t_limit)
        initial_speed = float(np.linalg.norm(s.initial_velocity_m_s)) / self.units.velocity_m_s
        return 2.0 * (initial_speed + escape_speed + delta_v)

    def _check_propellant_suffices(self) -> None:
        c = self.constants
        if c.mass_flow is not None:
            remaining = 1.0 - c.mass_flow * self.scenario.time_of_flight_limit_s / self.units.time_s
            if remaining <= 0.05:
                raise ValueError(
                    f"scenario {self.scenario.name!r}: at full throttle the mass would fall to "
                    f"{remaining:.3g} m0 within time_of_flight_limit_s="
                    f"{self.scenario.time_of_flight_limit_s!r}; shorten it or lower thrust_newton"
                )
