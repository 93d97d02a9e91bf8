"""The paper's uncertainty magnitudes (Table "Stochastic Errors Introduced"), as data records.

One :class:`UncertaintyPresets` record per scenario holds one record per kind of error and the
evaluation action interval dt_ZOH at which the paper ran its zero-order-hold Monte Carlo:

=========================== ============ ============ ========== ==========
value                       GTOC11       Earth-Mars   Psyche     67P
=========================== ============ ============ ========== ==========
IC  position, per component 500,000 km   100,000 km   165 m      4.5 km
IC  velocity, per component 250 m/s      50 m/s       8.5 m/s    0.5 m/s
IC  mass                    - (no mass)  0 %          10 %       5 %
ZOH dt_ZOH (action step)    1 day        1 day        15 s       1 min
ZOH outage probability/step 1/365.25     1/365.25     1/15       1/90
ZOH outage duration         7 days       7 days       1 min      5 min
OD  position, per component 50,000 km    10,000 km    25 m       5 m
OD  velocity, per component 25 m/s       5 m/s        1 m/s      0.1 m/s
OD  redraw period           28 days      28 days      1 min      5 min
EX  thrust error            10 %         10 %         5 %        5 %
EX  redraw period           28 days      28 days      1 min      5 min
=========================== ============ ============ ========== ==========

:func:`wrap_uncertainty` applies one kind to an environment made with the preset's
``evaluation_action_interval_s`` (``make_uncertain_env`` does both).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from spacegc_envs.scenarios import DAY_S, get_scenario
from spacegc_envs.wrappers.initial_conditions import InitialConditionError
from spacegc_envs.wrappers.missed_thrust import MissedThrust
from spacegc_envs.wrappers.orbit_determination import OrbitDeterminationError
from spacegc_envs.wrappers.thrust_execution import ThrustExecutionError

KM = 1e3
MINUTE_S = 60.0

# The kinds of the paper's Monte Carlo, in its table order; "nominal" adds no error.
UNCERTAINTY_KINDS = ("IC", "ZOH", "OD", "EX")
EVALUATION_KINDS = ("nominal", *UNCERTAINTY_KINDS)


@dataclass(frozen=True)
class InitialConditionPreset:
    """IC: uniform errors per component about the nominal initial state."""

    position_error_m: float
    velocity_error_m_s: float
    mass_error_fraction: float

    def wrap(self, env: gym.Env) -> gym.Env:
        return InitialConditionError(env, **dataclasses.asdict(self))


@dataclass(frozen=True)
class MissedThrustPreset:
    """ZOH: thrust outages starting with a probability per action step."""

    probability_per_step: float
    outage_duration_s: float

    def wrap(self, env: gym.Env) -> gym.Env:
        return MissedThrust(env, **dataclasses.asdict(self))


@dataclass(frozen=True)
class OrbitDeterminationPreset:
    """OD: uniform errors per component on the observed state, redrawn every period."""

    position_error_m: float
    velocity_error_m_s: float
    period_s: float

    def wrap(self, env: gym.Env) -> gym.Env:
        return OrbitDeterminationError(env, **dataclasses.asdict(self))


@dataclass(frozen=True)
class ThrustExecutionPreset:
    """EX: a relative thrust-vector error of magnitude up to a fraction, redrawn every period."""

    thrust_error_fraction: float
    period_s: float

    def wrap(self, env: gym.Env) -> gym.Env:
        return ThrustExecutionError(env, **dataclasses.asdict(self))


@dataclass(frozen=True)
class UncertaintyPresets:
    """All of one scenario's uncertainty magnitudes, and its evaluation action interval."""

    scenario: str
    evaluation_action_interval_s: float
    initial_conditions: InitialConditionPreset
    missed_thrust: MissedThrustPreset
    orbit_determination: OrbitDeterminationPreset
    thrust_execution: ThrustExecutionPreset

    def of_kind(self, kind: str):
        """The record of one kind (``"IC"``, ``"ZOH"``, ``"OD"``, ``"EX"``; any case)."""
        return getattr(self, _KIND_FIELDS[_normalise_kind(kind)])

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_KIND_FIELDS = {
    "IC": "initial_conditions",
    "ZOH": "missed_thrust",
    "OD": "orbit_determination",
    "EX": "thrust_execution",
}


def _normalise_kind(kind: str) -> str:
    key = str(kind).upper()
    if key not in _KIND_FIELDS:
        raise ValueError(f"unknown uncertainty kind {kind!r}; known kinds are {UNCERTAINTY_KINDS}")
    return key


