"""BGOE throughput: optimal trajectories per second (backward integration + control at 100 points).

Usage: ``python benchmarks/bgoe_speed.py [scenario ...] [--count N] [--batch B]``. One process,
one core (heyoka's batch mode packs B trajectories in SIMD lanes; the machine's recommended size
is the default). Measures the integration of ``count`` candidates from the nominal's perturbed
final costates (first bundle's perturbation and tf) and the control evaluation; acceptance into
the initial-condition box is reported separately (it depends on the bundle, not on the speed).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from spacegc_envs.expert.bgoe import DEFAULT_BUNDLES, DEFAULT_TOLERANCE, Generator


def measure(
    name: str, count: int, batch: int | None, tolerance: float | None, repeats: int = 3
) -> dict:
    generator = Generator(name, batch_size=batch, tolerance=tolerance or DEFAULT_TOLERANCE)
    bundle = DEFAULT_BUNDLES[name][0]
    rng = np.random.default_rng(0)
    lam = generator.perturbed_final_costates(bundle.perturbation, count, rng)
    duration = bundle.tf_factor * generator.solution.time_of_flight
    generator.integrate(lam[: generator.batch_size], duration)  # warm-up
    # Best of `repeats`: the machine is shared, the fastest run is the least disturbed one.
    elapsed = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        z, ok = generator.integrate(lam, duration)
        arrays = generator.arrays(z[ok], lam[ok], duration)
        elapsed = min(elapsed, time.perf_counter() - start)
    return {
        "scenario": name,
        "batch": generator.batch_size,
        "count": count,
        "seconds": elapsed,
        "per_second": count / elapsed,
        "in_box": float(np.mean(generator.in_box(z))),
        "h_spread_max": float(np.max(arrays["hamiltonian_spread"])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=list(DEFAULT_BUNDLES))
    parser.add_argument("--count", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--tolerance", type=float, default=None, help="default: the generator's")
    args = parser.parse_args()
    for name in args.scenarios:
        r = measure(name, args.count, args.batch, args.tolerance, args.repeats)
        print(
            f"{r['scenario']:>10}: {r['per_second']:8.0f} trajectories/s on one core "
            f"(batch {r['batch']}, {r['count']} in {r['seconds']:.2f} s; "
            f"{100 * r['in_box']:.0f} % in the IC box; max H spread {r['h_spread_max']:.1e})"
        )


if __name__ == "__main__":
    main()
