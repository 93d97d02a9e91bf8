"""Many environments in the SIMD lanes of one heyoka batch integrator: the batched vector env.

``gymnasium.make_vec("SpaceGC/Psyche-v0", num_envs=8, control_mode="integrated")`` gives a
:class:`BatchedVectorEnv` (the ids' ``vector_entry_point``): ``num_envs`` ordinary environments
(``envs[i]``, which keep all of the episode logic: actions, rewards, events, ``info``, actuator
errors, reset options, network weights) whose integrations run together in one
``heyoka.taylor_adaptive_batch``. Heyoka's batch mode evaluates the Taylor recursion of all lanes
with the same vector instructions, which is where the cost of the integrated policy lies: the
3x32 network's order-15 Taylor step costs ~56 us alone and ~25 us per lane in a batch of 8 (this
machine, compact mode; see docs/benchmarks.md).

Each sub-environment's far-stage integrator (all of a rendezvous, the landings' stage outside the
bounding sphere) is replaced by a :class:`BatchLane`, whose state and parameters are views of one
column of the batch integrator, so the environment's own code reads and writes the batch directly
and nothing is copied per step. A step:

1. each sub-environment validates its action and sets its control up (``_begin_step``); in
   integrated mode the network's pre-activations at all lanes' states come from one batched
   compiled function that reads the batch integrator's own weights;
2. the batch integrator propagates the lanes in the far stage to their own step ends (the other
   lanes held where they are); a terminal event in one lane stops the others at the end of their
   current Taylor step and they resume with the next call, so their step sequence, and their
   result bit for bit, does not depend on the other lanes (tested);
3. each sub-environment finishes its step (``_finish_step``): a hand-over to a landing's
   near-surface stage continues in that environment's own scalar integrator, as do the lanes that
   start the step near the surface.

Results equal those of scalar environments to rounding (batch and scalar integrators differ by
~1e-14 relative, from vectorised elementary functions), with the same outcomes.

Wrappers: ``lane_wrappers=[f, g, ...]`` wraps every lane as ``g(f(env))``, as Gymnasium's
``make_vec(..., wrappers=)`` does for its sync vector env. A lane wrapper must split its step
into ``step_before(action)`` and ``step_after(*result)`` (the package's uncertainty and reward
wrappers do: ``spacegc_envs.wrappers.SplitStepWrapper``), so that the batched integration can
run between the two; any other wrapper needs ``vectorization_mode="sync"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import heyoka as hy
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from spacegc_envs import control
from spacegc_envs.envs.control_modes import IntegratedPolicy
from spacegc_envs.envs.scenario_envs import Comet67PEnv, EarthMarsEnv, GTOC11Env, PsycheEnv
from spacegc_envs.envs.spacecraft_env import STEP_INFO_KEYS, SpacecraftGuidanceEnv

_TIME_LIMIT = int(hy.taylor_outcome.time_limit)
_STEP_LIMIT = int(hy.taylor_outcome.step_limit)
_STEP_INFO_KEY_SET = frozenset(STEP_INFO_KEYS)
# A lane that stopped at one of its step boundaries because another lane's terminal event fired.
_STOPPED_FOR_ANOTHER_LANE = int(hy.taylor_outcome.success)
# Propagation calls per step before giving up (each call advances every running lane by at least
# one Taylor step, so this is only reached by a stalled integration).
_MAX_PROPAGATION_CALLS = 100_000


class BatchLane:
    """Lane ``index`` of a batch integrator, standing in for a sub-environment's scalar stage-0
    integrator: ``state`` and ``pars`` are views of the lane's column, so the sub-environment
    reads and writes the batch integrator directly and nothing is copied per step."""

    continuous_output = False

    def __init__(self, batch, index: int) -> None:
        self._batch, self._index = batch, index
        self._bind_views()

    def _bind_views(self) -> None:
        batch, index = self._batch, self._index
        self.state = batch.state[:, index]
        self.pars = batch.pars[:, index]
        # A live view of the lanes' times (reading batch.time builds a new view each time).
        self._times = batch.time

    # A copy (deepcopy, pickle) gets views of the copied batch integrator, not detached arrays.
    def __getstate__(self) -> dict:
        return {"_batch": self._batch, "_index": self._index}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

    @property
    def time(self) -> float:
        return float(self._times[self._index])

    @time.setter
    def time(self, value: float) -> None:
        # Through the double-length time, so that the other lanes keep theirs bit for bit.
        high, low = (np.array(part) for part in self._batch.dtime)
        high[self._index], low[self._index] = value, 0.0
        self._batch.set_dtime(high, low)

    def reset_cooldowns(self) -> None:
        self._batch.reset_cooldowns(self._index)

    def propagate_until(self, t: float, max_steps: int) -> tuple[int]:
        """Integrate this lane alone (the others held where they are) to ``t``: when a landing's
        lane comes back from the near-surface stage within a step, or a sub-environment is
        stepped on its own."""
        targets = np.array(self._times)
        targets[self._index] = t
        outcomes = propagate_lanes(self._batch, [self._index], targets, max_steps)
        return (int(outcomes[self._index]),)


def propagate_lanes(batch, lanes, targets: np.ndarray, max_steps: int) -> np.ndarray:
    """Integrate ``lanes`` (indices) of ``batch`` to their ``targets`` (the other lanes' targets
    must be their current times, so they stay put), each in at most ``max_steps`` Taylor steps;
    the heyoka outcome of each lane (``step_limit`` for one that ran out of steps), an int array
    over all lanes (meaningful at ``lanes``). ``targets`` is modified."""
    n = len(targets)
    outcomes = np.full(n, _TIME_LIMIT, dtype=np.int64)
    running = np.zeros(n, dtype=bool)
    running[lanes] = True
    steps_taken = np.zeros(n, dtype=np.int64)
    times = batch.time
    for _ in range(_MAX_PROPAGATION_CALLS):
        if not running.any():
            return outcomes
        # The lane with the fewest steps left bounds the call; the others resume in the next.
        batch.propagate_until(targets, max_steps=max_steps - int(steps_taken[running].max()))
        results = batch.propagate_res
        # .value: a tenth of the cost of int() on heyoka's outcome enum.
        codes = np.array([result[0].value for result in results])
        steps_taken[running] += np.array([result[3] for result in results])[running]
        codes[(codes == _STEP_LIMIT) & (steps_taken < max_steps)] = _STOPPED_FOR_ANOTHER_LANE
        done = running & (codes != _STOPPED_FOR_ANOTHER_LANE)
        outcomes[done] = codes[done]
        # Held where they stopped while the other lanes go on.
        targets[done] = times[done]
        running &= ~done
    raise RuntimeError(
        f"the batch integration of lanes {np.flatnonzero(running).tolist()} did not reach the "
        f"step end in {_MAX_PROPAGATION_CALLS} calls"
    )


class BatchedVectorEnv(VectorEnv):
    """``num_envs`` environments of one kind, integrated together in heyoka's batch mode.

    Arguments: ``num_envs``, ``autoreset_mode`` (Gymnasium's ``AutoresetMode``: ``NEXT_STEP``,
    the default, ``SAME_STEP`` with ``final_obs`` / ``final_info`` in ``info``, or ``DISABLED``
    with ``reset(options={"reset_mask": mask})``), ``lane_wrappers`` (callables applied to every
    lane in order, each returning a split-step wrapper: see the module doc), and the keywords of
    the environment (``control_mode``, ``network_parameters``, scenario fields, ...), the same
    for every lane. ``reset(seed=s)`` seeds lane i with ``s + i``, as Gymnasium's vector envs do.
    ``envs`` are the lanes as wrapped (``envs[i].unwrapped`` the environment).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": ["rgb_array"],
    }
    env_class: ClassVar[type[SpacecraftGuidanceEnv]] = SpacecraftGuidanceEnv

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        lane_wrappers: Sequence[Callable[[gym.Env], gym.Env]] = (),
        **env_kwargs: Any,
    ) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        # Environments of one kind copy one built integrator (see spacecraft_env's templates).
        self._bases = [self.env_class(**env_kwargs) for _ in range(num_envs)]
        self.envs = [_wrapped(base, lane_wrappers) for base in self._bases]
        # Each lane's wrappers, outermost first.
        self._chains = [_split_step_chain(lane) for lane in self.envs]
        first = self._bases[0]
        self.num_envs = num_envs
        self.render_mode = first.render_mode
        self._taylor_step_limit = first._taylor_step_limit
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

        # Each lane takes its environment's state, time and parameters when it is put in.
        self._batch = first._make_stage_integrator(0, batch_size=num_envs)
        for i, env in enumerate(self._bases):
            env._use_stage_integrator(0, BatchLane(self._batch, i))
        self._times = self._batch.time  # a live view
        control = first._control
        self._pre_activation = None
        if isinstance(control, IntegratedPolicy):
            self._pre_activation = control.pre_activation_function(num_envs)
            self._z = np.empty((control.action_dim, num_envs))
        self._autoreset = np.zeros(num_envs, dtype=bool)
        # The array path (see _begin_array_step) serves lanes with no wrapper and no rendering,
        # in zero-order hold and integrated mode; the impulsive mode steps lane by lane.
        self._array_path = (
            not lane_wrappers
            and self.render_mode is None
            and first._control.name in ("zoh", "integrated")
        )
        self._observations = np.zeros(
            (num_envs, *self.single_observation_space.shape),
            dtype=self.single_observation_space.dtype,
        )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_times"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        # The lanes (BatchLane) rebind their own views of the copied batch integrator.
        self.__dict__.update(state)
        self._times = self._batch.time

    # ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"got {len(seeds)} seeds for num_envs={n}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({n},) with a True, "
                    f"got {mask!r}"
                )
        infos: dict = {}
        for i in np.flatnonzero(mask):
            infos = self._add_info(infos, self.reset_lane(i, seeds[i], options)[1], i)
        return self._observations.copy(), infos

    def step(self, actions):
        rewards, terminated, truncated, lane_infos, finals, array_infos = self.step_lanes(actions)
        infos: dict = {}
        for i, final_observation, final_info in finals:
            infos = self._add_info(
                infos, {"final_obs": final_observation, "final_info": final_info}, i
            )
        return (
            self._observations.copy(),
            rewards,
            terminated,
            truncated,
            self._merge_infos(infos, lane_infos, array_infos),
        )

    def step_lanes(self, actions):
        """:meth:`step` with per-lane results, for adapters to other vector-env APIs (SB3):
        ``(rewards, terminated, truncated, lane_infos, finals, array_infos)``. ``lane_infos`` are
        ``(lane, info)`` pairs (the lanes stepped one by one, and the reset info of a lane reset
        in this call); ``array_infos`` is ``(lanes, {key: values})``, the step infos
        (:data:`STEP_INFO_KEYS`) of the lanes stepped on the array path, as arrays over those
        lanes; ``finals`` are ``(lane, final observation, final info)`` of the episodes that ended
        and were reset in this call (``SAME_STEP``). The observations are in
        :attr:`observations`."""
        n, envs, lanes, batch = self.num_envs, self._bases, self.envs, self._batch
        actions = np.asarray(actions, dtype=np.float64)
        expected = (n, *self.single_action_space.shape)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        lane_infos: list = []
        z = None
        if self._pre_activation is not None:
            # Valid for the lanes in the batch (stage 0), whose state and weights it holds.
            self._pre_activation(batch.state, pars=batch.pars, outputs=self._z)
            z = self._z
        starts: list = [None] * n
        in_batch, alone = [], []
        resetting = self._autoreset if self.autoreset_mode is AutoresetMode.NEXT_STEP else None
        if self._array_path:
            eligible = np.array(
                [e._stage == 0 and not e._needs_reset and not e._control.faulted for e in envs]
            )
            if resetting is not None:
                eligible &= ~resetting
            on_array = np.flatnonzero(eligible).tolist()
            one_by_one = np.flatnonzero(~eligible).tolist()
        else:
            on_array, one_by_one = [], range(n)
        for i in one_by_one:
            env = envs[i]
            if resetting is not None and resetting[i]:
                self._observations[i], info = lanes[i].reset()
                lane_infos.append((i, info))
                continue
            action = actions[i]
            for wrapper in self._chains[i]:
                action = wrapper.step_before(action)
            if env._stage == 0:
                starts[i] = env._begin_step(action, None if z is None else z[:, i].tolist())
                in_batch.append(i)
            else:
                starts[i] = env._begin_step(action)
                alone.append(i)

        # After the resets above: lanes not integrated here must stay where they now are.
        targets = self._times.copy()
        array_start = None
        if on_array:
            array_start = self._begin_array_step(on_array, actions[on_array], z, targets)
        for i in in_batch:
            targets[i] = starts[i][1]
        outcomes = propagate_lanes(batch, on_array + in_batch, targets, self._taylor_step_limit)
        results = [(i, envs[i]._finish_step(starts[i], int(outcomes[i]))) for i in in_batch]
        array_infos: tuple = ((), {})
        if on_array:
            array_infos = self._finish_array_step(on_array, array_start, outcomes, rewards)
            for i, t0, t_next, mass_before in array_infos[2]:
                # Lanes whose episode ends this step finish one by one.
                start = (t0, t_next, mass_before)
                results.append((i, envs[i]._finish_step(start, int(outcomes[i]))))
            array_infos = array_infos[:2]
        for i in alone:
            outcome = envs[i]._propagate(starts[i][1])
            results.append((i, envs[i]._finish_step(starts[i], outcome)))

        finals = []
        for i, result in results:
            for wrapper in reversed(self._chains[i]):
                result = wrapper.step_after(*result)
            observation, reward, term, trunc, info = result
            self._observations[i], rewards[i] = observation, reward
            terminated[i], truncated[i] = term, trunc
            if (term or trunc) and self.autoreset_mode is AutoresetMode.SAME_STEP:
                finals.append((i, observation, info))
                self._observations[i], info = lanes[i].reset()
            lane_infos.append((i, info))
        self._autoreset = terminated | truncated
        return rewards, terminated, truncated, lane_infos, finals, array_infos

    # The array path: lanes in the batch, with no wrapper, fault or rendering, are stepped by array
    # operations over all of them, with the same arithmetic as the scalar environment's
    # _begin_step and _finish_step (bit for bit: tested), and only the lanes whose episode ends
    # finish one by one.
    def _begin_array_step(self, on_array: list[int], actions: np.ndarray, z, targets) -> tuple:
        first, pars, state = self._bases[0], self._batch.pars, self._batch.state
        actions = control.checked_actions(actions)
        if first._control.name == "zoh":
            throttle, direction = control.actions_to_controls(actions, first._fuel_optimal)
            off = throttle == 0.0
            pars[0, on_array] = throttle
            # + 0.0 as the scalar path's added (zero) thrust error does: -0.0 becomes 0.0.
            pars[1, on_array] = np.where(off, 1.0, direction[0] + 0.0)
            pars[2, on_array] = np.where(off, 0.0, direction[1] + 0.0)
            pars[3, on_array] = np.where(off, 0.0, direction[2] + 0.0)
        else:  # integrated: the held perturbation in pre-activation space
            n_a = first._control.action_dim
            bound = 1.0 - first._control.ACTION_MARGIN
            held = np.clip(actions, -bound, bound).T.tolist()
            z_lanes = z[:, on_array].tolist()
            for k in range(n_a):
                # math.atanh, as the scalar path (numpy's arctanh rounds differently).
                pars[k, on_array] = [
                    math.atanh(value) - zk for value, zk in zip(held[k], z_lanes[k], strict=True)
                ]
            pars[n_a, on_array] = 1.0
            pars[n_a + 1 : n_a + 4, on_array] = 0.0
        t0 = self._times[on_array]
        t_next = np.minimum(t0 + first._step_interval, first._time_limit)
        mass_before = state[6, on_array] if first._fuel_optimal else np.ones(len(on_array))
        targets[on_array] = t_next
        return t0, t_next, mass_before

    def _finish_array_step(self, on_array, start, outcomes, rewards):
        """Rewards, observations and step infos of the array lanes that go on; ``(lanes, infos,
        ending)`` with ``ending`` the ``(lane, t0, t_next, mass_before)`` of those whose episode
        ends (an event, a limit): they finish one by one."""
        first, envs, state = self._bases[0], self._bases, self._batch.state
        t0, t_next, mass_before = start
        lanes = np.asarray(on_array)
        t1 = self._times[lanes]
        steps = np.array([envs[i]._steps for i in on_array]) + 1
        goes_on = (
            (outcomes[lanes] == _TIME_LIMIT)
            & (t1 < first._time_limit)
            & (steps < first._step_limit)
        )
        ending = [
            (int(i), float(a), float(b), float(m))
            for i, a, b, m in zip(
                lanes[~goes_on], t0[~goes_on], t_next[~goes_on], mass_before[~goes_on], strict=True
            )
        ]
        lanes, t0, t1 = lanes[goes_on], t0[goes_on], t1[goes_on]
        for i in lanes.tolist():
            envs[i]._steps += 1
        states = state[:, lanes]
        u = first.units
        if first._fuel_optimal:
            # math.log, as the scalar path (numpy's log rounds differently in the last bit).
            c = first._exhaust_velocity_m_s
            rewards[lanes] = [
                c * math.log(m1 / m0)
                for m1, m0 in zip(states[6].tolist(), mass_before[goes_on].tolist(), strict=True)
            ]
            mass_fraction = states[6]
        else:
            rewards[lanes] = -(t1 - t0) * first._time_reward_scale
            mass_fraction = np.ones(len(lanes))
        self._observations[lanes] = states.T
        e_r, e_v = first._target.errors_many(states, t1)
        mass_kg = mass_fraction * u.mass_kg
        infos = {
            "time_of_flight_s": t1 * u.time_s,
            "position_error_m": e_r * u.length_m,
            "velocity_error_m_s": e_v * u.velocity_m_s,
            "mass_kg": mass_kg,
            "final_mass_fraction": mass_kg / first.scenario.mass_kg,
        }
        return lanes, infos, ending

    @property
    def observations(self) -> np.ndarray:
        """The lanes' current observations (a view: copy it to keep it)."""
        return self._observations

    def reset_lane(self, lane: int, seed: int | None = None, options: dict | None = None):
        """Reset one lane; its ``(observation, info)``."""
        self._observations[lane], info = self.envs[lane].reset(seed=seed, options=options)
        self._autoreset[lane] = False
        return self._observations[lane].copy(), info

    def _merge_infos(self, infos: dict, lane_infos: list, array_infos: tuple = ((), {})) -> dict:
        """Gymnasium's vector ``info`` layout (arrays and ``_key`` masks) from the array lanes'
        step infos and the other lanes' infos; the step keys are filled as arrays, the rest (the
        end of an episode, resets) lane by lane as Gymnasium's own vector envs do."""
        array_lanes, array_values = array_infos
        step_lanes = [(i, info) for i, info in lane_infos if info.keys() == _STEP_INFO_KEY_SET]
        others = [(i, info) for i, info in lane_infos if info.keys() != _STEP_INFO_KEY_SET]
        if len(array_lanes) or step_lanes:
            mask = np.zeros(self.num_envs, dtype=bool)
            values = np.zeros((len(STEP_INFO_KEYS), self.num_envs))
            if len(array_lanes):
                mask[array_lanes] = True
                for row, key in zip(values, STEP_INFO_KEYS, strict=True):
                    row[array_lanes] = array_values[key]
            for i, info in step_lanes:
                values[:, i] = list(info.values())
                mask[i] = True
            for key, row in zip(STEP_INFO_KEYS, values, strict=True):
                if key in infos:
                    infos[key][mask], infos[f"_{key}"][mask] = row[mask], True
                else:
                    infos[key], infos[f"_{key}"] = row, mask.copy()
        for i, info in others:
            infos = self._add_info(infos, info, i)
        return infos

    # ----------------------------------------------------------------------------------------
    # ----------------------------------------------------------------------------------------
    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call a sub-environment method (or read an attribute) on every lane; a tuple of results.

        ``call("set_network_parameters", w)`` loads new weights into every lane: they are written
        into the batch integrator's parameters, so nothing is recompiled."""
        results = []
        for env in self.envs:
            attribute = env.get_wrapper_attr(name)
            results.append(attribute(*args, **kwargs) if callable(attribute) else attribute)
        return tuple(results)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        return tuple(env.get_wrapper_attr(name) for env in self.envs)

    def set_attr(self, name: str, values: Any) -> None:
        if not isinstance(values, list | tuple):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"got {len(values)} values for num_envs={self.num_envs}")
        for env, value in zip(self.envs, values, strict=True):
            env.set_wrapper_attr(name, value)

    def render(self) -> tuple:
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        # Gymnasium 1.2's VectorEnv.__del__ closes an env whose __init__ raised: no lanes then.
        for env in getattr(self, "envs", ()):
            env.close()