PAPER_PRESETS: dict[str, UncertaintyPresets] = {
    "gtoc11": UncertaintyPresets(
        scenario="gtoc11",
        evaluation_action_interval_s=1 * DAY_S,
        # GTOC11 has no mass state (infinite Isp): the paper's "-".
        initial_conditions=InitialConditionPreset(500_000 * KM, 250.0, 0.0),
        missed_thrust=MissedThrustPreset(1 / 365.25, 7 * DAY_S),
        orbit_determination=OrbitDeterminationPreset(50_000 * KM, 25.0, 28 * DAY_S),
        thrust_execution=ThrustExecutionPreset(0.10, 28 * DAY_S),
    ),
    "earth_mars": UncertaintyPresets(
        scenario="earth_mars",
        evaluation_action_interval_s=1 * DAY_S,
        initial_conditions=InitialConditionPreset(100_000 * KM, 50.0, 0.0),
        missed_thrust=MissedThrustPreset(1 / 365.25, 7 * DAY_S),
        orbit_determination=OrbitDeterminationPreset(10_000 * KM, 5.0, 28 * DAY_S),
        thrust_execution=ThrustExecutionPreset(0.10, 28 * DAY_S),
    ),
    "psyche": UncertaintyPresets(
        scenario="psyche",
        evaluation_action_interval_s=15.0,
        initial_conditions=InitialConditionPreset(165.0, 8.5, 0.10),
        missed_thrust=MissedThrustPreset(1 / 15, 1 * MINUTE_S),
        orbit_determination=OrbitDeterminationPreset(25.0, 1.0, 1 * MINUTE_S),
        thrust_execution=ThrustExecutionPreset(0.05, 1 * MINUTE_S),
    ),
    "67p": UncertaintyPresets(
        scenario="67p",
        evaluation_action_interval_s=1 * MINUTE_S,
        initial_conditions=InitialConditionPreset(4.5 * KM, 0.5, 0.05),
        missed_thrust=MissedThrustPreset(1 / 90, 5 * MINUTE_S),
        orbit_determination=OrbitDeterminationPreset(5.0, 0.1, 5 * MINUTE_S),
        thrust_execution=ThrustExecutionPreset(0.05, 5 * MINUTE_S),
    ),
}


def get_presets(scenario) -> UncertaintyPresets:
    """The paper's presets of a scenario (its name or its :class:`Scenario` record)."""
    key = str(getattr(scenario, "name", scenario)).lower().replace("-", "_")
    if key not in PAPER_PRESETS:
        raise ValueError(
            f"no uncertainty presets for scenario {scenario!r}; known are {sorted(PAPER_PRESETS)}"
        )
    return PAPER_PRESETS[key]


def scenario_name_of_env_id(env_id: str, **kwargs: Any) -> str:
    """The scenario name behind a registered id, without building the environment."""
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id)
    scenario = kwargs.get("scenario", spec.kwargs.get("scenario"))
    if scenario is None:
        entry = spec.entry_point
        creator = load_env_creator(entry) if isinstance(entry, str) else entry
        scenario = getattr(creator, "default_scenario", None)
    if scenario is None:
        raise ValueError(f"{env_id!r} is not a SpaceGC environment id (no scenario)")
    return get_scenario(scenario).name


def get_preset(scenario, kind: str):
    """The paper's record of one kind for one scenario, e.g. ``get_preset("gtoc11", "OD")``."""
    return get_presets(scenario).of_kind(kind)


def wrap_uncertainty(env: gym.Env, kind: str, preset=None) -> gym.Env:
    """``env`` with one kind of error (``"nominal"`` returns it unchanged).

    ``preset`` defaults to the paper's record for the env's scenario. The env should have been
    made with the preset's ``evaluation_action_interval_s`` to reproduce the paper's setting (a
    wrapper cannot change the action interval of an existing environment).
    """
    if str(kind).lower() == "nominal":
        return env
    if preset is None:
        preset = get_preset(env.unwrapped.scenario.name, kind)
    else:
        _normalise_kind(kind)
    return preset.wrap(env)


def make_uncertain_env(
    env_id: str, kind: str, presets: UncertaintyPresets | None = None, **kwargs: Any
) -> gym.Env:
    """``gymnasium.make(env_id, action_interval_s=dt_ZOH, **kwargs)`` wrapped with one kind.

    ``action_interval_s`` in ``kwargs`` overrides the preset's evaluation interval dt_ZOH.
    """
    presets = presets or get_presets(scenario_name_of_env_id(env_id, **kwargs))
    kwargs.setdefault("action_interval_s", presets.evaluation_action_interval_s)
    env = gym.make(env_id, **kwargs)
    preset = None if str(kind).lower() == "nominal" else presets.of_kind(kind)
    return wrap_uncertainty(env, kind, preset)
