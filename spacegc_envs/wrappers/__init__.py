"""Gymnasium wrappers: the paper's uncertainties and its reward redistribution.

Uncertainty wrappers, one concern each, composable in any order:

=====================================  ======================================  ===========================
wrapper                                what it does                            control modes
=====================================  ======================================  ===========================
:class:`InitialConditionError` (IC)    uniform +-dr, +-dv per component, +-dm  all (acts through reset
                                                                               options)
:class:`MissedThrust` (ZOH)            outage with probability p per step      all (``set_actuator_error``)
:class:`OrbitDeterminationError` (OD)  uniform errors on the observed r, v     zoh, impulsive; not
                                                                               integrated
:class:`ThrustExecutionError` (EX)     thrust-vector error up to dT            all (``set_actuator_error``)
=====================================  ======================================  ===========================

IC, ZOH and EX are tested in zero-order-hold and integrated mode. OD cannot act in integrated
mode: there the network inside the equations of motion reads the true state, which no wrapper
reaches (it would only perturb the exploration action computed outside).

Common semantics:

* Redraws happen on step boundaries: a period that is not a multiple of the action interval
  redraws at the first step starting at or after each multiple of the period.
* Randomness: at each reset every wrapper derives its own generator from the reset seed (and its
  class), or, when reset is not seeded, from the environment's ``np_random`` (one draw). The same
  seed gives the same episode bit for bit, and each kind of error the same realisation whatever the
  policy and whatever other wrappers are stacked.
* Parameters carry their units (``position_error_m``, ``period_s``, ``probability_per_step``,
  ``thrust_error_fraction`` with 0.1 = 10 %); bad values raise ``ValueError`` naming them.

Every wrapper here is a :class:`SplitStepWrapper` (its step is ``step_after(env.step(
step_before(action)))``), so it also goes on the lanes of the batched vector env:
``gymnasium.make_vec(id, num_envs, lane_wrappers=[lambda env: wrap_uncertainty(env, "EX")])``.

The paper's magnitudes per scenario are in :mod:`spacegc_envs.wrappers.presets`. Reward
redistribution (causal wrapper, the N + D form) is in :mod:`spacegc_envs.wrappers.redistribution`;
its SB3 and TorchRL adapters are in :mod:`spacegc_envs.integrations`.
"""

from spacegc_envs.wrappers._common import SplitStepWrapper
from spacegc_envs.wrappers.initial_conditions import InitialConditionError
from spacegc_envs.wrappers.missed_thrust import MissedThrust
from spacegc_envs.wrappers.orbit_determination import OrbitDeterminationError
from spacegc_envs.wrappers.presets import (
    EVALUATION_KINDS,
    PAPER_PRESETS,
    UNCERTAINTY_KINDS,
    InitialConditionPreset,
    MissedThrustPreset,
    OrbitDeterminationPreset,
    ThrustExecutionPreset,
    UncertaintyPresets,
    get_preset,
    get_presets,
    make_uncertain_env,
    wrap_uncertainty,
)
from spacegc_envs.wrappers.redistribution import (
    RECORD_KEYS,
    TRUNCATION_RULES,
    CausalRewardRedistribution,
    Redistribution,
    RedistributionRecorder,
    redistribute_episode,
    redistribute_rewards,
    returns_to_go,
)
from spacegc_envs.wrappers.thrust_execution import ThrustExecutionError, sample_thrust_error

__all__ = [
    "EVALUATION_KINDS",
    "PAPER_PRESETS",
    "RECORD_KEYS",
    "TRUNCATION_RULES",
    "UNCERTAINTY_KINDS",
    "CausalRewardRedistribution",
    "InitialConditionError",
    "InitialConditionPreset",
    "MissedThrust",
    "MissedThrustPreset",
    "OrbitDeterminationError",
    "OrbitDeterminationPreset",
    "Redistribution",
    "RedistributionRecorder",
    "SplitStepWrapper",
    "ThrustExecutionError",
    "ThrustExecutionPreset",
    "UncertaintyPresets",
    "get_preset",
    "get_presets",
    "make_uncertain_env",
    "redistribute_episode",
    "redistribute_rewards",
    "returns_to_go",
    "sample_thrust_error",
    "wrap_uncertainty",
]
