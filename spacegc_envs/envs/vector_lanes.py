"""The pieces of the batched vector env that stand in for a sub-environment's own state: lanes of
heyoka batch integrators, the lanes' episode bookkeeping as arrays, and the pool of near-surface
batch integrators that a landing's lanes move into and out of.

A lane of :class:`~spacegc_envs.envs.batched_vector_env.BatchedVectorEnv` is an ordinary
environment of a *lane class* (:func:`lane_class`: the environment's class with
:class:`LaneEnvMixin` in front). The mixin keeps the environment's episode counters (its event
stage, whether it needs a reset, its step count, its actuator faults) in one :class:`LaneTable`
shared by all lanes, so that the vector env reads and updates them over all lanes with array
operations while the environment's own code (a reset, the end of an episode, a wrapper's
actuator fault) reads and writes the same numbers through its usual attributes.
"""

from __future__ import annotations

from typing import Any

import heyoka as hy
import numpy as np

from spacegc_envs.envs.scenario_envs import ENVIRONMENT_CLASSES
from spacegc_envs.envs.spacecraft_env import SpacecraftGuidanceEnv

TIME_LIMIT = int(hy.taylor_outcome.time_limit)
STEP_LIMIT = int(hy.taylor_outcome.step_limit)
# A lane that stopped at one of its step boundaries because another lane's terminal event fired.
_STOPPED_FOR_ANOTHER_LANE = int(hy.taylor_outcome.success)
# Propagation calls per step before giving up (each call advances every running lane by at least
# one Taylor step, so this is only reached by a stalled integration).
_MAX_PROPAGATION_CALLS = 100_000


class BatchLane:
    """Column ``index`` of a batch integrator, standing in for a sub-environment's scalar
    integrator of one event stage: ``state`` and ``pars`` are views of the column, so the
    sub-environment reads and writes the batch integrator directly and nothing is copied."""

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
        """Integrate this column alone (the others held where they are) to ``t``: a
        sub-environment stepped on its own (``vector.envs[i].step(a)``)."""
        codes = propagate_columns(
            self._batch, np.array([self._index]), np.array([t], dtype=float), max_steps
        )
        return (TIME_LIMIT if codes is None else int(codes[0]),)


def propagate_columns(batch, columns, targets: np.ndarray, max_steps: int):
    """Integrate the ``columns`` (indices, or ``None`` for all) of ``batch`` to their ``targets``,
    the other columns held where they are, each in at most ``max_steps`` Taylor steps; the heyoka
    outcome of each column (an int array like ``targets``; ``step_limit`` for one that ran out of
    steps), or ``None`` when every column reached its target.

    A lane that reaches its target (the usual case) is seen from its time alone: heyoka's
    per-lane results (a Python tuple each) are read only when some lane stopped short of its
    target (an event, another lane's event, the step limit). An event exactly at the target
    time, to the last bit of the double-length time, would read as no event: a coincidence of
    probability about 1e-16 per step."""
    times = batch.time  # a live view
    if columns is None:
        all_targets = targets.copy()
        batch.propagate_until(all_targets, max_steps=max_steps)
        if (times == targets).all():
            return None
        columns = np.arange(len(targets))
    else:
        all_targets = times.copy()
        all_targets[columns] = targets
        batch.propagate_until(all_targets, max_steps=max_steps)
        if (times[columns] == targets).all():
            return None
    outcomes = np.full(len(columns), TIME_LIMIT, dtype=np.int64)
    running = np.ones(len(columns), dtype=bool)
    steps_taken = np.zeros(len(columns), dtype=np.int64)
    for _ in range(_MAX_PROPAGATION_CALLS):
        results = batch.propagate_res
        active = np.flatnonzero(running)
        active_columns = columns[active].tolist()
        # .value: a tenth of the cost of int() on heyoka's outcome enum.
        codes = np.array([results[c][0].value for c in active_columns], dtype=np.int64)
        steps_taken[active] += np.array([results[c][3] for c in active_columns], dtype=np.int64)
        codes[(codes == STEP_LIMIT) & (steps_taken[active] < max_steps)] = _STOPPED_FOR_ANOTHER_LANE
        done = codes != _STOPPED_FOR_ANOTHER_LANE
        outcomes[active[done]] = codes[done]
        # Held where they stopped while the other lanes go on.
        finished_columns = columns[active[done]]
        all_targets[finished_columns] = times[finished_columns]
        running[active[done]] = False
        if not running.any():
            return outcomes
        # The lane with the fewest steps left bounds the call; the others resume in the next.
        batch.propagate_until(all_targets, max_steps=max_steps - int(steps_taken[running].max()))
    raise RuntimeError(
        f"the batch integration of columns {columns[running].tolist()} did not reach the step "
        f"end in {_MAX_PROPAGATION_CALLS} calls"
    )


