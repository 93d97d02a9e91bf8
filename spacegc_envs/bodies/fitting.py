"""Fit a SurfaceModel to a triangle mesh: sampling, exact signed distances, training, evaluation.

Training data (mesh frame, metres):

* ``n_surface`` area-weighted surface samples moved along their face normal by a uniform offset
  in ``[-band, +band]``: the accuracy band, where the landing events happen;
* ``n_shell`` points with uniform directions and radius uniform in ``[0, shell_factor * r_max]``
  (``r_max``: the farthest vertex): the interior and the far field, weighted ``far_weight`` where
  ``|sdf| > band`` so that the net spends its capacity near the surface but keeps the right sign.

The net (first hidden layer sine, then tanh, by default; or all sine, SIREN) fits the residual
``(sdf - |x| + R) / R`` of ``u = x / R`` (see surface_model.py): Adam on minibatches (float32,
cosine learning rate), then full-batch L-BFGS in float64; the loss is the weighted squared error,
in the L-BFGS phase optionally plus an L4 term that pulls the largest errors down. Errors are
measured on independent held-out samples of the same band and at the mesh vertices (not used in
training).

Deterministic for a seed on a given machine and thread count (numpy Generator, torch.manual_seed).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from spacegc_envs.bodies.mesh_sdf import SignedDistance, load_mesh_m, mean_radius_m
from spacegc_envs.bodies.surface_model import SurfaceModel, _is_sine_layer, _rotation_z


@dataclass(frozen=True)
class FitSettings:
    """Sizes and optimiser settings of a fit (defaults: the shipped models)."""

    hidden: tuple[int, ...] = (32, 32)
    activation: str = "sin-tanh"  # see surface_model.ACTIVATIONS
    first_layer_scale: float = 8.0  # initial first-layer weights x this (SIREN omega_0 role)
    n_surface: int = 60_000
    n_shell: int = 20_000
    n_test: int = 20_000
    band_m: float | None = None  # None: 0.12 * mean radius
    shell_factor: float = 3.0
    far_weight: float = 0.1
    adam_epochs: int = 60
    batch_size: int = 1024
    learning_rate: float = 3e-3
    lbfgs_iterations: int = 400
    # L-BFGS phase only: extra loss term l4_weight * mean(w r^4) / l4_scale^2 (r: residual in
    # units of R), equal to the squared-error term at |r| = l4_scale and growing as r^2 beyond
    # it, so it pulls the largest errors down (0: plain weighted MSE, the shipped Psyche model).
    # Not used in the Adam phase: there it made 67P's fit much worse (measured, meshes/README.md).
    l4_weight: float = 0.0
    l4_scale: float = 0.005
    # Factor on the L-BFGS objective. torch's L-BFGS stops on absolute tolerances (loss change
    # 1e-9, gradient 1e-7), which end it almost at once when the loss is already small (~1e-5,
    # errors ~0.3 % R, after a long Adam phase); a factor ~ R^2 / m^2 keeps it going. 1: Psyche.
    lbfgs_loss_scale: float = 1.0
    # torch threads for the Adam phase (None: as many as for the full-batch phase, i.e. all CPUs
    # for >= 50 000 samples, the shipped Psyche model). Minibatches of ~1000 gain nothing from
    # threads: on the shared 2-core VM, 2 threads cost 1.8x the CPU time of 1 (67P, measured).
    adam_threads: int | None = None

    @classmethod
    def quick(cls) -> FitSettings:
        """Small, fast settings for tests and trials (seconds, coarser accuracy)."""
        return cls(
            hidden=(16, 16),
            n_surface=6000,
            n_shell=2000,
            n_test=2000,
            adam_epochs=30,
            batch_size=512,
            lbfgs_iterations=100,
        )


def _available_cpus() -> int:
    """CPUs this process may run on (the affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def keep_freed_memory() -> None:
    """Ask glibc malloc to keep large freed blocks instead of returning them to the OS.

    Full-batch float64 passes allocate activations of tens of MB; by default glibc serves those
    with mmap and unmaps them on free, so every L-BFGS evaluation page-faults them in again (on
    67P that was ~150 s of system time, 80 M page faults). Disabling mmap and trimming keeps
    them in the heap (the mmap threshold is capped at 32 MB, so mmap is switched off instead).
    Numerics are unaffected; a no-op where glibc is not the allocator. Process-wide, hence
    called by the fit-surface command, not by fit_surface_model.
    """
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_max = -1, -4
        libc.mallopt(m_mmap_max, 0)
        libc.mallopt(m_trim_threshold, (1 << 31) - 1)
    except (OSError, AttributeError):
        pass


def _progress(iterable, progress: bool, **kwargs):
    if not progress:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, **kwargs)


