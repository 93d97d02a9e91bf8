"""BGOE throughput: optimal trajectories per second (backward integration + control at 100 points).

Usage: ``python benchmarks/bgoe_speed.py [scenario ...] [--count N] [--batch B] [--tolerance T]
[--no-fast-math] [--previous]``. One process, one core (heyoka's batch mode packs B trajectories
in SIMD lanes). Measures the integration of ``count`` candidates from the nominal's perturbed
final costates (first bundle's perturbation and tf) and the stored arrays (control evaluation at
the samples, float32 conversion); acceptance into the initial-condition box is reported
separately (it depends on the bundle, not on the speed).

Two rates, best of ``--repeats``: per CPU second of this process (``time.process_time``: the
per-core figure, robust on a shared machine) and per wall-clock second. ``--previous`` also
measures the former defaults (tol 1e-12, no fast math) in the same run, interleaved, for a fair
comparison on a loaded machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from spacegc_envs.expert.bgoe import (
    DEFAULT_BUNDLES,
    DEFAULT_FAST_MATH,
    DEFAULT_TOLERANCE,
    Generator,
)


def measure(
    name: str,
    count: int,
    batch: int | None,
    configurations: list[tuple[float, bool]],
    repeats: int = 3,
) -> list[dict]:
    generators = [
        Generator(name, batch_size=batch, tolerance=tol, fast_math=fm) for tol, fm in configurations
    ]
    bundle = DEFAULT_BUNDLES[name][0]
    rng = np.random.default_rng(0)
    lam = generators[0].perturbed_final_costates(bundle.perturbation, count, rng)
    duration = bundle.tf_factor * generators[0].solution.time_of_flight
    for g in generators:
        g.integrate(lam[: g.batch_size], duration)  # warm-up
    cpu = [float("inf")] * len(generators)
    wall = [float("inf")] * len(generators)
    last = [None] * len(generators)
    # Best of `repeats`, configurations interleaved: the machine is shared.
    for _ in range(repeats):
        for k, g in enumerate(generators):
            start, start_cpu = time.perf_counter(), time.process_time()
            z, ok = g.integrate(lam, duration)
            arrays = g.arrays(z[ok], lam[ok], duration)
            cpu[k] = min(cpu[k], time.process_time() - start_cpu)
            wall[k] = min(wall[k], time.perf_counter() - start)
            last[k] = (z, arrays)
    reference = last[0][0]
    out = []
    for k, g in enumerate(generators):
        z, arrays = last[k]
        out.append(
            {
                "scenario": name,
                "tolerance": configurations[k][0],
                "fast_math": configurations[k][1],
                "batch": g.batch_size,
                "count": count,
                "per_cpu_second": count / cpu[k],
                "per_wall_second": count / wall[k],
                "in_box": float(np.mean(g.in_box(z))),
                "h_spread_max": float(np.max(arrays["hamiltonian_spread"])),
                "max_state_difference": float(
                    np.nanmax(np.abs(z[:, :, : g.n] - reference[:, :, : g.n]))
                ),
            }
        )
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=list(DEFAULT_BUNDLES))
    parser.add_argument("--count", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE)
    parser.add_argument("--no-fast-math", action="store_true")
    parser.add_argument(
        "--previous", action="store_true", help="also the former defaults (tol 1e-12, no fast math)"
    )
    args = parser.parse_args(argv)
    configurations = [(args.tolerance, DEFAULT_FAST_MATH and not args.no_fast_math)]
    if args.previous:
        configurations.append((1e-12, False))
    for name in args.scenarios:
        for r in measure(name, args.count, args.batch, configurations, args.repeats):
            print(
                f"{r['scenario']:>10} tol {r['tolerance']:.0e} fast_math {r['fast_math']!s:>5}: "
                f"{r['per_cpu_second']:7.0f} /CPU-s, {r['per_wall_second']:7.0f} /wall-s "
                f"(batch {r['batch']}, {r['count']}; {100 * r['in_box']:.0f} % in the IC box; "
                f"max H spread {r['h_spread_max']:.1e}; max |state - first row's| "
                f"{r['max_state_difference']:.1e})"
            )


if __name__ == "__main__":
    main()