class LaneTable:
    """The episode bookkeeping of ``n`` lanes as arrays: event stage, whether the episode needs
    a reset, steps taken, actuator faults, and where a lane in the near-surface stage sits in
    the :class:`StagePool` (``pool_batch``, ``pool_column``; -1 when it is in the far stage)."""

    def __init__(self, n: int) -> None:
        self.stage = np.zeros(n, dtype=np.int64)
        self.needs_reset = np.ones(n, dtype=bool)
        self.steps = np.zeros(n, dtype=np.int64)
        self.engine_on = np.ones(n, dtype=bool)
        self.engine_off = np.zeros(n, dtype=bool)
        self.thrust_error = np.zeros((3, n))
        self.pool_batch = np.full(n, -1, dtype=np.int64)
        self.pool_column = np.full(n, -1, dtype=np.int64)


class StagePool:
    """Batch integrators of a landing's near-surface stage (``count`` of ``width`` columns each),
    whose columns lanes take as they enter the stage and give back as they leave it.

    A lane takes the first free column (lowest batch first), so that the lanes in the stage at
    one time share as few batch integrators as possible: a step integrates only the batches with
    a lane in them, and a batch's Taylor step costs nearly the same for one lane as for all of
    its columns (SIMD). A lane's integration does not depend on the column or the other lanes
    (tested), so where it sits changes nothing in its episode."""

    def __init__(self, batches: list, table: LaneTable, twins: list | None = None) -> None:
        self.batches = batches
        # Each batch's screened twin (without the surface event), or None.
        self.twins = twins
        self.width = batches[0].batch_size
        self.owner = np.full((len(batches), self.width), -1, dtype=np.int64)
        self.table = table
        self._occupancy: list | None = []

    def acquire(self, lane: int) -> BatchLane:
        free = np.flatnonzero(self.owner.ravel() < 0)
        if not len(free):
            raise RuntimeError("no free column in the near-surface stage pool")
        k, j = divmod(int(free[0]), self.width)
        self.owner[k, j] = lane
        self.table.pool_batch[lane], self.table.pool_column[lane] = k, j
        self._occupancy = None
        return BatchLane(self.batches[k], j)

    def release(self, lane: int) -> None:
        k, j = int(self.table.pool_batch[lane]), int(self.table.pool_column[lane])
        self.owner[k, j] = -1
        self.table.pool_batch[lane] = self.table.pool_column[lane] = -1
        self._occupancy = None

    def twin(self, batch):
        """``batch``'s screened twin, or ``None`` without screening."""
        if self.twins is None:
            return None
        for candidate, twin in zip(self.batches, self.twins, strict=True):
            if candidate is batch:
                return twin
        raise ValueError("not a batch of this pool")

    def occupancy(self) -> list[tuple[Any, np.ndarray, np.ndarray]]:
        """``(batch, columns, lanes)`` of each batch integrator with lanes in it (kept until a
        lane comes or goes: do not modify)."""
        if self._occupancy is None:
            self._occupancy = []
            for batch, owners in zip(self.batches, self.owner, strict=True):
                columns = np.flatnonzero(owners >= 0)
                if len(columns):
                    self._occupancy.append((batch, columns, owners[columns]))
        return self._occupancy