def signed_distances(
    sdf: SignedDistance, points_m: np.ndarray, progress: bool, desc: str, chunk: int = 2000
) -> np.ndarray:
    """Signed distances in chunks, with a progress bar."""
    out = np.empty(len(points_m))
    starts = range(0, len(points_m), chunk)
    for start in _progress(starts, progress, desc=desc, unit="chunk", leave=False):
        out[start : start + chunk] = sdf(points_m[start : start + chunk])
    return out


def sample_band(mesh, n: int, band_m: float, rng: np.random.Generator) -> np.ndarray:
    """Surface samples offset along their face normal, uniformly within +-band_m."""
    import trimesh

    points, face_ids = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(2**31)))
    offsets = rng.uniform(-band_m, band_m, n)
    return points + offsets[:, None] * mesh.face_normals[face_ids]


def sample_shell(n: int, r_outer_m: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform directions, radius uniform in [0, r_outer_m]."""
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return directions * rng.uniform(0.0, r_outer_m, (n, 1))


def _train(
    u: np.ndarray,
    target: np.ndarray,
    weight: np.ndarray,
    settings: FitSettings,
    seed: int,
    progress: bool,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Fit NN(u) ~ target (weighted MSE, optional L4 term); returns numpy weights and biases."""
    import torch

    torch.manual_seed(seed)
    # Threads only pay off for large batches; for small fits they mostly contend (and spin-wait
    # badly when the machine is shared).
    full_batch_threads = _available_cpus() if len(u) >= 50_000 else 1
    torch.set_num_threads(settings.adam_threads or full_batch_threads)
    sizes = [3, *settings.hidden, 1]

    class _Sine(torch.nn.Module):
        def forward(self, h):
            return torch.sin(h)

    layers: list[torch.nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(_Sine() if _is_sine_layer(settings.activation, i) else torch.nn.Tanh())
    net = torch.nn.Sequential(*layers)
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        # Higher first-layer frequencies let the net resolve features much smaller than R.
        net[0].weight.mul_(settings.first_layer_scale)
        # SIREN initialisation of the later sine layers (Sitzmann et al. 2020; their omega_0 is
        # folded into the weights): U(-sqrt(6/n), sqrt(6/n)) keeps the pre-activations ~ N(0, 1).
        for i, layer in enumerate(linears[1:-1], start=1):
            if _is_sine_layer(settings.activation, i):
                bound = math.sqrt(6.0 / layer.weight.shape[1])
                layer.weight.uniform_(-bound, bound)
        # Start near NN = 0, i.e. near the sphere |x| = R.
        net[-1].weight.mul_(0.1)
        net[-1].bias.zero_()

    u32 = torch.tensor(u, dtype=torch.float32)
    t32 = torch.tensor(target, dtype=torch.float32)
    w32 = torch.tensor(weight, dtype=torch.float32)

    def objective(out, t, w, l4_weight=0.0):
        residual = out[:, 0] - t
        loss = (w * residual**2).mean()
        if l4_weight:
            loss = loss + l4_weight * (w * residual**4).mean() / settings.l4_scale**2
        return loss

    n = len(u)
    generator = torch.Generator().manual_seed(seed)
    steps_per_epoch = max(1, n // settings.batch_size)
    optimiser = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimiser,
        T_max=settings.adam_epochs * steps_per_epoch,
        eta_min=settings.learning_rate * 1e-2,
    )
    bar = _progress(range(settings.adam_epochs), progress, desc="Adam", unit="epoch", leave=False)
    for _ in bar:
        perm = torch.randperm(n, generator=generator)
        for k in range(steps_per_epoch):
            idx = perm[k * settings.batch_size : (k + 1) * settings.batch_size]
            loss = objective(net(u32[idx]), t32[idx], w32[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()

    # Full-batch L-BFGS in float64: polishes the fit well below what Adam reaches in this budget.
    torch.set_num_threads(full_batch_threads)
    net = net.double()
    u64 = torch.tensor(u, dtype=torch.float64)
    t64 = torch.tensor(target, dtype=torch.float64)
    w64 = torch.tensor(weight, dtype=torch.float64)
    lbfgs = torch.optim.LBFGS(
        net.parameters(), lr=1.0, max_iter=20, history_size=50, line_search_fn="strong_wolfe"
    )

    def closure():
        lbfgs.zero_grad()
        loss = objective(net(u64), t64, w64, settings.l4_weight)
        if settings.lbfgs_loss_scale != 1.0:
            loss = settings.lbfgs_loss_scale * loss
        loss.backward()
        return loss

    rounds = max(0, math.ceil(settings.lbfgs_iterations / 20))
    for _ in _progress(range(rounds), progress, desc="L-BFGS", unit="x20 it", leave=False):
        lbfgs.step(closure)

    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    weights = [m.weight.detach().numpy().astype(np.float64) for m in linears]
    biases = [m.bias.detach().numpy().astype(np.float64) for m in linears]
    return weights, biases


def find_rotations_z(
    altitude_m: Callable[[np.ndarray], np.ndarray], target_m: Sequence[float], n_scan: int = 720
) -> list[float]:
    """Angles (deg, in [0, 360)) of the rotations about +z that put ``target_m`` on the surface.

    ``altitude_m`` maps (N, 3) points in the *unrotated* frame to altitudes (a SurfaceModel's
    ``altitude`` or a mesh's SignedDistance). Rotating the body by theta puts the target on its
    surface iff ``altitude(Rz(-theta) target) = 0``: scanned on ``n_scan`` angles, then refined by
    Brent's method to ~1e-12 deg.
    """
    from scipy.optimize import brentq

    target = np.asarray(target_m, dtype=np.float64)

    def g(theta_deg: float | np.ndarray) -> np.ndarray:
        thetas = np.atleast_1d(theta_deg)
        pts = np.stack([_rotation_z(-t) @ target for t in thetas])
        return np.asarray(altitude_m(pts), dtype=np.float64)

    grid = np.linspace(0.0, 360.0, n_scan + 1)
    values = g(grid)
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if fa == 0.0:
            roots.append(float(a))
        elif fa * fb < 0.0:
            roots.append(brentq(lambda t: float(g(t)[0]), a, b, xtol=1e-13, rtol=1e-15))
    return [r % 360.0 for r in roots]


def nearest_angle(roots_deg: Sequence[float], near_deg: float) -> float:
    """The root closest to ``near_deg`` on the circle."""
    if not roots_deg:
        raise ValueError("no rotation about z puts the target on the surface")
    return min(roots_deg, key=lambda r: abs((r - near_deg + 180.0) % 360.0 - 180.0))


def fit_surface_model(
    mesh_path: str | os.PathLike,
    unit: str,
    *,
    body_name: str | None = None,
    source_licence: str = "unknown",
    source_mesh: str | None = None,
    settings: FitSettings | None = None,
    rotation_z_deg: float = 0.0,
    orient_to_target_m: Sequence[float] | None = None,
    orient_near_deg: float = 0.0,
    target_m: Sequence[float] | None = None,
    allow_open: bool = False,
    seed: int = 0,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> SurfaceModel:
    """Fit a smooth surface model to a mesh file (length unit ``unit``) and measure its errors.

    Orientation: ``rotation_z_deg`` sets it directly; ``orient_to_target_m`` (metres, scenario
    frame) instead picks the rotation about +z, among those that put that point on the *fitted
    model's* surface, nearest to ``orient_near_deg`` (so its altitude is ~0 to rounding). The
    target (``orient_to_target_m`` or ``target_m``) and the model's altitude there are recorded.
    """
    settings = settings or FitSettings()
    log = log or (lambda message: None)
    rng = np.random.default_rng(seed)
    t_start = time.perf_counter()
    mesh_path = Path(mesh_path)
    mesh = load_mesh_m(mesh_path, unit, allow_open=allow_open)
    radius_m = mean_radius_m(mesh)
    band_m = settings.band_m if settings.band_m is not None else 0.12 * radius_m
    settings = replace(settings, band_m=band_m)
    r_max_m = float(np.linalg.norm(mesh.vertices, axis=1).max())
    log(
        f"mesh {mesh_path.name}: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, "
        f"mean radius {radius_m:.6g} m, band +-{band_m:.6g} m"
    )
    sdf = SignedDistance(mesh)

    band_points = sample_band(mesh, settings.n_surface, band_m, rng)
    shell_points = sample_shell(settings.n_shell, settings.shell_factor * r_max_m, rng)
    test_points = sample_band(mesh, settings.n_test, band_m, rng)
    test_shell = sample_shell(settings.n_test, settings.shell_factor * r_max_m, rng)
    train_points = np.concatenate([band_points, shell_points])
    train_sdf = signed_distances(sdf, train_points, progress, "signed distance (train)")
    test_sdf = signed_distances(sdf, test_points, progress, "signed distance (test)")
    shell_sdf = signed_distances(sdf, test_shell, progress, "signed distance (shell)")
    log(f"signed distances: {time.perf_counter() - t_start:.1f} s")

    norms = np.linalg.norm(train_points, axis=1)
    target = (train_sdf - norms + radius_m) / radius_m
    weight = np.where(np.abs(train_sdf) <= band_m, 1.0, settings.far_weight)
    t_train = time.perf_counter()
    weights, biases = _train(train_points / radius_m, target, weight, settings, seed, progress)
    log(f"training: {time.perf_counter() - t_train:.1f} s")

    model = SurfaceModel(
        weights,
        biases,
        mean_radius_m=radius_m,
        body_name=body_name or mesh_path.stem,
        length_unit=unit,
        source_mesh=source_mesh or mesh_path.name,
        source_licence=source_licence,
        activation=settings.activation,
    )
    errors = measure_errors(model, mesh, test_points, test_sdf, test_shell, shell_sdf, band_m)

    info: dict = {
        "hidden": list(settings.hidden),
        "activation": settings.activation,
        "first_layer_scale": settings.first_layer_scale,
        "adam_epochs": settings.adam_epochs,
        "lbfgs_iterations": settings.lbfgs_iterations,
        "l4_weight": settings.l4_weight,
        "l4_scale": settings.l4_scale,
        "lbfgs_loss_scale": settings.lbfgs_loss_scale,
        "learning_rate": settings.learning_rate,
        "batch_size": settings.batch_size,
        "adam_threads": settings.adam_threads,
        "n_surface": settings.n_surface,
        "n_shell": settings.n_shell,
        "n_test": settings.n_test,
        "seed": seed,
        "band_m": band_m,
        "n_vertices": len(mesh.vertices),
        "n_faces": len(mesh.faces),
    }
    if orient_to_target_m is not None:
        roots = find_rotations_z(model.altitude, orient_to_target_m)
        mesh_roots = find_rotations_z(sdf, orient_to_target_m)
        rotation_z_deg = nearest_angle(roots, orient_near_deg)
        info["orientation_roots_model_deg"] = roots
        info["orientation_roots_mesh_deg"] = mesh_roots
        target_m = orient_to_target_m
        log(f"rotations putting the target on the model: {np.round(roots, 4).tolist()} deg")
        log(f"... on the mesh: {np.round(mesh_roots, 4).tolist()} deg; chosen {rotation_z_deg} deg")
    model = model.with_rotation_z(rotation_z_deg)
    model.fit_errors = errors
    if target_m is not None:
        target = np.asarray(target_m, dtype=np.float64)
        model.target_m = target.tolist()
        model.target_altitude_m = float(model.altitude(target))
        # the mesh's own signed distance at the target in the model's orientation
        mesh_frame_target = _rotation_z(-rotation_z_deg) @ target
        info["target_mesh_signed_distance_m"] = float(sdf(mesh_frame_target[None])[0])
        log(
            f"target altitude: model {model.target_altitude_m:.6g} m, mesh "
            f"{info['target_mesh_signed_distance_m']:.6g} m"
        )
    info["fit_time_s"] = time.perf_counter() - t_start
    model.info = info
    return model


def measure_errors(
    model: SurfaceModel,
    mesh,
    test_points: np.ndarray,
    test_sdf: np.ndarray,
    shell_points: np.ndarray,
    shell_sdf: np.ndarray,
    band_m: float,
) -> dict[str, float]:
    """Fit errors in metres and % of the mean radius (model frame = mesh frame here)."""
    radius = model.mean_radius_m
    in_band = np.abs(test_sdf) <= band_m
    err = model.altitude(test_points[in_band]) - test_sdf[in_band]
    vertex_err = model.altitude(np.asarray(mesh.vertices))  # true altitude 0 there
    outside = np.abs(shell_sdf) > band_m
    shell_alt = model.altitude(shell_points[outside])
    sign_errors = int(np.sum(np.sign(shell_alt) != np.sign(shell_sdf[outside])))
    errors = {
        "band_m": band_m,
        "heldout_n": float(in_band.sum()),
        "heldout_rms_m": float(np.sqrt(np.mean(err**2))),
        "heldout_max_m": float(np.max(np.abs(err))),
        "vertex_rms_m": float(np.sqrt(np.mean(vertex_err**2))),
        "vertex_max_m": float(np.max(np.abs(vertex_err))),
        "shell_n": float(outside.sum()),
        "shell_sign_errors": float(sign_errors),
        "positive_beyond_m": radius + model.nn_bound_m,
    }
    for key in ("heldout_rms", "heldout_max", "vertex_rms", "vertex_max"):
        errors[f"{key}_pct"] = 100.0 * errors[f"{key}_m"] / radius
    return errors
