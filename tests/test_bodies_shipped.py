"""The shipped Psyche and 67P surface models: metadata, targets, far field, and (when the public
meshes are found beside the checkout or at $SPACEGC_SHARED_MESHES) the errors at the real vertices."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from spacegc_envs.bodies import load_shipped_model, shipped_model_path

SHARED_MESHES = Path(
    os.environ.get(
        "SPACEGC_SHARED_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"
    )
)
SOURCES = {"psyche": ("psyche_shepard2021_km.obj", "km"), "67p": ("67P_raw_m.obj", "m")}
PSYCHE_TARGET_M = (122241.295, -4889.878, -1638.576)
COMET_TARGET_M = (2317.93, -178.89, 71.547)


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_shipped_model_metadata(name):
    model = load_shipped_model(name)
    assert shipped_model_path(name).parent.name in ("meshes", "_meshes")
    assert model.source_mesh.startswith(SOURCES[name][0])
    assert model.length_unit == SOURCES[name][1]
    assert model.source_licence and model.source_licence != "unknown"
    for key in ("heldout_rms_m", "heldout_max_m", "vertex_rms_m", "vertex_max_m"):
        assert model.fit_errors[key] > 0
    assert model.fit_errors["shell_sign_errors"] == 0
    assert shipped_model_path(name).stat().st_size < 1_000_000


# The landing environments' accuracy requirement: held-out samples within the fit band, % of R.
REQUIRED_HELDOUT_RMS_PCT, REQUIRED_HELDOUT_MAX_PCT = 0.5, 2.0


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_shipped_model_meets_accuracy_requirement(name):
    errors = load_shipped_model(name).fit_errors
    assert errors["heldout_rms_pct"] <= REQUIRED_HELDOUT_RMS_PCT
    assert errors["heldout_max_pct"] <= REQUIRED_HELDOUT_MAX_PCT
    assert errors["heldout_n"] >= 10_000


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_shipped_model_far_field_positive(name):
    """No spurious zero level between just outside the body and far beyond the start points."""
    model = load_shipped_model(name)
    radius = model.mean_radius_m
    rng = np.random.default_rng(0)
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.geomspace(2.0 * radius, 200.0 * radius, 200)
    points = (d[:, None, :] * r[None, :, None]).reshape(-1, 3)
    alt = model.altitude(points)
    assert np.all(alt > 0)
    assert np.all(np.abs(alt - (np.linalg.norm(points, axis=1) - radius)) <= model.nn_bound_m)


def test_psyche_target_on_surface():
    model = load_shipped_model("psyche")
    assert abs(model.altitude(PSYCHE_TARGET_M)) < 1.0
    assert model.target_m == list(PSYCHE_TARGET_M)
    assert 85.0 < model.rotation_z_deg < 97.0


def test_67p_level_through_target():
    model = load_shipped_model("67p")
    assert model.rotation_z_deg == 0.0
    assert model.target_m == list(COMET_TARGET_M)
    assert model.target_altitude_m == pytest.approx(model.altitude(COMET_TARGET_M), abs=1e-9)
    assert 0.0 < model.target_altitude_m < 150.0  # the target is ~50 m above the mesh


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_shipped_model_at_real_vertices(name):
    mesh_file, unit = SOURCES[name]
    path = SHARED_MESHES / mesh_file
    if not path.is_file():
        pytest.skip(f"public mesh {path} not available")
    from spacegc_envs.bodies import load_mesh_m

    model = load_shipped_model(name)
    mesh = load_mesh_m(path, unit, rotation_z_deg=model.rotation_z_deg)
    alt = model.altitude(np.asarray(mesh.vertices))
    assert np.sqrt(np.mean(alt**2)) <= model.fit_errors["vertex_rms_m"] * (1 + 1e-6) + 1e-6
    assert np.abs(alt).max() <= model.fit_errors["vertex_max_m"] * (1 + 1e-6) + 1e-6


@pytest.mark.parametrize(
    ("name", "level_m", "start_alt_m"), [("psyche", 1000.0, 60_000.0), ("67p", None, 6000.0)]
)
def test_shipped_event_fires_at_level_on_descent(name, level_m, start_alt_m):
    """Straight descent towards the target from the paper's start altitude, in non-dimensional
    units: the terminal event fires once, where the model altitude equals the level."""
    import heyoka as hy

    model = load_shipped_model(name)
    level_m = model.target_altitude_m if level_m is None else level_m
    target = np.asarray(model.target_m)
    length_m = model.mean_radius_m
    direction = target / np.linalg.norm(target)
    start = target + direction * start_alt_m  # roughly above the target
    x, y, z, vx, vy, vz = hy.make_vars("x", "y", "z", "vx", "vy", "vz")
    alt = model.altitude_expression(length_m * x, length_m * y, length_m * z)
    event = hy.t_event((alt - level_m) / length_m, direction=hy.event_direction.negative)
    zero = 0.0 * x
    ta = hy.taylor_adaptive(
        [(x, vx), (y, vy), (z, vz), (vx, zero), (vy, zero), (vz, zero)],
        [*(start / length_m), *(-direction)],
        t_events=[event],
        compact_mode=True,
    )
    outcome = ta.propagate_until(10.0)[0]
    assert outcome == hy.taylor_outcome(-1)
    assert model.altitude(ta.state[:3] * length_m) == pytest.approx(level_m, abs=1e-6)
