"""``spacegc-envs evaluate``: the Monte Carlo evaluation from the command line.

Example (the README's table)::

    spacegc-envs evaluate --env SpaceGC/EarthMars-v0 --policy zemzev --samples 20 --output-dir out

writes ``results.md``, ``results.json`` (tables, every sample, provenance) and ``ic_bundle.png``
to the output directory and prints the Markdown.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from spacegc_envs.scenarios import env_id_argument
from spacegc_envs.wrappers.presets import EVALUATION_KINDS


def _key_value(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from spacegc_envs.evaluation.runner import DEFAULT_SAMPLES, DEFAULT_SEED

    parser.add_argument(
        "--env",
        required=True,
        type=env_id_argument,
        metavar="ENV",
        help="environment id or scenario name (SpaceGC/EarthMars-v0 or earth_mars, gtoc11, ...)",
    )
    parser.add_argument(
        "--policy",
        required=True,
        help="'zemzev' (the reference ZEM/ZEV law), an SB3 model (PATH.zip or sb3:PATH), or "
        "gcnet:PATH (a saved G&CNET, .npz)",
    )
    parser.add_argument(
        "--sb3-algorithm", default="PPO", help="SB3 algorithm class of a .zip model (default PPO)"
    )
    parser.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"samples per uncertainty kind (default {DEFAULT_SAMPLES})",
    )
    parser.add_argument(
        "--kinds",
        default=",".join(EVALUATION_KINDS),
        help=f"comma-separated subset of {','.join(EVALUATION_KINDS)}",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help=f"base seed (default {DEFAULT_SEED}; keep it to compare policies)",
    )
    parser.add_argument(
        "--processes",
        type=int,
        default=None,
        help="worker processes (default: CPU count; 1: in this process)",
    )
    parser.add_argument(
        "--action-interval-s",
        type=float,
        default=None,
        help="action interval (default: the preset's dt_ZOH)",
    )
    parser.add_argument(
        "--env-kwarg",
        type=_key_value,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra gymnasium.make keyword (JSON value), repeatable",
    )
    parser.add_argument(
        "--reference-time-of-flight-s",
        type=float,
        default=None,
        help="reference optimum time of flight (default: the scenario's)",
    )
    parser.add_argument(
        "--reference-final-mass-fraction",
        type=float,
        default=None,
        help="reference optimum m_f/m0 (default: the scenario's)",
    )
    parser.add_argument(
        "--output-dir",
        default=None,
        help="where to write results.md/.json and ic_bundle.png (default: evaluation-<scenario>)",
    )
    parser.add_argument("--no-plot", action="store_true", help="skip the trajectory-bundle PNG")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from spacegc_envs.evaluation.plots import plot_bundle
    from spacegc_envs.evaluation.policies import resolve_policy
    from spacegc_envs.evaluation.provenance import provenance
    from spacegc_envs.evaluation.runner import evaluate
    from spacegc_envs.evaluation.tables import to_json_dict, to_markdown

    try:
        policy = resolve_policy(args.policy, sb3_algorithm=args.sb3_algorithm)
        result = evaluate(
            policy,
            args.env,
            kinds=[k for k in args.kinds.split(",") if k.strip()],
            samples=args.samples,
            seed=args.seed,
            processes=args.processes,
            action_interval_s=args.action_interval_s,
            env_kwargs=dict(args.env_kwarg),
            progress=not args.no_progress,
            reference_time_of_flight_s=args.reference_time_of_flight_s,
            reference_final_mass_fraction=args.reference_final_mass_fraction,
        )
    except NotImplementedError as error:  # a policy or kind this scenario does not support
        print(f"spacegc-envs evaluate: error: {error}", file=sys.stderr)
        return 2
    output = args.output_dir or f"evaluation-{result.scenario.name}"
    os.makedirs(output, exist_ok=True)
    options = {k: v for k, v in vars(args).items() if not k.startswith("_") and k != "command"}
    record = provenance(result, command={"command": "spacegc-envs evaluate", "options": options})
    markdown = to_markdown(result, record)
    with open(os.path.join(output, "results.md"), "w") as handle:
        handle.write(markdown)
    with open(os.path.join(output, "results.json"), "w") as handle:
        json.dump(to_json_dict(result, record), handle, indent=1)
    if not args.no_plot and "IC" in result.kinds:
        plot_bundle(result, os.path.join(output, "ic_bundle.png"))
    print(markdown)
    print(f"written to {output}/ ({result.wall_time_s:.1f} s, {result.processes} process(es))")
    return 0
