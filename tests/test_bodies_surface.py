"""Surface models: fit on an analytic ellipsoid, evaluation paths, heyoka event, file format, CLI."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import heyoka as hy
import numpy as np
import pytest
import trimesh

from spacegc_envs.bodies import (
    FitSettings,
    SignedDistance,
    SurfaceModel,
    SurfaceModelFileError,
    find_rotations_z,
    fit_surface_model,
    load_mesh_m,
    unit_to_m,
)

REPO = Path(__file__).resolve().parents[1]
AXES_M = np.array([3000.0, 2000.0, 1500.0])
MEAN_RADIUS_M = float(np.prod(AXES_M) ** (1 / 3))
BAND_M = 300.0
# Stated tolerance of the quick fit below on this ellipsoid (% of the mean radius), with margin
# over the measured ~0.35 % RMS, ~1.8 % max: this checks the pipeline, not the shipped accuracy.
ELLIPSOID_RMS_PCT, ELLIPSOID_MAX_PCT = 1.0, 4.0


def ellipsoid_distance_m(points_m: np.ndarray, axes_m: np.ndarray = AXES_M) -> np.ndarray:
    """Exact signed distance to an ellipsoid (outside positive).

    The closest point is p_i = a_i^2 x_i / (a_i^2 + t) with t the root in (-min a^2, inf) of
    sum (a_i x_i / (a_i^2 + t))^2 = 1, decreasing in t there: found by bisection.
    """
    a2 = axes_m**2
    lo = np.full(len(points_m), -a2.min() * (1 - 1e-15))
    hi = np.full(len(points_m), np.linalg.norm(points_m, axis=1) * axes_m.max() + 1.0)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        f = np.sum((axes_m * points_m / (a2 + mid[:, None])) ** 2, axis=1) - 1.0
        lo, hi = np.where(f > 0, mid, lo), np.where(f > 0, hi, mid)
    t = 0.5 * (lo + hi)
    closest = a2 * points_m / (a2 + t[:, None])
    inside = np.sum((points_m / axes_m) ** 2, axis=1) < 1.0
    return np.where(inside, -1.0, 1.0) * np.linalg.norm(points_m - closest, axis=1)


def write_ellipsoid(path: Path, unit_m: float = 1000.0) -> Path:
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.apply_scale(AXES_M / unit_m)
    mesh.export(path)
    return path


QUICK = FitSettings(
    hidden=(16, 16),
    activation="tanh",
    n_surface=5000,
    n_shell=1500,
    n_test=1500,
    band_m=BAND_M,
    adam_epochs=20,
    batch_size=512,
    lbfgs_iterations=300,
)


@pytest.fixture(scope="module")
def ellipsoid_obj(tmp_path_factory) -> Path:
    return write_ellipsoid(tmp_path_factory.mktemp("ellipsoid") / "ellipsoid_km.obj")


@pytest.fixture(scope="module")
def model(ellipsoid_obj) -> SurfaceModel:
    return fit_surface_model(
        ellipsoid_obj, "km", body_name="ellipsoid", settings=QUICK, seed=0, progress=False
    )


def band_points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = d / np.sqrt(np.sum((d / AXES_M) ** 2, axis=1, keepdims=True))
    normals = surface / AXES_M**2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return surface + rng.uniform(-BAND_M, BAND_M, (n, 1)) * normals


def test_ellipsoid_fit_matches_analytic_altitude(model):
    points = band_points(4000, seed=1)
    err = model.altitude(points) - ellipsoid_distance_m(points)
    rms_pct = 100 * np.sqrt(np.mean(err**2)) / MEAN_RADIUS_M
    max_pct = 100 * np.abs(err).max() / MEAN_RADIUS_M
    assert rms_pct < ELLIPSOID_RMS_PCT and max_pct < ELLIPSOID_MAX_PCT, (rms_pct, max_pct)
    # the model's own held-out figures are of the same order
    assert model.fit_errors["heldout_rms_pct"] < ELLIPSOID_RMS_PCT
    assert abs(model.mean_radius_m - MEAN_RADIUS_M) < 0.01 * MEAN_RADIUS_M


def test_signed_distance_matches_trimesh(ellipsoid_obj):
    mesh = load_mesh_m(ellipsoid_obj, "km")
    rng = np.random.default_rng(3)
    points = np.concatenate(
        [mesh.vertices[:50], band_points(300, 4), rng.normal(size=(100, 3)) * 4000.0]
    )
    ours = SignedDistance(mesh)(points)
    reference = -trimesh.proximity.signed_distance(mesh, points)  # trimesh: positive inside
    np.testing.assert_allclose(ours, reference, atol=1e-6)


def test_shapes_and_paths_agree(model):
    points = band_points(50, seed=5) * 1.7
    alt = model.altitude(points)
    assert alt.shape == (50,)
    assert isinstance(model.altitude(points[0]), float)
    assert model.altitude(points[0]) == pytest.approx(alt[0], rel=1e-15)
    cf = model.altitude_cfunc()
    np.testing.assert_allclose(cf(np.ascontiguousarray(points.T))[0], alt, rtol=1e-12, atol=1e-9)
    import torch

    module = model.to_torch()
    points_t = torch.tensor(points, requires_grad=True)
    out = module(points_t)
    np.testing.assert_allclose(out.detach().numpy(), alt, rtol=1e-12, atol=1e-9)
    out.sum().backward()
    # gradient of a distance function has norm ~1 near the surface
    assert np.all(np.abs(np.linalg.norm(points_t.grad.numpy(), axis=1) - 1) < 0.2)
    with pytest.raises(ValueError, match=r"shape"):
        model.altitude(np.zeros((4, 2)))


def _reference_altitude(model: SurfaceModel, points_m: np.ndarray, sine_layers: set[int]):
    """The model form written out from the stored weights (rotation 0): |x| - R + R NN(x / R)."""
    h = points_m / model.mean_radius_m
    for i, (w, b) in enumerate(zip(model.weights, model.biases, strict=True)):
        h = h @ w.T + b
        if i < len(model.weights) - 1:
            h = np.sin(h) if i in sine_layers else np.tanh(h)
    return np.linalg.norm(points_m, axis=1) - model.mean_radius_m + model.mean_radius_m * h[:, 0]


@pytest.mark.parametrize(
    ("activation", "sine_layers"), [("sine", {0, 1, 2}), ("sin-tanh", {0}), ("tanh", set())]
)
def test_activations_paths_agree_and_roundtrip(ellipsoid_obj, tmp_path, activation, sine_layers):
    """Each activation (with the L4 loss term on) evaluates the same in numpy, heyoka and torch,
    matches the model form written out, survives save/load and keeps the far-field bound."""
    settings = replace(
        QUICK, hidden=(8, 8, 8), activation=activation, adam_epochs=3, lbfgs_iterations=20
    )
    settings = replace(settings, l4_weight=1.0)
    fitted = fit_surface_model(ellipsoid_obj, "km", settings=settings, seed=0, progress=False)
    assert fitted.activation == activation and fitted.info["l4_weight"] == 1.0
    points = band_points(40, seed=8) * 1.4
    alt = fitted.altitude(points)
    np.testing.assert_allclose(alt, _reference_altitude(fitted, points, sine_layers), rtol=1e-13)
    cf = fitted.altitude_cfunc()
    np.testing.assert_allclose(cf(np.ascontiguousarray(points.T))[0], alt, rtol=1e-12, atol=1e-9)
    import torch

    out = fitted.to_torch()(torch.tensor(points)).detach().numpy()
    np.testing.assert_allclose(out, alt, rtol=1e-12, atol=1e-9)
    path = tmp_path / f"{activation}.npz"
    fitted.save(path)
    loaded = SurfaceModel.load(path)
    assert loaded.activation == activation
    np.testing.assert_array_equal(loaded.altitude(points), alt)
    far = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.6, 0.0, 0.8]])
    far = far * 1.001 * loaded.fit_errors["positive_beyond_m"]
    assert np.all(loaded.altitude(far) > 0)
    assert np.all(
        np.abs(loaded.altitude(far) - np.linalg.norm(far, axis=1) + loaded.mean_radius_m)
        <= loaded.nn_bound_m * (1 + 1e-12)
    )


def test_far_field_positive_and_close_to_radius(model):
    rng = np.random.default_rng(6)
    d = rng.normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.geomspace(1.3 * AXES_M.max(), 1000 * AXES_M.max(), 5000)[:, None]
    alt = model.altitude(d * r)
    assert np.all(alt > 0)
    assert np.all(np.abs(alt - (r[:, 0] - model.mean_radius_m)) <= model.nn_bound_m)
    assert model.fit_errors["shell_sign_errors"] == 0


def test_event_time_matches_dense_output_root(model):
    """A straight fall (non-dimensional, L = 1 km) onto the body; event = altitude level."""
    from scipy.optimize import brentq

    length_m, level_m = 1000.0, 50.0
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    alt = model.altitude_expression(length_m * x, length_m * y, length_m * z)
    event_expr = (alt - level_m) / length_m
    times: list[float] = []
    ev = hy.nt_event(
        event_expr, lambda ta, t, d_sgn: times.append(t), direction=hy.event_direction.negative
    )
    sys_ = [(x, vx), (y, vy), (z, vz), (vx, 0.0 * x), (vy, 0.0 * x), (vz, 0.0 * x)]
    state0 = [9.0, 1.0, 0.5, -1.0, -0.15, -0.05]
    # compact mode: compiles in a fraction of the time, same numerics
    ta = hy.taylor_adaptive(sys_, state0, nt_events=[ev], tol=1e-15, compact_mode=True)
    c_out = ta.propagate_until(12.0, c_output=True)[4]
    assert len(times) >= 1
    t_event = times[0]

    def g(t: float) -> float:
        state = c_out(t)
        return model.altitude(length_m * state[:3]) - level_m

    t_root = brentq(g, t_event - 0.5, t_event + 0.01, xtol=1e-15, rtol=1e-15)
    assert t_event == pytest.approx(t_root, rel=1e-9)

    # the same event, terminal, stops the integration there
    terminal = hy.t_event(event_expr, direction=hy.event_direction.negative)
    ta2 = hy.taylor_adaptive(sys_, state0, t_events=[terminal], tol=1e-15, compact_mode=True)
    outcome = ta2.propagate_until(12.0)[0]
    assert outcome == hy.taylor_outcome(-1)  # stopped by terminal event 0
    assert ta2.time == pytest.approx(t_event, rel=1e-9)


def test_rotation_puts_target_on_surface(model):
    target_m = [0.0, 2600.0, 0.0]  # between the x and y semi-axes
    roots = find_rotations_z(model.altitude, target_m)
    assert len(roots) == 4  # the ellipse meets the circle of that radius 4 times
    for root in roots:
        assert abs(model.with_rotation_z(root).altitude(target_m)) < 1e-6


def test_save_load_roundtrip(model, tmp_path):
    path = tmp_path / "m.npz"
    rotated = model.with_rotation_z(33.0)
    rotated.target_m, rotated.target_altitude_m = [1.0, 2.0, 3.0], -5.0
    rotated.save(path)
    loaded = SurfaceModel.load(path)
    points = band_points(20, seed=7)
    np.testing.assert_array_equal(loaded.altitude(points), rotated.altitude(points))
    for attr in ("body_name", "length_unit", "mean_radius_m", "source_mesh", "source_licence"):
        assert getattr(loaded, attr) == getattr(rotated, attr)
    assert loaded.fit_errors == rotated.fit_errors
    assert loaded.rotation_z_deg == 33.0 and loaded.target_m == [1.0, 2.0, 3.0]
    with np.load(path, allow_pickle=False) as data:  # loadable without pickle
        assert "metadata_json" in data.files


def test_bad_model_files(model, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing.npz"):
        SurfaceModel.load(tmp_path / "missing.npz")
    good = tmp_path / "good.npz"
    model.save(good)
    blob = good.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(SurfaceModelFileError, match=r"truncated.npz"):
        SurfaceModel.load(truncated)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip at all")
    with pytest.raises(SurfaceModelFileError, match=r"garbage.npz.*npz"):
        SurfaceModel.load(garbage)
    with np.load(good, allow_pickle=False) as data:
        members = {k: data[k] for k in data.files}
    missing = tmp_path / "missing_layer.npz"
    np.savez(missing, **{k: v for k, v in members.items() if k != "weight_1"})
    with pytest.raises(SurfaceModelFileError, match=r"missing_layer.npz.*weight_1"):
        SurfaceModel.load(missing)
    bad_json = tmp_path / "bad_json.npz"
    np.savez(bad_json, **{**members, "metadata_json": np.array("{not json")})
    with pytest.raises(SurfaceModelFileError, match=r"bad_json.npz.*JSON"):
        SurfaceModel.load(bad_json)
    bad_shape = tmp_path / "bad_shape.npz"
    np.savez(bad_shape, **{**members, "weight_1": members["weight_1"][:, :3]})
    with pytest.raises(SurfaceModelFileError, match=r"bad_shape.npz.*weight_1"):
        SurfaceModel.load(bad_shape)


def test_bad_meshes_and_units(tmp_path, ellipsoid_obj):
    with pytest.raises(ValueError, match=r"'furlong'.*'m', 'km'"):
        unit_to_m("furlong")
    with pytest.raises(ValueError, match=r"furlong"):
        load_mesh_m(ellipsoid_obj, "furlong")
    with pytest.raises(FileNotFoundError, match=r"nope.obj"):
        load_mesh_m(tmp_path / "nope.obj", "m")
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.update_faces(np.arange(len(mesh.faces)) != 0)  # punch a hole
    open_path = tmp_path / "open.obj"
    mesh.export(open_path)
    with pytest.raises(ValueError, match=r"not watertight"):
        load_mesh_m(open_path, "km")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_mesh_m(open_path, "km", allow_open=True)
    assert any("not watertight" in str(w.message) for w in caught)
    broken = tmp_path / "broken.obj"
    broken.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match=r"broken.obj"):
        load_mesh_m(broken, "m")


def test_cli_fit_surface(ellipsoid_obj, tmp_path):
    out = tmp_path / "cli.npz"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = [sys.executable, "-m", "spacegc_envs", "fit-surface", str(ellipsoid_obj)]
    opts = ["--unit", "km", "--out", str(out), "--quick", "--no-progress", "--epochs", "5"]
    opts += ["--lbfgs-iterations", "20", "--body", "ellipsoid", "--licence", "CC0"]
    opts += ["--target-m", "3100", "0", "0", "--activation", "sine", "--l4-weight", "0.5"]
    result = subprocess.run(cmd + opts, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "held-out" in result.stderr
    loaded = SurfaceModel.load(out)
    assert loaded.body_name == "ellipsoid" and loaded.source_licence == "CC0"
    assert loaded.length_unit == "km" and loaded.hidden_sizes == [16, 16]
    assert loaded.activation == "sine" and loaded.info["l4_weight"] == 0.5
    assert loaded.target_altitude_m == pytest.approx(loaded.altitude([3100.0, 0.0, 0.0]))

    from spacegc_envs.cli import main

    assert main(["fit-surface", str(ellipsoid_obj), "--unit", "parsec", "--out", str(out)]) == 2
