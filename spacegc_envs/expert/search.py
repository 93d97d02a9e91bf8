"""``spacegc-envs search-families``: 67P's extremal families in tf, and which of them the
environment would score as converged.

67P's problem (point-mass gravity, fixed tf, no altitude constraint) has several families of
extremals, told apart by how many times they turn about the comet in the body frame (0.5 and 1.5
revolutions). Along each, m_f(tf) is smooth, but whether the trajectory is a landing depends on
the surface: it may pass through the nucleus, or dip below the event level (the model's level
set through the target) before the end, so that the environment's event fires early, away from
the target. This module follows each family by continuation in tf at eps = 1e-7 (secant
predictor, adaptive step) from a stored extremal and records at every converged point m_f/m0,
the minimum altitude on the shipped model, the body-frame revolutions, and where the event first
fires (:func:`spacegc_envs.expert.surface.check_extremal`: distance and speed relative to the
target, within c_r = 5 m and c_v = 0.05 m/s or not). Where the verdict changes between two
points, the boundary tf is bisected. Results: ``spacegc_envs/expert/families/67p_<family>.json``;
the plot: ``docs/67p_families.png`` (m_f against tf, the converged parts marked).

The extremal nominal (``--write-reference TF_H``): the extremal of a family at that tf, re-solved
by continuation from the nearest recorded point, checked and written as ``solutions/67p.json``.
The scenario's reference is no extremal: the best converged landing of the state-constrained
direct sweep (``python -m spacegc_envs.expert.direct --store``, ``families/direct_67p.json``,
``solutions/direct/67p.json``); ``--constrained-direct`` here is the older, boundary-only
version of that transcription along a family.

Examples::

    spacegc-envs search-families --family 0.5rev          # ~10 min on one core
    spacegc-envs search-families --family 1.5rev
    spacegc-envs search-families --plot-only
    spacegc-envs search-families --write-reference 11.37 --family 0.5rev
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

from spacegc_envs.expert.solutions import SOLUTIONS_DIR, from_shooting, load_solution

FAMILIES_DIR = Path(__file__).resolve().parent / "families"
DOCS_PLOT = Path(__file__).resolve().parents[2] / "docs" / "67p_families.png"
HOUR_S = 3600.0
# Each family: the stored extremal it starts from and the tf range (h) it is followed over.
FAMILIES = {
    "0.5rev": {"seed": "67p_unconstrained.json", "tf_h": (10.0, 16.5)},
    "1.5rev": {"seed": "67p_paper_local.json", "tf_h": (14.9, 16.9)},  # stalls at 16.28 h
}


def _extrapolated_guess(points: list, tf: float):
    """The costate guess at ``tf``: linear extrapolation from the last two converged points (the
    last point's costates when there is only one)."""
    guess = points[-1][1]
    if len(points) >= 2:
        (t1, g1, _), (t2, g2, _) = points[-2], points[-1]
        guess = g2 + (g2 - g1) * (tf - t2) / (t2 - t1)
    return guess


def continue_family(
    shooter,
    costates0: np.ndarray,
    tf0: float,
    tf_stop: float,
    epsilon: float,
    step0: float,
    max_step: float,
    min_step: float,
    on_point=None,
    bridge_step: float | None = None,
    bridge_epsilon: float = 1e-4,
):
    """Follow an extremal from (costates0, tf0) to tf_stop (non-dimensional times).

    Secant predictor in the scaled costates, step grown 1.3x after a success (up to
    ``max_step``), halved after a failure. Near a change of the control structure (an arc being
    born) the bang-bang extremals at eps = 1e-7 need tiny steps: when the step falls below
    ``min_step``, a bridge is tried: the extremal at tf + ``bridge_step`` solved at
    ``bridge_epsilon`` (smooth) from the predictor and brought back to eps by the homotopy;
    accepted if it converges and m_f moved by less than 1e-4 (the same family). Stops at
    tf_stop, or where the bridge fails too. Returns the list of (tf, costates0,
    ShootingResult), the reason it stopped, and the bridges taken ((tf_from, tf_to) pairs).
    """
    bridges = []
    direction = 1.0 if tf_stop > tf0 else -1.0
    points = [(tf0, np.asarray(costates0, float) / shooter.scale, None)]
    step = step0
    while direction * (tf_stop - points[-1][0]) > 1e-12:
        tf = points[-1][0] + direction * step
        if direction * (tf - tf_stop) > 0:
            tf = tf_stop
        guess = _extrapolated_guess(points, tf)
        result = shooter.solve(guess, epsilon, float(tf), tol=1e-9, maxfev=60)
        if result.success:
            points.append((float(tf), result.costates0 / shooter.scale, result))
            if on_point is not None:
                on_point(result)
            step = min(1.3 * step, max_step)
        else:
            step *= 0.5
            if step < min_step:
                bridged = None
                if bridge_step is not None:
                    tf = points[-1][0] + direction * bridge_step
                    if direction * (tf - tf_stop) > 0:
                        tf = tf_stop
                    guess = _extrapolated_guess(points, tf)
                    smooth = shooter.solve(guess, bridge_epsilon, float(tf), tol=1e-9)
                    if smooth.success:
                        sharp = shooter.homotopy(smooth, epsilon)
                        last = points[-1][2]
                        if (
                            sharp.success
                            and sharp.epsilon <= 1.01 * epsilon
                            and (last is None or abs(sharp.final_mass - last.final_mass) < 1e-4)
                        ):
                            bridged = sharp
                if bridged is None:
                    reason = f"step below {min_step:.2g} at tf = {points[-1][0]:.6f}"
                    return points[1:], reason, bridges
                bridges.append((points[-1][0], float(tf)))
                bridged.history = []
                points.append((float(tf), bridged.costates0 / shooter.scale, bridged))
                if on_point is not None:
                    on_point(bridged)
                step = min_step * 8
    return points[1:], "reached the end of the range", bridges


def _record(problem, result) -> dict:
    from spacegc_envs.expert.surface import check_extremal

    units = problem.scenario.units
    check = check_extremal(problem, result.costates0, result.tf, result.epsilon)
    z0 = np.concatenate([problem.x0, result.costates0])
    hamiltonian = float(problem.evaluate(z0, result.epsilon)["hamiltonian"])
    return {
        "tf_h": result.tf * units.time_s / HOUR_S,
        "tf": result.tf,
        "final_mass_fraction": result.final_mass,
        "residual": result.residual,
        "hamiltonian": hamiltonian,
        "initial_costates": result.costates0.tolist(),
        **{k: v for k, v in check.items() if k not in ("model", "model_sha256_16", "samples")},
    }


def _verdict(point: dict) -> bool:
    return bool(point["event_converged"] and point["min_altitude_m"] > 0.0)


def search_family(name: str, verbose: bool = True, boundary_tol_h: float = 1e-4) -> dict:
    """Continuation of one family over its tf range, both ways from its seed, then bisection of
    every tf where the verdict (event within the radii and above ground) changes."""
    from spacegc_envs.expert.shooting import Shooter
    from spacegc_envs.expert.surface import model_digest

    spec = FAMILIES[name]
    seed = load_solution(SOLUTIONS_DIR / spec["seed"])
    problem = seed.problem
    shooter = Shooter(problem)
    hour = HOUR_S / problem.scenario.units.time_s
    start = time.perf_counter()
    points: dict[float, dict] = {}

    def keep(result):
        record = _record(problem, result)
        points[round(record["tf_h"], 9)] = record
        if verbose:
            print(
                f"  {name}: tf {record['tf_h']:.5f} h  m_f {record['final_mass_fraction']:.6f}  "
                f"min alt {record['min_altitude_m']:8.1f} m  event "
                f"{record['event_distance_to_target_m']:8.2f} m "
                f"{record['event_speed_m_s']:.3f} m/s  "
                f"{'converged' if _verdict(record) else '-'}  {time.perf_counter() - start:.0f} s",
                flush=True,
            )

    seed_result = shooter.solve(
        seed.initial_costates / shooter.scale, seed.epsilon, seed.time_of_flight, tol=1e-9
    )
    keep(seed_result)
    stops, bridges = {}, []
    for end in spec["tf_h"]:
        _, reason, taken = continue_family(
            shooter,
            seed.initial_costates,
            seed.time_of_flight,
            end * hour,
            seed.epsilon,
            step0=0.05 * hour,
            max_step=0.25 * hour,
            min_step=2e-3 * hour,
            on_point=keep,
            bridge_step=0.02 * hour,
        )
        stops[f"to {end} h"] = reason
        bridges += [[a / hour, b / hour] for a, b in taken]
    ordered = [points[k] for k in sorted(points)]
    boundaries = []
    for a, b in itertools.pairwise(ordered):
        if _verdict(a) == _verdict(b):
            continue
        good, bad = (a, b) if _verdict(a) else (b, a)
        while abs(good["tf"] - bad["tf"]) > boundary_tol_h * hour:
            middle = 0.5 * (good["tf"] + bad["tf"])
            result = shooter.solve(
                np.asarray(good["initial_costates"]) / shooter.scale,
                seed.epsilon,
                middle,
                tol=1e-9,
            )
            if not result.success:
                break
            record = _record(problem, result)
            if _verdict(record):
                good = record
            else:
                bad = record
        boundaries.append({"converged_side": good, "other_side": bad})
        if verbose:
            print(
                f"  {name}: boundary between {good['tf_h']:.5f} h (converged, m_f "
                f"{good['final_mass_fraction']:.6f}) and {bad['tf_h']:.5f} h",
                flush=True,
            )
    return {
        "format": "spacegc-envs/expert-family",
        "version": 1,
        "scenario": "67p",
        "family": name,
        "seed": spec["seed"],
        "tf_range_h": list(spec["tf_h"]),
        "epsilon": seed.epsilon,
        "model_sha256_16": model_digest("67p"),
        "verdict": "converged = the event (level set through the target) first fires within "
        "c_r = 5 m and c_v = 0.05 m/s of the target, and the altitude stays above 0 on the model",
        "stopped": stops,
        "bridges_h": bridges,
        "seconds": time.perf_counter() - start,
        "points": ordered,
        "boundaries": boundaries,
    }


def load_families(folder: Path = FAMILIES_DIR) -> dict[str, dict]:
    return {
        p.stem.split("_", 1)[1]: json.loads(p.read_text())
        for p in sorted(folder.glob("67p_*.json"))
    }


def plot_families(families: dict[str, dict], path: Path = DOCS_PLOT, references=()) -> Path:
    """m_f/m0 against tf per family; converged parts (event within the radii, above ground)
    drawn thick, below-ground parts dotted; ``references``: (tf_h, m_f, label) markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 4.8), dpi=120)
    colours = {"0.5rev": "tab:blue", "1.5rev": "tab:orange"}
    for name, family in families.items():
        pts = family["points"]
        tf = np.array([p["tf_h"] for p in pts])
        mf = np.array([p["final_mass_fraction"] for p in pts])
        good = np.array([_verdict(p) for p in pts])
        above = np.array([p["min_altitude_m"] > 0.0 for p in pts])
        colour = colours.get(name, None)
        ax.plot(tf, mf, ":", color=colour, lw=1.0, label=f"{name}: all extremals")
        ax.plot(
            tf, np.where(above, mf, np.nan), "-", color=colour, lw=1.0, alpha=0.6,
            label=f"{name}: above ground, event early (outside 5 m / 0.05 m/s)",
        )  # fmt: skip
        ax.plot(
            tf, np.where(good, mf, np.nan), "-", color=colour, lw=3.5,
            label=f"{name}: converged landing",
        )  # fmt: skip
        direct = [d for d in family.get("constrained_direct", []) if d["feasible"]]
        if direct:
            ax.plot(
                [d["tf_h"] for d in direct], [d["final_mass_fraction"] for d in direct], "s",
                color=colour, mfc="none", label=f"{name}: direct, altitude >= event level",
            )  # fmt: skip
    for tf_h, mf, label, marker in references:
        ax.plot([tf_h], [mf], marker, ms=8, label=label)
    ax.set_xlabel("time of flight tf (h)")
    ax.set_ylabel("m_f / m0")
    ax.set_title("67P: mass-optimal extremal families (eps = 1e-7), shipped surface model")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_reference(family: dict, tf_h: float, out: Path, label: str) -> dict:
    """The family's extremal at tf_h (continued from the nearest recorded point), checked,
    written as a solution file; returns its surface check."""
    from spacegc_envs.expert.pontryagin import Problem
    from spacegc_envs.expert.shooting import Shooter
    from spacegc_envs.expert.surface import surface_check

    problem = Problem.of("67p")
    shooter = Shooter(problem)
    hour = HOUR_S / problem.scenario.units.time_s
    nearest = min(family["points"], key=lambda p: abs(p["tf_h"] - tf_h))
    points, reason, _ = continue_family(
        shooter,
        np.asarray(nearest["initial_costates"]),
        nearest["tf"],
        tf_h * hour,
        family["epsilon"],
        step0=0.01 * hour,
        max_step=0.05 * hour,
        min_step=1e-5 * hour,
    )
    if not points or abs(points[-1][0] - tf_h * hour) > 1e-12:
        raise RuntimeError(f"continuation to {tf_h} h failed: {reason}")
    result = shooter.solve(points[-1][1], family["epsilon"], tf_h * hour, tol=1e-10)
    if not result.success:
        result = points[-1][2]
    result.history = []
    solution = from_shooting(
        problem,
        result,
        label=label,
        method=f"indirect single shooting; the {family['family']} family followed by "
        f"continuation in tf (eps = {family['epsilon']:g}) from {family['seed']} "
        "(spacegc_envs.expert.search)",
        notes="the best extremal found that the environment scores as converged: the event "
        "(the model's level set through the target) fires within c_r and c_v of the target, "
        "above ground all the way; the nominal of the BGOE bundles and of the benchmark's "
        "reference rows (it has costates). The scenario's reference (Scenario.reference_*) is "
        "the better converged landing direct/67p.json, a state-constrained direct solution; "
        "see expert/README.md and docs/67p_families.png",
    )
    solution.surface_check = surface_check(solution)
    solution.save(out)
    return solution.surface_check


def constrained_direct(
    family: dict,
    tfs_h: list[float],
    segments: int = 60,
    nodes: int = 6,
    maxiter: int = 300,
    verbose: bool = True,
) -> list[dict]:
    """State-constrained direct solutions (altitude >= the event level at every segment boundary
    but the target) along a family, by continuation in tf: each warm-started from the previous
    one (the first from the family's last converged extremal below tfs_h[0]); each checked
    between the boundaries (50 samples per segment) for where the event would fire. Feasible
    solutions are lower bounds on the best converged m_f at their tf (they are not extremals)."""
    from spacegc_envs.expert.direct import DirectTranscription, guess_from_indirect
    from spacegc_envs.expert.pontryagin import Problem
    from spacegc_envs.expert.shooting import ShootingResult
    from spacegc_envs.expert.surface import event_level_m

    problem = Problem.of("67p")
    units = problem.scenario.units
    level = event_level_m("67p")
    converged = [p for p in family["points"] if _verdict(p) and p["tf_h"] <= tfs_h[0]]
    start = max(converged, key=lambda p: p["tf_h"])
    shooting = ShootingResult(
        np.asarray(start["initial_costates"]), start["tf"], family["epsilon"], 0.0, True
    )
    seed = from_shooting(problem, shooting, label="", method="")
    nodes_, controls, _ = guess_from_indirect(problem, seed, segments)
    transcription = DirectTranscription(problem, segments, nodes=nodes, min_altitude_m=level)
    records = []
    for tf_h in tfs_h:
        tf = tf_h * HOUR_S / units.time_s
        began = time.perf_counter()
        result = transcription.solve(nodes_, controls, tf, maxiter=maxiter)
        t, h = transcription.altitude_profile(result)
        inside = np.nonzero(h[1:-1] < level)[0]
        record = {
            "tf_h": tf_h,
            "segments": segments,
            "nodes": nodes,
            "final_mass_fraction": result.objective,
            "feasible": result.success,
            "max_violation": result.max_defect,
            "iterations": result.iterations,
            "slsqp_message": result.message,
            "min_altitude_m": float(np.min(h)),
            "min_altitude_between_boundaries_m": float(np.min(h[:-1])),
            "below_level_before_the_end_s": None
            if inside.size == 0
            else float(t[inside[0] + 1] * units.time_s),
            "seconds": time.perf_counter() - began,
        }
        records.append(record)
        if verbose:
            print(f"  constrained direct: {record}", flush=True)
        if result.success:
            nodes_, controls = result.nodes, result.controls
    return records


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--family",
        action="append",
        choices=sorted(FAMILIES),
        help="family to follow (repeatable; default: all)",
    )
    parser.add_argument(
        "--out", default=str(FAMILIES_DIR), help="folder of the family files (default: stored)"
    )
    parser.add_argument("--plot", default=str(DOCS_PLOT), help="plot path")
    parser.add_argument("--plot-only", action="store_true", help="only redraw the plot")
    parser.add_argument(
        "--write-reference",
        type=float,
        metavar="TF_H",
        help="write the (first given) family's extremal at TF_H hours as solutions/67p.json",
    )
    parser.add_argument("--reference-out", default=str(SOLUTIONS_DIR / "67p.json"), help="its path")
    parser.add_argument(
        "--constrained-direct",
        type=float,
        nargs="+",
        metavar="TF_H",
        help="state-constrained direct solutions at these tf (h) along the (first given) "
        "family, stored in its file under 'constrained_direct'",
    )


def _reference_markers() -> list:
    from spacegc_envs.expert.solutions import REFERENCE, load_direct_solution

    markers = []
    for stem, label, marker in (
        ("67p.json", "extremal nominal (best converged extremal)", "k^"),
        ("67p_paper_local.json", "paper's local optimum", "kD"),
    ):
        path = SOLUTIONS_DIR / stem
        if path.exists():
            s = load_solution(path)
            markers.append((s.time_of_flight_s / HOUR_S, s.final_mass_fraction, label, marker))
    path = SOLUTIONS_DIR / REFERENCE["67p"]
    if path.exists():
        s = load_direct_solution(path)
        label = "reference: best converged landing (constrained direct)"
        markers.append((s.time_of_flight_s / HOUR_S, s.final_mass_fraction, label, "k*"))
    markers.append((11.557893, 0.998204, "paper's RL (0.998204)", "rx"))
    return markers


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    names = args.family or sorted(FAMILIES)
    if args.write_reference is not None:
        family = json.loads((out / f"67p_{names[0]}.json").read_text())
        check = write_reference(
            family,
            args.write_reference,
            Path(args.reference_out),
            "extremal nominal: the best extremal found that lands within the convergence radii "
            "(0.5 revolutions)",
        )
        print(json.dumps({k: v for k, v in check.items() if k != "trajectory_altitudes_m"}))
        return 0
    if args.constrained_direct:
        path = out / f"67p_{names[0]}.json"
        family = json.loads(path.read_text())
        family["constrained_direct"] = constrained_direct(family, sorted(args.constrained_direct))
        path.write_text(json.dumps(family, indent=1) + "\n")
        print(f"wrote {path}")
        return 0
    if not args.plot_only:
        out.mkdir(parents=True, exist_ok=True)
        for name in names:
            family = search_family(name)
            (out / f"67p_{name}.json").write_text(json.dumps(family, indent=1) + "\n")
            print(f"wrote {out / f'67p_{name}.json'} ({len(family['points'])} points)")
    path = plot_families(load_families(out), Path(args.plot), _reference_markers())
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
