"""``spacegc-envs generate``: write a BGOE dataset of optimal trajectories for behavioural cloning.

Example: ``spacegc-envs generate psyche --out data/psyche --quick`` (a few hundred trajectories
per bundle, seconds); without ``--quick`` the paper's bundle sizes (minutes to hours).
``--format minari`` also writes the dataset as a Minari dataset (``--dataset-id``, default
``spacegc/<scenario>-bgoe-v0``), in the environment's conventions: see
:mod:`spacegc_envs.expert.minari_export`. ``--plot PNG`` draws the bundles
(:mod:`spacegc_envs.expert.bgoe_plot`).
"""

from __future__ import annotations

import argparse
import os

from spacegc_envs.scenarios import resolve_scenario_name

QUICK_COUNT = 200


def _scenario_or_file(text: str) -> str:
    """A scenario name (any spelling of it or of its id), or an existing solution file."""
    try:
        return resolve_scenario_name(text)
    except ValueError as error:
        if os.path.isfile(text):
            return text
        raise argparse.ArgumentTypeError(f"{error}, or a solution .json file") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario",
        type=_scenario_or_file,
        help="scenario name or environment id (gtoc11, earth_mars, psyche, 67p, "
        "SpaceGC/Psyche-v0, ...), or a solution .json file",
    )
    parser.add_argument("--out", required=True, help="output directory (created)")
    parser.add_argument(
        "--quick", action="store_true", help=f"{QUICK_COUNT} trajectories per bundle"
    )
    parser.add_argument("--count", type=int, default=None, help="trajectories per bundle")
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="random seed of the bundle perturbations (default 0; same seed, same data)",
    )
    parser.add_argument(
        "--box-filling",
        type=int,
        default=0,
        metavar="COUNT",
        help="also COUNT trajectories whose starts are aimed uniformly over the initial-condition "
        "box (mass cases; random costate perturbations cover only a thin sheet of it)",
    )
    parser.add_argument("--chunk-size", type=int, default=50_000, help="rows per chunk file")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--format",
        choices=("npz", "minari"),
        default="npz",
        help="npz (default): the chunks and manifest in --out; minari: those, and from them a "
        "Minari dataset (episodes in the environment's observation, action and reward "
        "conventions) for offline-RL and imitation libraries",
    )
    parser.add_argument(
        "--plot",
        default=None,
        metavar="PNG",
        help="also draw the bundles (trajectories and controls) into this PNG",
    )
    parser.add_argument(
        "--dataset-id",
        default=None,
        help="Minari dataset id, (namespace/)name-v(version) (default spacegc/<scenario>-bgoe-v0)",
    )
    parser.add_argument(
        "--minari-root",
        default=None,
        help="folder of Minari datasets to write into (default $MINARI_DATASETS_PATH, else "
        "~/.minari/datasets)",
    )


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from spacegc_envs.expert.bgoe import DEFAULT_BUNDLES, Bundle, bundle_kind, generate
    from spacegc_envs.expert.solutions import load_solution

    if args.format != "minari" and (args.dataset_id or args.minari_root):
        raise ValueError("--dataset-id and --minari-root go with --format minari")
    if args.format == "minari":
        from spacegc_envs.expert.minari_export import require_minari

        require_minari()
    solution = load_solution(args.scenario)
    bundles = DEFAULT_BUNDLES[solution.scenario]
    count = QUICK_COUNT if args.quick else args.count
    if count is not None:
        if count < 1:
            raise ValueError(f"--count must be >= 1, got {count!r}")
        bundles = tuple(replace(b, count=count) for b in bundles)
    if args.box_filling < 0:
        raise ValueError(f"--box-filling must be >= 0, got {args.box_filling!r}")
    if args.box_filling:
        bundles = (*bundles, Bundle(0.0, 1.0, args.box_filling, start_box_fraction=1.0))
    manifest = generate(
        solution,
        args.out,
        bundles=bundles,
        seed=args.seed,
        chunk_size=args.chunk_size,
        progress=not args.no_progress,
    )
    total = sum(c["rows"] for c in manifest["chunks"])
    print(f"wrote {total} trajectories in {len(manifest['chunks'])} chunk(s) to {args.out}")
    for b in manifest["bundles"]:
        rate = b["qualified"] / max(b["attempted"], 1)
        print(
            f"  bundle {bundle_kind(b)}, tf x {b['tf_factor']:g}: "
            f"{b['accepted']} kept; {100 * rate:.1f} % of {b['attempted']} candidates qualified"
        )
    if args.plot:
        from spacegc_envs.expert.bgoe_plot import plot_dataset

        print(f"wrote {plot_dataset(args.out, args.plot)}")
    if args.format == "minari":
        from spacegc_envs.expert.minari_export import export

        dataset_id = args.dataset_id or f"spacegc/{solution.scenario.replace('_', '-')}-bgoe-v0"
        dataset = export(args.out, dataset_id, root=args.minari_root)
        print(
            f"wrote Minari dataset {dataset_id}: {dataset.total_episodes} episodes, "
            f"{dataset.total_steps} steps, in {dataset.storage.data_path.parent}"
        )
    return 0
