"""Many environments in the SIMD lanes of heyoka batch integrators: the batched vector env.

``gymnasium.make_vec("SpaceGC/Psyche-v0", num_envs=32)`` gives a :class:`BatchedVectorEnv` (the
ids' ``vector_entry_point``): ``num_envs`` environments (``envs[i]``, ordinary environments of a
lane class, :mod:`spacegc_envs.envs.vector_lanes`) whose integrations run together in heyoka's
batch mode, and whose steps are array operations over the lanes.

Where each lane integrates: the far stage (all of a rendezvous, the landings' stage outside the
bounding sphere) in one ``heyoka.taylor_adaptive_batch`` of ``num_envs`` columns, lane i in
column i; a landing's near-surface stage (the surface network's event, the expensive one) in a
pool of batch integrators of :func:`near_stage_width` columns, whose columns lanes take as they
enter the stage and give back as they leave it, so that the few lanes near the surface at any
time share one or two batch steps (:class:`~spacegc_envs.envs.vector_lanes.StagePool`); in
zero-order hold each pool batch has a screened twin without the surface event, which takes a
near-surface lane's step when the screen clears it (:mod:`spacegc_envs.envs.surface_screen`), the
pool batch taking the others from their step's start. Each
sub-environment's stage integrators are :class:`~spacegc_envs.envs.vector_lanes.BatchLane`
columns: its own code reads and writes the batch directly.

A step, for the lanes on the array path (zero-order hold and integrated mode, no rendering):

1. the actions are checked and turned into the controls of all lanes at once (the coast rule, the
   actuator faults that wrappers set, in integrated mode the network's pre-activations at all
   lanes' states from one batched compiled function) and written into the batch parameters;
2. the batch integrators propagate the lanes to their step ends; a hand-over between a landing's
   stages moves the lane (its state, time and parameters) at the event and goes on in the other
   stage's batch within the same step; a terminal event in one lane stops the others at the end
   of their current Taylor step and they resume with the next call, so a lane's step sequence,
   and its result bit for bit, does not depend on the other lanes (tested);
3. rewards, observations, step infos, termination and truncation of the lanes that go on are
   array operations; the lanes whose episode ends (an event, a limit) finish one by one through
   their environment's own ``_finish_step`` (terminal rewards, the final info), and reset.

No per-lane Python runs on a step that ends no episode and changes no stage, except the lane
wrappers' own code and two C-level ``map`` calls of ``math.log`` / ``math.atanh`` (numpy's
vectorised log and arctanh round differently from the scalar environment's in the last bit).
The impulsive mode and rendering lanes step through their environment's ``_begin_step`` /
``_finish_step`` one by one, integrated in the same batches.

Results: the array path equals the same lanes stepped one by one bit for bit (tested); against
scalar environments, the batch integrators differ from heyoka's scalar one by ~1e-14 relative
(vectorised elementary functions), with the same outcomes (tested over whole episodes of every
scenario; docs/step_cost.md).

Wrappers: ``lane_wrappers=[f, g, ...]`` wraps every lane as ``g(f(env))``, as Gymnasium's
``make_vec(..., wrappers=)`` does for its sync vector env. A lane wrapper must split its step
into ``step_before(action)`` and ``step_after(*result)`` (the package's uncertainty and reward
wrappers do: ``spacegc_envs.wrappers.SplitStepWrapper``), so that the batched integration can
run between the two; any other wrapper needs ``vectorization_mode="sync"``. A wrapper that keeps
both default (pass-through) halves, as the initial-condition one does, costs nothing per step;
the others run their halves per lane around the array step (their actuator faults reach the
array path through the lane table).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from spacegc_envs import control
from spacegc_envs.envs.control_modes import IntegratedPolicy
from spacegc_envs.envs.events import STAGE_SWITCH_PREFIX
from spacegc_envs.envs.scenario_envs import Comet67PEnv, EarthMarsEnv, GTOC11Env, PsycheEnv
from spacegc_envs.envs.spacecraft_env import STEP_INFO_KEYS, SpacecraftGuidanceEnv
from spacegc_envs.envs.vector_lanes import (
    TIME_LIMIT,
    BatchLane,
    LaneTable,
    StagePool,
    lane_class,
    propagate_columns,
)
from spacegc_envs.targets import FixedTarget

__all__ = [
    "NEAR_STAGE_WIDTH",
    "BatchLane",
    "BatchedVectorEnv",
    "Comet67PVectorEnv",
    "EarthMarsVectorEnv",
    "GTOC11VectorEnv",
    "PsycheVectorEnv",
    "near_stage_width",
]

_STEP_INFO_KEY_SET = frozenset(STEP_INFO_KEYS)
# eps^4 of the coast rule (spacegc_envs.control).
_EPS4 = control.DIRECTION_FADE_NORM**4
# Columns of each near-surface batch integrator: at most AVX-512's 8 doubles (one vector register
# per quantity), and fewer for fewer lanes (near_stage_width). Measured on Psyche's
# surface-network stage, one lane moving in a batch of 1, 2, 4, 8 columns (one Taylor step, CPU,
# this machine under load): zero-order hold 93, 104, 118, 149 us; integrated mode (the network
# too) 166, 223, 273, 393 us. A batch costs nearly as much for one lane as for all its columns,
# so the width should be about the number of lanes near the surface at once: about 13 % of the
# lanes with random actions on Psyche.
NEAR_STAGE_WIDTH = 8


def near_stage_width(num_envs: int) -> int:
    """Columns per near-surface batch integrator for ``num_envs`` lanes: the power of two nearest
    num_envs / 8, in [1, NEAR_STAGE_WIDTH] (8 lanes: 1, as scalar integrators; 32 lanes: 4)."""
    return min(NEAR_STAGE_WIDTH, max(1, 2 ** round(math.log2(num_envs / 8))))


# Stage hand-overs within one step before giving up (a trajectory grazing the bounding sphere).
_MAX_HANDOVERS = 1000


class BatchedVectorEnv(VectorEnv):
    """``num_envs`` environments of one kind, integrated together in heyoka's batch mode and
    stepped with array operations over the lanes (see the module doc).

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
        lane_env_class = lane_class(self.env_class)
        self._bases = [lane_env_class(**env_kwargs) for _ in range(num_envs)]
        self.envs = [_wrapped(base, lane_wrappers) for base in self._bases]
        # Each lane's wrappers that act on a step, outermost first (pass-through halves skipped).
        chains = [_split_step_chain(lane) for lane in self.envs]
        self._before_chains = [[w for w in c if _acts(w, "step_before")] for c in chains]
        self._after_chains = [[w for w in c if _acts(w, "step_after")] for c in chains]
        self._before_lanes = [i for i, c in enumerate(self._before_chains) if c]
        self._after_mask = np.array([bool(c) for c in self._after_chains])
        first = self._bases[0]
        self.num_envs = num_envs
        self.render_mode = first.render_mode
        self._taylor_step_limit = first._taylor_step_limit
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

        self._table = table = LaneTable(num_envs)
        stages = first.terminal_events.stages
        if len(stages) > 2:
            raise NotImplementedError("the batched vector env handles at most two event stages")
        self._batch = first._make_stage_integrator(0, batch_size=num_envs)
        self._pool = None
        if len(stages) == 2:
            width = near_stage_width(num_envs)
            count = -(-num_envs // width)
            twins = None
            if first._twins[1] is not None:
                twins = [
                    first._make_stage_integrator(1, batch_size=width, screened=True)
                    for _ in range(count)
                ]
            self._pool = StagePool(
                [first._make_stage_integrator(1, batch_size=width) for _ in range(count)],
                table,
                twins,
            )
            self._screen = stages[1].screen
        # Each lane takes its environment's state, time and parameters when it is put in.
        for i, env in enumerate(self._bases):
            env.attach_lane(table, i, self._pool)
            env._use_stage_integrator(0, BatchLane(self._batch, i))
        # Heyoka outcome -> the stage it hands over to, per stage.
        self._handovers = [
            {
                -1 - k: int(name.removeprefix(STAGE_SWITCH_PREFIX))
                for k, name in enumerate(stage.outcomes)
                if name.startswith(STAGE_SWITCH_PREFIX)
            }
            for stage in stages
        ]
        self._times = self._batch.time  # a live view
        policy = first._control
        self._pre_activation = None
        self._clock_network = False
        if isinstance(policy, IntegratedPolicy):
            self._pre_activation = policy.pre_activation_function(num_envs)
            self._z = np.empty((policy.action_dim, num_envs))
            self._clock_network = policy.network.time_input
        self._autoreset = np.zeros(num_envs, dtype=bool)
        # The array path serves zero-order hold and integrated mode without rendering; the
        # impulsive mode (an impulse on the state) and rendering (a path per lane) step lane by
        # lane. False: every lane through its environment's _begin_step / _finish_step (tests).
        self._array_path = self.render_mode is None and policy.name in ("zoh", "integrated")
        self._observations = np.zeros(
            (num_envs, *self.single_observation_space.shape),
            dtype=self.single_observation_space.dtype,
        )
        self._step_interval, self._time_limit = first._step_interval, first._time_limit
        self._step_limit, self._fuel_optimal = first._step_limit, first._fuel_optimal
        self._any_after = bool(self._after_mask.any())
        self._all_lanes = np.arange(num_envs)
        # The parameter rows the array path writes: (throttle, direction) in zero-order hold,
        # (perturbation, engine, thrust error) in integrated mode.
        self._controls = np.empty(
            (4 if policy.name != "integrated" else policy.action_dim + 4, num_envs)
        )
        self._coast_direction = np.array([[1.0], [0.0], [0.0]])
        # A target at rest (the landings', the rotating frames'): its state as a column, for
        # the step infos' errors in a few whole-block operations.
        target = first._target
        self._fixed_target = None
        if isinstance(target, FixedTarget):
            self._fixed_target = np.concatenate([target.position, target.velocity])[:, None]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_times"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        # The lanes (BatchLane) rebind their own views of the copied batch integrators.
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
        ``(lane, info)`` pairs (the lanes stepped one by one or through a wrapper's
        ``step_after``, the lanes whose episode ended, and the reset info of a lane reset in this
        call); ``array_infos`` is ``(lanes, {key: values})``, the step infos
        (:data:`STEP_INFO_KEYS`) of the other lanes, as arrays over those lanes; ``finals`` are
        ``(lane, final observation, final info)`` of the episodes that ended and were reset in
        this call (``SAME_STEP``). The observations are in :attr:`observations`."""
        n, envs, table = self.num_envs, self._bases, self._table
        actions = np.asarray(actions, dtype=np.float64)
        expected = (n, *self.single_action_space.shape)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        lane_infos: list = []
        # active: the lanes stepped in this call (None: all of them).
        active = None
        if self.autoreset_mode is AutoresetMode.NEXT_STEP and self._autoreset.any():
            active = ~self._autoreset
            for i in np.flatnonzero(self._autoreset).tolist():
                self._observations[i], info = self.envs[i].reset()
                lane_infos.append((i, info))
        self._check_step(actions, active)
        if self._before_lanes:
            actions = actions.copy()
            for i in self._before_lanes:
                if active is None or active[i]:
                    action = actions[i]
                    for wrapper in self._before_chains[i]:
                        action = wrapper.step_before(action)
                    actions[i] = action

        occupancy = self._pool.occupancy() if self._pool is not None else []
        t0 = self._lane_times(occupancy)
        t_next = np.minimum(t0 + self._step_interval, self._time_limit)
        mass_before = None
        if self._fuel_optimal:
            mass_before = self._lane_states(occupancy)[6].copy()
        z = None
        if self._pre_activation is not None:
            clock = {"time": np.ascontiguousarray(t0)} if self._clock_network else {}
            self._pre_activation(
                self._lane_states(occupancy),
                pars=self._lane_pars(occupancy),
                outputs=self._z,
                **clock,
            )
            z = self._z
        starts: dict[int, tuple] = {}
        if self._array_path:
            self._write_controls(actions, z, active, occupancy)
        else:
            for i in np.flatnonzero(active if active is not None else np.ones(n, bool)).tolist():
                starts[i] = envs[i]._begin_step(actions[i], None if z is None else z[:, i].tolist())

        codes = self._integrate(active, t_next)

        occupancy = self._pool.occupancy() if self._pool is not None else []
        t1 = self._lane_times(occupancy)
        array_infos: tuple = ((), {})
        results = []
        if self._array_path:
            goes_on = t1 < self._time_limit
            goes_on &= table.steps < self._step_limit - 1
            if codes is not None:
                goes_on &= codes == TIME_LIMIT
            if active is not None:
                goes_on &= active
            every = bool(goes_on.all())
            if every or goes_on.any():
                values = self._finish_array_step(
                    goes_on, every, t0, t1, mass_before, occupancy, rewards
                )
                if self._any_after:
                    results = self._after_wrapped_results(goes_on, values, rewards)
                    on_array = goes_on & ~self._after_mask
                    every = False
                else:
                    on_array = goes_on
                if every:
                    array_infos = (self._all_lanes, values)
                else:
                    lanes = np.flatnonzero(on_array)
                    if len(lanes):
                        array_infos = (lanes, {key: v[lanes] for key, v in values.items()})
            ending = ~goes_on if active is None else active & ~goes_on
            for i in [] if every else np.flatnonzero(ending).tolist():
                mass = 1.0 if mass_before is None else float(mass_before[i])
                start = (float(t0[i]), float(t_next[i]), mass)
                code = TIME_LIMIT if codes is None else int(codes[i])
                results.append((i, envs[i]._finish_step(start, code)))
        else:
            for i, start in starts.items():
                code = TIME_LIMIT if codes is None else int(codes[i])
                results.append((i, envs[i]._finish_step(start, code)))

        finals = []
        for i, result in results:
            for wrapper in reversed(self._after_chains[i]):
                result = wrapper.step_after(*result)
            observation, reward, term, trunc, info = result
            self._observations[i], rewards[i] = observation, reward
            terminated[i], truncated[i] = term, trunc
            if (term or trunc) and self.autoreset_mode is AutoresetMode.SAME_STEP:
                finals.append((i, observation, info))
                self._observations[i], info = self.envs[i].reset()
            lane_infos.append((i, info))
        self._autoreset = terminated | truncated
        return rewards, terminated, truncated, lane_infos, finals, array_infos

    def _check_step(self, actions: np.ndarray, active) -> None:
        """Refuse a step of a finished episode, or an action outside the box, naming the lane,
        before anything is changed."""
        stale = self._table.needs_reset if active is None else self._table.needs_reset & active
        if stale.any():
            raise RuntimeError(
                f"step() called on a finished episode (or before reset()) in lane(s) "
                f"{np.flatnonzero(stale).tolist()}; call reset() first"
            )
        bound = 1.0 + control.ACTION_BOUND_TOLERANCE
        # False for NaN as well as for out-of-range values.
        if active is None and (np.abs(actions) <= bound).all():
            return
        valid = (np.abs(actions) <= bound).all(axis=1)
        if active is not None:
            valid |= ~active
        if not valid.all():
            lane = int(np.flatnonzero(~valid)[0])
            raise ValueError(
                f"action {actions[lane].tolist()} of lane {lane} has a component outside "
                "[-1, 1] or not finite"
            )

    # Where the lanes are: the far-stage batch (lane i in column i) or a column of the
    # near-surface pool. ``occupancy`` is the pool's (batch, columns, lanes), [] when empty.
    def _lane_times(self, occupancy) -> np.ndarray:
        times = self._times.copy()
        for batch, columns, lanes in occupancy:
            times[lanes] = batch.time[columns]
        return times

    def _lane_states(self, occupancy) -> np.ndarray:
        """The lanes' states, (dimension, num_envs): a view of the far batch's when no lane is
        in the near stage (do not write into it)."""
        states = self._batch.state
        if occupancy:
            states = states.copy()
            for batch, columns, lanes in occupancy:
                states[:, lanes] = batch.state[:, columns]
        return states

    def _lane_pars(self, occupancy) -> np.ndarray:
        pars = self._batch.pars
        if occupancy:
            pars = pars.copy()
            for batch, columns, lanes in occupancy:
                pars[:, lanes] = batch.pars[:, columns]
        return pars

    # The array path: the same arithmetic as the scalar environment's _begin_step and
    # _finish_step, over all lanes (bit for bit: tested).
    def _write_controls(self, actions: np.ndarray, z, active, occupancy) -> None:
        """The controls of the stepped lanes' (checked) actions, into the batch parameters."""
        table, policy = self._table, self._bases[0]._control
        if active is not None:
            # The resetting lanes' actions are ignored (and may be anything).
            actions = np.where(active[:, None], actions, 0.0)
        pars = self._controls
        if policy.name == "zoh":
            # control.actions_to_controls (the coast rule), the same arithmetic in fewer and
            # in-place operations: tau phi into pars[0], the direction n into pars[1:4].
            d = actions[:, -3:].T
            squares = d * d
            q = squares[0] + squares[1]
            q += squares[2]
            q2 = q * q
            s = q2 + _EPS4
            inverse_norm = np.sqrt(s)
            np.sqrt(inverse_norm, out=inverse_norm)
            np.divide(1.0, inverse_norm, out=inverse_norm)
            np.divide(q2, s, out=q2)
            if self._fuel_optimal:
                throttle = actions[:, 0] + 1.0
                throttle *= 0.5
                np.clip(throttle, 0.0, 1.0, out=throttle)
                np.multiply(throttle, q2, out=pars[0])
            else:
                pars[0] = q2
            np.multiply(d, inverse_norm, out=pars[1:])
            off = pars[0] == 0.0
            off |= table.engine_off
            # The thrust error is added as in the scalar path (which also turns -0.0 into 0.0).
            pars[1:] += table.thrust_error
            if off.any():
                np.copyto(pars[0], 0.0, where=off)
                np.copyto(pars[1:], self._coast_direction, where=off)
        else:  # integrated: the held perturbation in pre-activation space
            n_a = policy.action_dim
            bound = 1.0 - policy.ACTION_MARGIN
            held = np.clip(actions.T, -bound, bound).ravel().tolist()
            # math.atanh, as the scalar path (numpy's arctanh rounds differently).
            delta = np.fromiter(map(math.atanh, held), float, len(held))
            np.subtract(delta.reshape(n_a, self.num_envs), z, out=pars[:n_a])
            pars[n_a] = table.engine_on
            pars[n_a + 1 :] = table.thrust_error
        rows = pars.shape[0]
        if not occupancy and active is None:
            self._batch.pars[:rows] = pars
            return
        far = table.stage == 0
        if active is not None:
            far &= active
        np.copyto(self._batch.pars[:rows], pars, where=far)
        for batch, columns, lanes in occupancy:
            chosen = slice(None) if active is None else active[lanes]
            batch.pars[:rows, columns[chosen]] = pars[:, lanes[chosen]]

    def _integrate(self, active, t_next: np.ndarray) -> np.ndarray | None:
        """Propagate the stepped lanes to ``t_next`` in their stages' batches, handing lanes over
        between a landing's stages as their events fire; each lane's final heyoka outcome (one
        of the stage it ends in: time limit, step limit or a terminal event), or ``None`` when
        every lane reached ``t_next`` in the far stage (the usual step)."""
        table, limit = self._table, self._taylor_step_limit
        if active is None and not self._pool_in_use():
            outcomes = propagate_columns(self._batch, None, t_next, limit)
            if outcomes is None:
                return None
            codes = np.full(self.num_envs, TIME_LIMIT, dtype=np.int64)
            pending = np.ones(self.num_envs, dtype=bool)
            self._settle(0, self._all_lanes, outcomes, codes, pending)
        else:
            codes = np.full(self.num_envs, TIME_LIMIT, dtype=np.int64)
            pending = np.ones(self.num_envs, dtype=bool) if active is None else active.copy()
        for _ in range(_MAX_HANDOVERS):
            if not pending.any():
                return codes
            far = pending & (table.stage == 0)
            if far.any():
                lanes = np.flatnonzero(far)
                outcomes = propagate_columns(self._batch, lanes, t_next[lanes], limit)
                self._settle(0, lanes, outcomes, codes, pending)
            if self._pool is not None:
                near = pending & (table.stage == 1)
                if near.any():
                    for batch, columns, lanes in self._pool.occupancy():
                        chosen = near[lanes]
                        if chosen.any():
                            lanes = lanes[chosen]
                            twin = self._pool.twin(batch)
                            if twin is None:
                                outcomes = propagate_columns(
                                    batch, columns[chosen], t_next[lanes], limit
                                )
                            else:
                                outcomes = self._propagate_screened(
                                    batch, twin, columns[chosen], t_next[lanes]
                                )
                            self._settle(1, lanes, outcomes, codes, pending)
        raise RuntimeError(
            f"lanes {np.flatnonzero(pending).tolist()} changed stage more than {_MAX_HANDOVERS} "
            "times in one step"
        )

    def _propagate_screened(self, batch, twin, columns, targets: np.ndarray):
        """``propagate_columns(batch, columns, targets)`` for a near-surface batch, screened
        (envs/surface_screen.py): one Taylor step of the columns in the ``twin`` batch (without
        the surface event); the columns that reached their targets in it and whose step the
        screen clears keep it, the others go from their step's start in ``batch``. In zero-order
        hold a step is one Taylor step, so an action step with more is taken in ``batch``."""
        twin.set_dtime(*batch.dtime)
        twin.state[:] = batch.state
        twin.pars[:] = batch.pars
        step_targets = twin.time.copy()
        step_targets[columns] = targets
        twin.propagate_until(step_targets, max_steps=1, write_tc=True)
        cleared = twin.time[columns] == targets
        if not cleared.all():
            # Short of the target: more Taylor steps to go, or one of the twin's events fired
            # (whose cooldown would hide it at the next use of the twin).
            twin.reset_cooldowns()
        if cleared.any():
            stepped = columns[cleared]
            cleared[cleared] = self._screen.clears(twin.tc[:3, :, stepped], twin.last_h[stepped])
        if not cleared.any():
            return propagate_columns(batch, columns, targets, self._taylor_step_limit)
        if cleared.all():
            # The twin's other columns were held where the batch's are.
            batch.set_dtime(*twin.dtime)
            batch.state[:, columns] = twin.state[:, columns]
            return None
        kept = columns[cleared]
        high, low = (np.array(part) for part in batch.dtime)
        twin_high, twin_low = twin.dtime
        high[kept], low[kept] = twin_high[kept], twin_low[kept]
        batch.set_dtime(high, low)
        batch.state[:, kept] = twin.state[:, kept]
        rest = np.flatnonzero(~cleared)
        codes = propagate_columns(batch, columns[rest], targets[rest], self._taylor_step_limit)
        if codes is None:
            return None
        outcomes = np.full(len(columns), TIME_LIMIT, dtype=np.int64)
        outcomes[rest] = codes
        return outcomes

    def _pool_in_use(self) -> bool:
        return self._pool is not None and bool(self._pool.occupancy())

    def _settle(self, stage: int, lanes, outcomes, codes, pending) -> None:
        """Record the outcomes of ``lanes`` integrated in ``stage`` (``None``: all reached their
        step end); a lane at a hand-over event moves to the other stage at the event (its
        environment's own _enter_stage) and stays pending, to go on there in this step."""
        if outcomes is None:
            pending[lanes] = False
            return
        handovers = self._handovers[stage]
        moving = np.zeros(len(lanes), dtype=bool)
        for code in handovers:
            moving |= outcomes == code
        done = lanes[~moving]
        codes[done] = outcomes[~moving]
        pending[done] = False
        for i, code in zip(lanes[moving].tolist(), outcomes[moving].tolist(), strict=True):
            env = self._bases[i]
            env._enter_stage(handovers[code], env._integrator.time, env._state)

    def _finish_array_step(self, goes_on, every, t0, t1, mass_before, occupancy, rewards):
        """Rewards, observations and step counts of the lanes that go on (``goes_on``; ``every``:
        all lanes); their step infos, as arrays over all lanes (meaningful at ``goes_on``)."""
        first, table = self._bases[0], self._table
        states = self._lane_states(occupancy)
        if every:
            table.steps += 1
        else:
            table.steps[goes_on] += 1
        u = first.units
        if self._fuel_optimal:
            # math.log, as the scalar path (numpy's log rounds differently in the last bit).
            ratio = (states[6] / mass_before).tolist()
            step_rewards = first._exhaust_velocity_m_s * np.fromiter(
                map(math.log, ratio), float, self.num_envs
            )
            mass_kg = states[6] * u.mass_kg
        else:
            step_rewards = -(t1 - t0) * first._time_reward_scale
            mass_kg = np.full(self.num_envs, u.mass_kg)
        if self._fixed_target is None:
            e_r, e_v = first._target.errors_many(states, t1)
        else:
            e_r, e_v = self._fixed_target_errors(states)
        observations = states.T
        if first._observation_clock:  # the time of flight appended (a clock network's input)
            observations = np.column_stack([observations, t1])
        if every:
            rewards[:] = step_rewards
            self._observations[:] = observations
        else:
            rewards[goes_on] = step_rewards[goes_on]
            self._observations[goes_on] = observations[goes_on]
        return {
            "time_of_flight_s": t1 * u.time_s,
            "position_error_m": e_r * u.length_m,
            "velocity_error_m_s": e_v * u.velocity_m_s,
            "mass_kg": mass_kg,
            "final_mass_fraction": mass_kg / first.scenario.mass_kg,
        }

    def _fixed_target_errors(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``FixedTarget.errors`` of all lanes: the same arithmetic, ``sqrt((dx*dx + dy*dy) +
        dz*dz)`` (bit for bit), in six array operations instead of eighteen."""
        squares = states[:6] - self._fixed_target
        squares *= squares
        position = squares[0] + squares[1]
        position += squares[2]
        velocity = squares[3] + squares[4]
        velocity += squares[5]
        return np.sqrt(position, out=position), np.sqrt(velocity, out=velocity)

    def _after_wrapped_results(self, goes_on, values: dict, rewards) -> list:
        """The step results, as the environment returns them, of the lanes that go on and have
        a wrapper acting after the step: it runs on them lane by lane."""
        results = []
        for i in np.flatnonzero(goes_on & self._after_mask).tolist():
            info = {key: float(value[i]) for key, value in values.items()}
            observation = self._observations[i].copy()
            results.append((i, (observation, float(rewards[i]), False, False, info)))
        return results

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
        n = self.num_envs
        if not lane_infos and not infos and len(array_lanes) == n:
            # Every lane went on along the array path: the common step.
            out: dict = {}
            masks = np.ones((len(STEP_INFO_KEYS), n), dtype=bool)
            for key, mask in zip(STEP_INFO_KEYS, masks, strict=True):
                out[key] = array_values[key]
                out[f"_{key}"] = mask
            return out
        step_lanes = [(i, info) for i, info in lane_infos if info.keys() == _STEP_INFO_KEY_SET]
        others = [(i, info) for i, info in lane_infos if info.keys() != _STEP_INFO_KEY_SET]
        if len(array_lanes) or step_lanes:
            mask = np.zeros(n, dtype=bool)
            values = np.zeros((len(STEP_INFO_KEYS), n))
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


# The split-step base class's pass-through halves, by name: the wrappers are a layer above the
# environments, which therefore do not import them.
_PASS_THROUGH_MODULE = "spacegc_envs.wrappers._common"


def _acts(wrapper: gym.Env, half: str) -> bool:
    """Whether ``wrapper``'s ``half`` (``"step_before"`` / ``"step_after"``) does anything, that
    is, is not SplitStepWrapper's own pass-through."""
    method = getattr(type(wrapper), half)
    return not (
        getattr(method, "__module__", None) == _PASS_THROUGH_MODULE
        and getattr(method, "__qualname__", None) == f"SplitStepWrapper.{half}"
    )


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
