"""Monte Carlo evaluation of the ZEM/ZEV reference law (no training needed), from Python.

    python examples/evaluate_zemzev.py [--samples 20] [--env SpaceGC/EarthMars-v0]

The same as ``spacegc-envs evaluate --env SpaceGC/EarthMars-v0 --policy zemzev --samples 20``:
the nominal case and the paper's four uncertainty kinds (IC, ZOH, OD, EX) on fixed seeds,
printed as the paper's tables, with the trajectory bundle under IC errors written to a PNG.
"""

from __future__ import annotations

import argparse

from spacegc_envs.evaluation import ZemZevPolicy, evaluate, plot_bundle, provenance, to_markdown


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SpaceGC/EarthMars-v0")
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--png", default="zemzev_ic_bundle.png")
    args = parser.parse_args()
    result = evaluate(ZemZevPolicy(), args.env, samples=args.samples)
    print(to_markdown(result, provenance(result)))
    if plot_bundle(result, args.png):
        print(f"trajectory bundle under IC errors: {args.png}")


if __name__ == "__main__":
    main()