class LaneEnvMixin:
    """Put in front of an environment class (:func:`lane_class`): the environment's stage,
    reset flag, step count and actuator faults live in a :class:`LaneTable` (its own one-lane
    table until a vector env attaches it to the shared one), and entering a landing's
    near-surface stage takes a column of the vector env's :class:`StagePool`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._lane_table, self._lane_index, self._lane_pool = LaneTable(1), 0, None
        super().__init__(*args, **kwargs)

    @property
    def _stage(self) -> int:
        return int(self._lane_table.stage[self._lane_index])

    @_stage.setter
    def _stage(self, value: int) -> None:
        self._lane_table.stage[self._lane_index] = value

    @property
    def _needs_reset(self) -> bool:
        return bool(self._lane_table.needs_reset[self._lane_index])

    @_needs_reset.setter
    def _needs_reset(self, value: bool) -> None:
        self._lane_table.needs_reset[self._lane_index] = value

    @property
    def _steps(self) -> int:
        return int(self._lane_table.steps[self._lane_index])

    @_steps.setter
    def _steps(self, value: int) -> None:
        self._lane_table.steps[self._lane_index] = value

    def attach_lane(self, table: LaneTable, index: int, pool: StagePool | None) -> None:
        """Move this environment's bookkeeping into row ``index`` of ``table``."""
        stage, needs_reset, steps = self._stage, self._needs_reset, self._steps
        self._lane_table, self._lane_index, self._lane_pool = table, index, pool
        self._stage, self._needs_reset, self._steps = stage, needs_reset, steps
        # The vector env screens its near-surface columns itself, in twin batches.
        self._twins = [None] * len(self._twins)
        self._record_actuator()

    def _record_actuator(self) -> None:
        control, table, i = self._control, self._lane_table, self._lane_index
        table.engine_on[i] = control.engine_on
        table.engine_off[i] = not control.engine_on
        table.thrust_error[:, i] = control.thrust_error

    def set_actuator_error(self, **kwargs: Any) -> None:
        super().set_actuator_error(**kwargs)
        self._record_actuator()

    def reset(self, **kwargs: Any):
        result = super().reset(**kwargs)
        # reset() clears the faults on the control directly.
        self._record_actuator()
        return result

    def _enter_stage(self, stage: int, t: float, state: np.ndarray) -> None:
        pool, i = self._lane_pool, self._lane_index
        if pool is not None and stage != 0 and self._lane_table.pool_batch[i] < 0:
            self._integrators[stage] = pool.acquire(i)
        super()._enter_stage(stage, t, state)
        # Given back after the control's parameters moved out of it (_activate).
        if pool is not None and stage == 0 and self._lane_table.pool_batch[i] >= 0:
            pool.release(i)


_LANE_CLASSES: dict[type, type] = {}


def lane_class(env_class: type[SpacecraftGuidanceEnv]) -> type:
    """``env_class`` as a lane of the batched vector env (made once per class; the package's
    classes at import, so that pickled lanes find theirs by name)."""
    cls = _LANE_CLASSES.get(env_class)
    if cls is None:
        name = f"{env_class.__name__}Lane"
        cls = type(
            name,
            (LaneEnvMixin, env_class),
            {
                "__module__": __name__,
                "__qualname__": name,
                "__doc__": f"A lane of the batched vector env of {env_class.__name__}.",
            },
        )
        globals()[name] = cls
        _LANE_CLASSES[env_class] = cls
    return cls


for _env_class in (SpacecraftGuidanceEnv, *ENVIRONMENT_CLASSES.values()):
    lane_class(_env_class)
