"""What heyoka's tolerance changes in the benchmark protocol's own episodes (issue 14, item 2).

    python benchmarks/tolerance_protocol.py --envs psyche 67p earth_mars gtoc11 \
        --tolerances 1e-10 1e-8 --samples 200 --split test

For each environment and tolerance, the protocol's episodes of one split are flown twice, at the
environment's default tolerance and at the candidate (``gymnasium.make(id,
integrator_tolerance=t)``), with the policy the leaderboard ranks for that case (``--policy``,
default the package's shipped BC network, else ``zemzev``) and the protocol's flight modes
(nominal and IC inside the dynamics, ZOH, OD and EX in zero-order hold at the preset's dt_ZOH).
Per kind it prints how many outcomes and convergence verdicts differ, how many episodes are the
same bit for bit (every recorded figure equal), and the largest differences of the return, of the
final position error (m) and of the final velocity error (m/s); and per tolerance the CPU seconds
of the whole split (one process, ``time.process_time``, after an untimed sample that compiles the
environments; making them again from heyoka's in-memory cache is included).

``--mode zoh`` (default) changes the tolerance of the zero-order-hold kinds only, the default of
the environment's zero-order-hold mode being what it measures; ``--mode integrated`` that of the
kinds flown inside the dynamics.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

from spacegc_envs.evaluation.protocol import CURRENT_PROTOCOL, SPLITS
from spacegc_envs.evaluation.runner import evaluate
from spacegc_envs.policies import available
from spacegc_envs.scenarios import env_id_argument
from spacegc_envs.wrappers.presets import scenario_name_of_env_id

FIGURES = ("episode_return", "position_error_m", "velocity_error_m_s")
EXACT = ("outcome", "steps", "time_of_flight_s", "final_mass_fraction", *FIGURES)


def _policy_of(env_id: str, requested: str | None) -> str:
    if requested is not None:
        return requested
    return "bc" if ("bc", scenario_name_of_env_id(env_id)) in available() else "zemzev"


def fly_split(env_id, policy, kinds, samples, split, tolerance, env_kwargs=None):
    """(results by (kind, sample), CPU s) of one split flown at ``tolerance`` (None: default),
    with ``env_kwargs`` besides."""
    env_kwargs = dict(env_kwargs or {})
    if tolerance is not None:
        env_kwargs["integrator_tolerance"] = tolerance
    integrated_kinds = tuple(k for k in kinds if k in CURRENT_PROTOCOL.integrated_kinds)

    def run(n):
        return evaluate(
            policy,
            env_id,
            kinds=kinds,
            samples=n,
            processes=1,
            env_kwargs=env_kwargs,
            progress=False,
            record_trajectories=False,
            integrated_kinds=integrated_kinds,
            sample_seeds=lambda kind, i: CURRENT_PROTOCOL.seed(split, kind, i),
        )

    run(1)  # compiles (heyoka keeps it in memory), so that the timed run measures the flights
    start = time.process_time()
    result = run(samples)
    return {(r.kind, r.sample): r for r in result.results}, time.process_time() - start


def compare(reference: dict, candidate: dict, kinds) -> list[dict]:
    rows = []
    for kind in kinds:
        pairs = [(reference[k], candidate[k]) for k in reference if k[0] == kind]
        row = {"kind": kind, "episodes": len(pairs)}
        row["outcomes differ"] = sum(a.outcome != b.outcome for a, b in pairs)
        row["verdicts differ"] = sum(
            (a.converged_position, a.converged) != (b.converged_position, b.converged)
            for a, b in pairs
        )
        row["bit for bit"] = sum(
            all(getattr(a, f) == getattr(b, f) for f in EXACT) for a, b in pairs
        )
        for figure in FIGURES:
            row[figure] = max(abs(getattr(a, figure) - getattr(b, figure)) for a, b in pairs)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", type=env_id_argument, required=True)
    parser.add_argument("--tolerances", nargs="+", type=float, required=True)
    parser.add_argument("--samples", type=int, default=CURRENT_PROTOCOL.samples)
    parser.add_argument("--split", choices=SPLITS, default="test")
    parser.add_argument("--policy", default=None, help="default: bc where shipped, else zemzev")
    parser.add_argument("--mode", choices=("zoh", "integrated"), default="zoh")
    args = parser.parse_args(argv)
    if args.samples < 1 or not all(0.0 < t < 1.0 for t in args.tolerances):
        parser.error("--samples must be positive and every tolerance in (0, 1)")
    integrated = args.mode == "integrated"
    kinds = tuple(
        k for k in CURRENT_PROTOCOL.kinds if (k in CURRENT_PROTOCOL.integrated_kinds) == integrated
    )
    print(f"# {' '.join(sys.argv)}")
    print(f"# {platform.node()} {platform.machine()} python {platform.python_version()}")
    for env_id in args.envs:
        policy = _policy_of(env_id, args.policy)
        if integrated and policy == "zemzev":
            print(f"{env_id}: no shipped network to fly inside the dynamics; skipped")
            continue
        reference, cpu0 = fly_split(env_id, policy, kinds, args.samples, args.split, None)
        steps = sum(r.steps for r in reference.values())
        print(f"\n## {env_id}, policy {policy}, kinds {', '.join(kinds)}, {args.split} split")
        print(f"default tolerance: {cpu0:.1f} CPU s, {1e6 * cpu0 / steps:.1f} us/step")
        header = ["tolerance", "CPU s", "us/step", "kind", "episodes", "outcomes differ"]
        header += ["verdicts differ", "bit for bit", "max |d return|", "max |d e_r| m"]
        header += ["max |d e_v| m/s"]
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for tolerance in args.tolerances:
            candidate, cpu = fly_split(env_id, policy, kinds, args.samples, args.split, tolerance)
            for row in compare(reference, candidate, kinds):
                cells = [f"{tolerance:.0e}", f"{cpu:.1f}", f"{1e6 * cpu / steps:.1f}"]
                cells += [row["kind"], str(row["episodes"]), str(row["outcomes differ"])]
                cells += [str(row["verdicts differ"]), str(row["bit for bit"])]
                cells += [f"{row[f]:.1e}" for f in FIGURES]
                print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
