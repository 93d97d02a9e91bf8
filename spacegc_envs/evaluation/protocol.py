"""The benchmark protocol: how a policy is flown and scored, versioned so that results can be cited.

Protocol ``paper-v1`` (the paper's evaluation, for any policy), per environment:

=========  ==========================  ==========================================================
kind       episodes                    how the policy flies
=========  ==========================  ==========================================================
nominal    1 (no randomness)           a G&CNET inside the equations of motion (``integrated``
                                       mode, its file's weights, the pure network: no exploration
                                       perturbation); any other policy in zero-order hold at the
                                       preset's dt_ZOH
IC         ``samples`` (200)           as nominal, from initial conditions perturbed uniformly by
                                       the preset's +-dr, +-dv (+-dm)
ZOH        ``samples``                 zero-order hold at dt_ZOH, each step's thrust missed with
                                       the preset's probability (missed thrust)
OD         ``samples``                 zero-order hold at dt_ZOH, observations with the preset's
                                       orbit-determination errors
EX         ``samples``                 zero-order hold at dt_ZOH, thrust-execution errors
=========  ==========================  ==========================================================

The presets (magnitudes and dt_ZOH per environment) are the paper's, in
:mod:`spacegc_envs.wrappers.presets`. An episode ends on the environment's own events and limits.

Scores, per kind: the share of episodes converged in position (``r``: e_r within the scenario's
c_r) and in full state (``x``: e_r within c_r and e_v within c_v), each with its 95 % Wilson score
interval, and the optimality residual against the scenario's reference optimum (time objective:
100 (t_f - t_f*) / t_f*; mass objective: 100 (m_f* - m_f) / m_f*), mean and median over the
episodes converged in full state.

Seeds. Sample ``i`` of kind ``k`` in split ``s`` resets its environment with

    seed = SPLIT_SEED_OFFSETS[s] + SeedSequence([SPLIT_BASE_SEEDS[s], KIND_CODES[k], i])
                                     .generate_state(1)[0] % 2**30

so the ``dev`` split (for tuning) lies in [2^30, 2^31), the ``test`` split (what the leaderboard
reports) in [2^31, 2^31 + 2^30): disjoint by construction, and disjoint from every seed below
2^30, the range the training scripts keep to (:data:`TRAINING_SEED_LIMIT`). Every wrapper derives
its generator from the reset seed, so a realisation depends only on (split, kind, sample): the
same for every policy, process count and machine.

Any change to what is flown, how it is scored or which seeds are used makes a new protocol
version; records carry the version they were made under, and the leaderboard refuses to rank
records of different versions together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spacegc_envs.wrappers.presets import EVALUATION_KINDS

# Seeds below this are for training and tuning (the baselines keep to them); the protocol's
# splits lie above it.
TRAINING_SEED_LIMIT = 2**30
SPLIT_SEED_OFFSETS = {"dev": 2**30, "test": 2**31}
SPLIT_BASE_SEEDS = {"dev": 20261216, "test": 31415926}
SPLITS = tuple(SPLIT_SEED_OFFSETS)
KIND_CODES = {kind: code for code, kind in enumerate(EVALUATION_KINDS)}


@dataclass(frozen=True)
class Protocol:
    """A version of the benchmark protocol (see the module docstring for ``paper-v1``)."""

    name: str
    kinds: tuple[str, ...]
    samples: int
    # Kinds flown with a G&CNET inside the equations of motion (other kinds: zero-order hold).
    integrated_kinds: tuple[str, ...]

    def seed(self, split: str, kind: str, sample: int) -> int:
        """The reset seed of sample ``sample`` of ``kind`` in ``split``."""
        if split not in SPLIT_SEED_OFFSETS:
            raise ValueError(f"unknown split {split!r}; use one of {SPLITS}")
        if kind not in KIND_CODES:
            raise ValueError(f"unknown kind {kind!r}; use one of {EVALUATION_KINDS}")
        if not (isinstance(sample, int | np.integer) and sample >= 0):
            raise ValueError(f"sample must be a non-negative int, got {sample!r}")
        state = np.random.SeedSequence(
            [SPLIT_BASE_SEEDS[split], KIND_CODES[kind], int(sample)]
        ).generate_state(1)[0]
        return SPLIT_SEED_OFFSETS[split] + int(state) % TRAINING_SEED_LIMIT

    def seeds(self, split: str, samples: int | None = None) -> dict[str, list[int]]:
        """Every reset seed of ``split``, per kind (the nominal case: one)."""
        n = self.samples if samples is None else samples
        return {
            kind: [self.seed(split, kind, i) for i in range(1 if kind == "nominal" else n)]
            for kind in self.kinds
        }


PAPER_V1 = Protocol(
    name="paper-v1",
    kinds=EVALUATION_KINDS,
    samples=200,
    integrated_kinds=("nominal", "IC"),
)
PROTOCOLS = {PAPER_V1.name: PAPER_V1}
CURRENT_PROTOCOL = PAPER_V1


def get_protocol(name: str) -> Protocol:
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; known protocols are {sorted(PROTOCOLS)}")
    return PROTOCOLS[name]
