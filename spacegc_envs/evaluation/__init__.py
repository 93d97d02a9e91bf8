"""Monte Carlo evaluation of a policy: the paper's nominal and stochastic tables, plots, provenance.

From Python::

    from spacegc_envs.evaluation import evaluate, to_markdown
    result = evaluate("zemzev", "SpaceGC/EarthMars-v0", samples=20)
    print(to_markdown(result))

Command line: ``spacegc-envs evaluate --env SpaceGC/EarthMars-v0 --policy zemzev``. See
:mod:`~spacegc_envs.evaluation.runner` for the seeds and the parallel runs,
:mod:`~spacegc_envs.evaluation.policies` for the policies it takes (and the extension point for saved
G&CNETs), :mod:`~spacegc_envs.evaluation.tables` for the tables.
"""

from spacegc_envs.evaluation.plots import plot_bundle
from spacegc_envs.evaluation.policies import (
    POLICY_LOADERS,
    CallablePolicy,
    ConstantPolicy,
    PolicySpec,
    SB3Policy,
    ZemZevPolicy,
    register_policy_loader,
    resolve_policy,
    sb3_model_policy,
)
from spacegc_envs.evaluation.provenance import provenance
from spacegc_envs.evaluation.runner import (
    DEFAULT_SAMPLES,
    DEFAULT_SEED,
    EvaluationResult,
    SampleResult,
    evaluate,
    run_sample,
    sample_seed,
)
from spacegc_envs.evaluation.tables import to_json_dict, to_markdown

__all__ = [
    "DEFAULT_SAMPLES",
    "DEFAULT_SEED",
    "POLICY_LOADERS",
    "CallablePolicy",
    "ConstantPolicy",
    "EvaluationResult",
    "PolicySpec",
    "SB3Policy",
    "SampleResult",
    "ZemZevPolicy",
    "evaluate",
    "plot_bundle",
    "provenance",
    "register_policy_loader",
    "resolve_policy",
    "run_sample",
    "sample_seed",
    "sb3_model_policy",
    "to_json_dict",
    "to_markdown",
]
