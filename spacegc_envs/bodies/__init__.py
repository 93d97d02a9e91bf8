"""Small-body shapes: smooth surface models (altitude as a small network) for landing events.

``SurfaceModel`` and the loaders need only numpy (heyoka for ``altitude_expression``, torch for
``to_torch``, both imported on use). The fitting tools (trimesh, scipy, torch) load lazily.
"""

from __future__ import annotations

from typing import Any

from spacegc_envs.bodies.surface_model import (
    SHIPPED_MODELS,
    SurfaceModel,
    SurfaceModelFileError,
    load_shipped_model,
    shipped_model_path,
)
from spacegc_envs.bodies.units import LENGTH_UNITS_M, unit_to_m

_LAZY = {
    "fit_surface_model": "spacegc_envs.bodies.fitting",
    "find_rotations_z": "spacegc_envs.bodies.fitting",
    "FitSettings": "spacegc_envs.bodies.fitting",
    "SignedDistance": "spacegc_envs.bodies.mesh_sdf",
    "load_mesh_m": "spacegc_envs.bodies.mesh_sdf",
}

__all__ = [
    "LENGTH_UNITS_M",
    "SHIPPED_MODELS",
    "FitSettings",
    "SignedDistance",
    "SurfaceModel",
    "SurfaceModelFileError",
    "find_rotations_z",
    "fit_surface_model",
    "load_mesh_m",
    "load_shipped_model",
    "shipped_model_path",
    "unit_to_m",
]


def __getattr__(name: str) -> Any:
    # Fitting pulls in trimesh/scipy; environments that only load a model should not pay for it.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