def _wrapped(env: gym.Env, wrappers: Sequence[Callable[[gym.Env], gym.Env]]) -> gym.Env:
    for wrap in wrappers:
        env = wrap(env)
    return env


def _split_step_chain(lane: gym.Env) -> list:
    """The wrappers of ``lane``, outermost first; each must split its step (see the module doc)."""
    chain = []
    while lane is not lane.unwrapped:
        if not (hasattr(lane, "step_before") and hasattr(lane, "step_after")):
            raise TypeError(
                f"lane wrapper {type(lane).__name__} does not split its step into step_before "
                "and step_after (spacegc_envs.wrappers.SplitStepWrapper), so the batched "
                "integration cannot run inside it; use make_vec(..., vectorization_mode='sync', "
                "wrappers=...) for it"
            )
        chain.append(lane)
        lane = lane.env
    return chain


class GTOC11VectorEnv(BatchedVectorEnv):
    """:class:`BatchedVectorEnv` of :class:`~spacegc_envs.envs.scenario_envs.GTOC11Env`."""

    env_class = GTOC11Env


class EarthMarsVectorEnv(BatchedVectorEnv):
    """:class:`BatchedVectorEnv` of :class:`~spacegc_envs.envs.scenario_envs.EarthMarsEnv`."""

    env_class = EarthMarsEnv


class PsycheVectorEnv(BatchedVectorEnv):
    """:class:`BatchedVectorEnv` of :class:`~spacegc_envs.envs.scenario_envs.PsycheEnv`."""

    env_class = PsycheEnv


class Comet67PVectorEnv(BatchedVectorEnv):
    """:class:`BatchedVectorEnv` of :class:`~spacegc_envs.envs.scenario_envs.Comet67PEnv`."""

    env_class = Comet67PEnv
