"""``spacegc-envs fit-surface MESH --unit UNIT --out FILE``: fit and save a surface model.

Reproduces the shipped models (commands in meshes/README.md) and fits any other closed mesh.
Orientation: ``--rotate-z-deg DEG`` sets the rotation about +z directly; ``--orient-to-target X Y Z``
(metres) finds the rotations that put that point on the fitted surface and keeps the one nearest
``--orient-near-deg`` (default 0). ``--target-m X Y Z`` only records a target and the model's
altitude there (the 67P event level).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from dataclasses import replace

from spacegc_envs.bodies.units import LENGTH_UNITS_M
from spacegc_envs.cli_arguments import int_at_least


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--hidden wants sizes like 32,32, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"--hidden sizes must be positive, got {text!r}")
    return sizes


_positive_int = int_at_least(1, "positive integer")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the command's options on ``parser``."""
    parser.add_argument("mesh", help="triangle mesh file (OBJ, PLY, STL, ... read by trimesh)")
    parser.add_argument(
        "--unit", required=True, help=f"length unit of the mesh: {', '.join(LENGTH_UNITS_M)}"
    )
    parser.add_argument("--out", required=True, help="output model file (.npz)")
    parser.add_argument("--body", help="body name stored in the model (default: mesh file stem)")
    parser.add_argument("--licence", default="unknown", help="licence/attribution of the mesh")
    parser.add_argument(
        "--source", help="source mesh name stored in the model (default: file name)"
    )
    parser.add_argument("--hidden", type=_hidden, help="hidden layer sizes, e.g. 32,32")
    parser.add_argument(
        "--activation", choices=["sin-tanh", "sine", "tanh"], help="hidden activations"
    )
    parser.add_argument(
        "--first-layer-scale", type=float, help="initial first-layer weight scale (default 8)"
    )
    parser.add_argument("--epochs", type=int, help="Adam epochs")
    parser.add_argument("--lbfgs-iterations", type=int, help="full-batch L-BFGS iterations")
    parser.add_argument(
        "--l4-weight",
        type=float,
        help="weight of the L4 loss term (L-BFGS phase) that pulls the largest errors down "
        "(default 0: off)",
    )
    parser.add_argument(
        "--l4-scale", type=float, help="error (fraction of R) where L4 equals L2 (default 0.005)"
    )
    parser.add_argument(
        "--lbfgs-loss-scale",
        type=float,
        help="factor on the L-BFGS objective, against its absolute stopping tolerances (default 1)",
    )
    parser.add_argument(
        "--adam-threads",
        type=_positive_int,
        help="torch threads for the Adam phase (default: as for L-BFGS, all CPUs for big fits)",
    )
    parser.add_argument("--n-surface", type=int, help="training samples in the surface band")
    parser.add_argument("--n-shell", type=int, help="training samples inside/far from the body")
    parser.add_argument("--n-test", type=int, help="held-out samples for the error figures")
    parser.add_argument("--band-m", type=float, help="accuracy band +- (m); default 0.12 R")
    parser.add_argument("--quick", action="store_true", help="small, fast fit (tests, trials)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    orient = parser.add_mutually_exclusive_group()
    orient.add_argument("--rotate-z-deg", type=float, default=0.0, help="rotation about +z (deg)")
    orient.add_argument(
        "--orient-to-target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="rotate about +z so that this point (m) lies on the model's surface",
    )
    parser.add_argument(
        "--orient-near-deg", type=float, default=0.0, help="pick the root nearest this angle"
    )
    parser.add_argument(
        "--target-m", type=float, nargs=3, metavar=("X", "Y", "Z"), help="record a target (m)"
    )
    parser.add_argument(
        "--allow-open", action="store_true", help="fit a non-watertight mesh (with a warning)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Fit, print the measured errors, save. Returns the exit status."""
    from spacegc_envs.bodies.fitting import FitSettings, fit_surface_model, keep_freed_memory

    keep_freed_memory()

    settings = FitSettings.quick() if args.quick else FitSettings()
    overrides = {
        "hidden": args.hidden,
        "activation": args.activation,
        "first_layer_scale": args.first_layer_scale,
        "adam_epochs": args.epochs,
        "lbfgs_iterations": args.lbfgs_iterations,
        "l4_weight": args.l4_weight,
        "l4_scale": args.l4_scale,
        "lbfgs_loss_scale": args.lbfgs_loss_scale,
        "adam_threads": args.adam_threads,
        "n_surface": args.n_surface,
        "n_shell": args.n_shell,
        "n_test": args.n_test,
        "band_m": args.band_m,
    }
    settings = replace(settings, **{k: v for k, v in overrides.items() if v is not None})

    def log(message: str) -> None:
        print(message, file=sys.stderr)

    started = time.perf_counter()
    try:
        model = fit_surface_model(
            args.mesh,
            args.unit,
            body_name=args.body,
            source_licence=args.licence,
            source_mesh=args.source,
            settings=settings,
            rotation_z_deg=args.rotate_z_deg,
            orient_to_target_m=args.orient_to_target,
            orient_near_deg=args.orient_near_deg,
            target_m=args.target_m,
            allow_open=args.allow_open,
            seed=args.seed,
            progress=not args.no_progress,
            log=log,
        )
        if sys.argv[1:2] == ["fit-surface"]:  # record the command line when run as a command
            model.info["command"] = shlex.join(["spacegc-envs", *sys.argv[1:]])
        model.save(args.out)
    except (ValueError, FileNotFoundError) as exc:
        print(f"spacegc-envs fit-surface: error: {exc}", file=sys.stderr)
        return 2
    errors = model.fit_errors
    radius = model.mean_radius_m
    log(
        f"{model.body_name}: mean radius {radius:.6g} m, hidden {model.hidden_sizes}, "
        f"rotation_z {model.rotation_z_deg:.9g} deg"
    )
    log(
        f"held-out (|d| <= {errors['band_m']:.4g} m): RMS {errors['heldout_rms_m']:.4g} m "
        f"({errors['heldout_rms_pct']:.3f} % R), max {errors['heldout_max_m']:.4g} m "
        f"({errors['heldout_max_pct']:.3f} % R)"
    )
    log(
        f"vertices: RMS {errors['vertex_rms_m']:.4g} m ({errors['vertex_rms_pct']:.3f} % R), "
        f"max {errors['vertex_max_m']:.4g} m ({errors['vertex_max_pct']:.3f} % R)"
    )
    log(
        f"far field: {int(errors['shell_sign_errors'])} sign errors in {int(errors['shell_n'])} "
        f"samples; altitude > 0 guaranteed beyond |x| = {errors['positive_beyond_m']:.6g} m"
    )
    if model.target_m is not None:
        log(f"target {model.target_m} m: model altitude {model.target_altitude_m:.6g} m")
    log(f"saved {args.out} ({time.perf_counter() - started:.1f} s)")
    return 0
