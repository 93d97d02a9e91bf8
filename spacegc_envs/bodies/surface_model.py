"""Smooth surface model of a small body: altitude as a small tanh network of position.

Form (all lengths in metres, ``x`` in the scenario's body-fixed frame)::

    altitude(x) = |x| - R + R * NN(Rz(-theta) x / R)

``R`` is the body's mean (volume-equivalent) radius, ``theta`` = ``rotation_z_deg`` the rotation
about +z (counter-clockwise) that carries the source mesh into the scenario frame, and ``NN`` a
multilayer perceptron with a linear output, fitted to the residual ``(sdf(x) - |x| + R) / R`` of
the mesh's signed distance (outside positive). Hidden activations (``activation``): ``"sin-tanh"``
(first hidden layer sine, SIREN-like, the others tanh; the shipped models: the sine layer resolves
the bilobed 67P several times better at equal size), ``"sine"`` (all hidden layers sine, SIREN) or
``"tanh"`` (all tanh).

Why this form: the landing environments evaluate the altitude along the whole trajectory as a
heyoka event, starting tens of km away, so a spurious zero far from the body would end an episode
early. Bounded hidden units (|sin|, |tanh| <= 1) bound ``|NN|`` by ``B = |b_out| + sum |w_out|``,
hence ``altitude > 0`` for
every ``|x| > R (1 + B)`` (stored as ``fit_errors["positive_beyond_m"]``); inside that radius
positivity is checked on samples at fit time. The function is smooth (C-infinity) everywhere except
at the origin, deep inside the body, as heyoka's event detection requires.

The weights are stored in the mesh frame and for normalised input ``u = x_mesh / R``; the rotation
and the ``1 / R`` scale are folded into the first layer (and ``R`` into the last) when the model is
built, identically for numpy, heyoka and torch, so the three paths agree to rounding.

The heyoka expression embeds the weights as numeric constants (no runtime parameters), so it can be
dropped into any integrator without reserving ``par[]`` slots.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spacegc_envs.bodies.units import unit_to_m

FORMAT_NAME = "spacegc-envs surface model"
FORMAT_VERSION = 1

# Shipped models: name accepted by load_shipped_model -> file name in meshes/.
SHIPPED_MODELS: dict[str, str] = {"psyche": "psyche.npz", "67p": "67p.npz"}

ACTIVATIONS = ("tanh", "sin-tanh", "sine")

_REQUIRED_METADATA: dict[str, type | tuple[type, ...]] = {
    "body_name": str,
    "length_unit": str,
    "mean_radius_m": (int, float),
    "source_mesh": str,
    "source_licence": str,
    "fit_errors": dict,
    "rotation_z_deg": (int, float),
    "activation": str,
    "n_layers": int,
}


class SurfaceModelFileError(ValueError):
    """A surface-model file that exists but cannot be used (malformed, truncated, inconsistent)."""


def _rotation_z(deg: float) -> np.ndarray:
    """Matrix of the counter-clockwise rotation by ``deg`` degrees about +z."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class SurfaceModel:
    """Altitude above a small body's surface as a smooth function of body-fixed position (m).

    Parameters
    ----------
    weights, biases:
        Layer ``i`` maps ``h -> act(weights[i] @ h + biases[i])`` (linear for the last layer);
        ``weights[0]`` has 3 columns and the last layer one row. They act on ``x_mesh / R``.
    mean_radius_m:
        ``R`` of the form above (the body's volume-equivalent radius).
    body_name, length_unit, source_mesh, source_licence:
        Provenance. ``length_unit`` is the source mesh's unit; the API here is always metres.
    fit_errors:
        Measured errors (metres, or % of ``R`` for keys ending in ``_pct``); see fitting.py.
    rotation_z_deg:
        Rotation about +z carrying the mesh frame into this model's (the scenario's) frame.
    target_m, target_altitude_m:
        Optional landing target (scenario frame, m) and the model's altitude there, recorded so
        that an environment can use the level set through its target.
    """

    def __init__(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        *,
        mean_radius_m: float,
        body_name: str,
        length_unit: str,
        source_mesh: str,
        source_licence: str,
        fit_errors: dict[str, float] | None = None,
        rotation_z_deg: float = 0.0,
        target_m: Sequence[float] | None = None,
        target_altitude_m: float | None = None,
        activation: str = "tanh",
        info: dict[str, Any] | None = None,
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"unsupported activation {activation!r} (known: {ACTIVATIONS})")
        unit_to_m(length_unit)  # validates the unit name
        self.weights = [np.array(w, dtype=np.float64) for w in weights]
        self.biases = [np.array(b, dtype=np.float64).reshape(-1) for b in biases]
        _check_layers(self.weights, self.biases)
        self.mean_radius_m = float(mean_radius_m)
        if not (self.mean_radius_m > 0 and math.isfinite(self.mean_radius_m)):
            raise ValueError(f"mean_radius_m must be positive and finite, got {mean_radius_m}")
        self.body_name = str(body_name)
        self.length_unit = str(length_unit)
        self.source_mesh = str(source_mesh)
        self.source_licence = str(source_licence)
        self.fit_errors = {k: float(v) for k, v in (fit_errors or {}).items()}
        self.rotation_z_deg = float(rotation_z_deg)
        self.target_m = None if target_m is None else [float(v) for v in target_m]
        self.target_altitude_m = None if target_altitude_m is None else float(target_altitude_m)
        self.activation = activation
        self.info = dict(info or {})
        self._fold()
        self._cfunc = None

    # ---------------------------------------------------------------- construction helpers
    def _fold(self) -> None:
        """Fold rotation and scales into effective first/last layers (metres in, metres out)."""
        radius = self.mean_radius_m
        self._w_eff = [w.copy() for w in self.weights]
        self._b_eff = [b.copy() for b in self.biases]
        # x_mesh = Rz(theta)^T x, u = x_mesh / R  =>  W0 u = (W0 Rz(theta)^T / R) x
        self._w_eff[0] = self.weights[0] @ _rotation_z(self.rotation_z_deg).T / radius
        self._w_eff[-1] = self.weights[-1] * radius
        self._b_eff[-1] = self.biases[-1] * radius
        # tanh hidden units lie in (-1, 1): bound on |R * NN|, hence altitude > 0 beyond R + bound.
        self.nn_bound_m = float(np.abs(self._b_eff[-1]).sum() + np.abs(self._w_eff[-1]).sum())

    def with_rotation_z(self, rotation_z_deg: float) -> SurfaceModel:
        """Copy of this model with another orientation (same weights and provenance)."""
        return SurfaceModel(
            self.weights,
            self.biases,
            mean_radius_m=self.mean_radius_m,
            body_name=self.body_name,
            length_unit=self.length_unit,
            source_mesh=self.source_mesh,
            source_licence=self.source_licence,
            fit_errors=self.fit_errors,
            rotation_z_deg=rotation_z_deg,
            target_m=self.target_m,
            target_altitude_m=self.target_altitude_m,
            activation=self.activation,
            info=self.info,
        )

    def _is_sine(self, layer: int) -> bool:
        return _is_sine_layer(self.activation, layer)

    @property
    def hidden_sizes(self) -> list[int]:
        return [w.shape[0] for w in self.weights[:-1]]

    @property
    def n_parameters(self) -> int:
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))

    def __repr__(self) -> str:
        return (
            f"SurfaceModel(body={self.body_name!r}, R={self.mean_radius_m:.6g} m, "
            f"hidden={self.hidden_sizes}, rotation_z_deg={self.rotation_z_deg:.9g}, "
            f"source={self.source_mesh!r})"
        )

    # ---------------------------------------------------------------- evaluation
    def altitude(self, points_m: Any) -> np.ndarray | float:
        """Altitude (m) at body-fixed points (m): shape (3,) -> float, (N, 3) -> (N,)."""
        points = np.asarray(points_m, dtype=np.float64)
        if points.shape[-1:] != (3,) or points.ndim > 2:
            raise ValueError(f"points_m must have shape (3,) or (N, 3), got {points.shape}")
        single = points.ndim == 1
        points = np.atleast_2d(points)
        h = points
        last = len(self._w_eff) - 1
        for i, (w, b) in enumerate(zip(self._w_eff, self._b_eff, strict=True)):
            h = h @ w.T + b
            if i < last:
                h = np.sin(h) if self._is_sine(i) else np.tanh(h)
        altitude = np.sqrt(np.einsum("ij,ij->i", points, points)) - self.mean_radius_m + h[:, 0]
        return float(altitude[0]) if single else altitude

    def gradient_bound(self) -> float:
        """A rigorous bound on ``|grad altitude|`` everywhere (but at the origin): 1 for ``|x|``
        plus a bound on the network's gradient ``W_n D_(n-1) ... D_1 W_1``, whose diagonal
        activation slopes ``D`` lie in [-1, 1] (tanh, sine): the smaller of the product of the
        layers' spectral norms and the norm of ``|W_n| ... |W_1|`` (entrywise absolute values).
        Psyche's shipped model: 15.6, about 11 times its largest sampled gradient (1.39)."""
        spectral = float(np.prod([np.linalg.norm(w, 2) for w in self._w_eff]))
        product = np.abs(self._w_eff[-1])
        for w in reversed(self._w_eff[:-1]):
            product = product @ np.abs(w)
        return 1.0 + min(spectral, float(np.linalg.norm(product)))

    def altitude_expression(self, x: Any, y: Any, z: Any) -> Any:
        """heyoka expression of the altitude (m) for position expressions ``x, y, z`` in metres.

        The weights are numeric constants. Typical use in a non-dimensional integrator with
        length unit ``L`` (m)::

            alt = model.altitude_expression(L * x, L * y, L * z)
            ev = hy.t_event((alt - level_m) / L, direction=hy.event_direction.negative)
        """
        import heyoka as hy

        inputs = [hy.expression(v) if isinstance(v, (int, float)) else v for v in (x, y, z)]
        h = inputs
        last = len(self._w_eff) - 1
        for i, (w, b) in enumerate(zip(self._w_eff, self._b_eff, strict=True)):
            h_new = []
            for row, bias in zip(w, b, strict=True):
                pre = hy.sum([float(c) * v for c, v in zip(row, h, strict=True)]) + float(bias)
                if i < last:
                    pre = hy.sin(pre) if self._is_sine(i) else hy.tanh(pre)
                h_new.append(pre)
            h = h_new
        radius = hy.sqrt(hy.sum([v * v for v in inputs]))
        return radius - self.mean_radius_m + h[0]

    def altitude_cfunc(self) -> Any:
        """Compiled heyoka cfunc ``f(points)``: points (3,) or C-contiguous (3, N) -> (1,)/(1, N).

        Compiled once per model (about a second) and cached; this is the fastest path for single
        points (see meshes/README.md for measured costs).
        """
        if self._cfunc is None:
            import heyoka as hy

            x, y, z = hy.make_vars("x", "y", "z")
            self._cfunc = hy.cfunc([self.altitude_expression(x, y, z)], [x, y, z])
        return self._cfunc

    def to_torch(self) -> Any:
        """torch.nn.Module (float64) mapping (N, 3) metres to (N,) altitude in metres.

        For users who want gradients; the environments do not need torch.
        """
        import torch

        weights = [torch.tensor(w) for w in self._w_eff]
        biases = [torch.tensor(b) for b in self._b_eff]
        radius = self.mean_radius_m
        activation = self.activation

        class _SurfaceAltitude(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.layers = torch.nn.ModuleList()
                for w, b in zip(weights, biases, strict=True):
                    layer = torch.nn.Linear(w.shape[1], w.shape[0], dtype=torch.float64)
                    with torch.no_grad():
                        layer.weight.copy_(w)
                        layer.bias.copy_(b)
                    self.layers.append(layer)
                self.radius_m = radius

            def forward(self, points_m: torch.Tensor) -> torch.Tensor:
                h = points_m
                for i, layer in enumerate(self.layers[:-1]):
                    pre = layer(h)
                    h = torch.sin(pre) if _is_sine_layer(activation, i) else torch.tanh(pre)
                out = self.layers[-1](h)[..., 0]
                return torch.linalg.vector_norm(points_m, dim=-1) - self.radius_m + out

        return _SurfaceAltitude()

    # ---------------------------------------------------------------- file format
    def metadata(self) -> dict[str, Any]:
        return {
            "body_name": self.body_name,
            "length_unit": self.length_unit,
            "mean_radius_m": self.mean_radius_m,
            "source_mesh": self.source_mesh,
            "source_licence": self.source_licence,
            "fit_errors": self.fit_errors,
            "rotation_z_deg": self.rotation_z_deg,
            "target_m": self.target_m,
            "target_altitude_m": self.target_altitude_m,
            "activation": self.activation,
            "n_layers": len(self.weights),
            "info": self.info,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as an npz archive that loads with ``allow_pickle=False``.

        Members: ``format`` (str), ``format_version`` (int), ``metadata_json`` (str, JSON of
        ``metadata()``), ``weight_<i>`` / ``bias_<i>`` (float64) for i = 0 .. n_layers - 1.
        """
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "format": np.array(FORMAT_NAME),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "metadata_json": np.array(json.dumps(self.metadata(), sort_keys=True)),
        }
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"weight_{i}"] = w
            arrays[f"bias_{i}"] = b
        path.parent.mkdir(parents=True, exist_ok=True)
        # Write next to the target and rename, so an interrupted save never leaves a torn file.
        fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(fh, **arrays)
            os.chmod(tmp, 0o644)  # mkstemp creates 0600; a model file is meant to be shared
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike) -> SurfaceModel:
        """Read a file written by :meth:`save`; never executes code (``allow_pickle=False``).

        Raises FileNotFoundError for a missing file and SurfaceModelFileError (a ValueError) that
        names the file and the problem for anything malformed, truncated or inconsistent.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"surface model file not found: {path}")

        def bad(problem: str) -> SurfaceModelFileError:
            return SurfaceModelFileError(f"invalid surface model file {path}: {problem}")

        try:
            with np.load(path, allow_pickle=False) as data:
                members = {name: data[name] for name in data.files}
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
            raise bad(f"not a readable npz archive (truncated or corrupt?): {exc}") from exc

        for key in ("format", "format_version", "metadata_json"):
            if key not in members:
                raise bad(f"missing member {key!r}")
        if str(members["format"]) != FORMAT_NAME:
            raise bad(f"format is {str(members['format'])!r}, expected {FORMAT_NAME!r}")
        try:
            version = int(members["format_version"])
        except (TypeError, ValueError) as exc:
            raise bad("format_version is not an integer") from exc
        if version != FORMAT_VERSION:
            raise bad(f"format_version {version} is not supported (this code reads 1)")
        try:
            meta = json.loads(str(members["metadata_json"]))
        except json.JSONDecodeError as exc:
            raise bad(f"metadata_json is not valid JSON: {exc}") from exc
        if not isinstance(meta, dict):
            raise bad("metadata_json is not a JSON object")
        for key, kind in _REQUIRED_METADATA.items():
            if key not in meta:
                raise bad(f"metadata lacks {key!r}")
            if isinstance(meta[key], bool) or not isinstance(meta[key], kind):
                raise bad(f"metadata {key!r} has the wrong type ({type(meta[key]).__name__})")
        n_layers = meta["n_layers"]
        weights, biases = [], []
        for i in range(n_layers):
            for key in (f"weight_{i}", f"bias_{i}"):
                if key not in members:
                    raise bad(f"missing member {key!r} (metadata says {n_layers} layers)")
                arr = members[key]
                if arr.dtype.kind != "f" or not np.all(np.isfinite(arr)):
                    raise bad(f"{key} is not a finite float array")
            weights.append(members[f"weight_{i}"])
            biases.append(members[f"bias_{i}"])
        try:
            _check_layers(weights, biases)
            return cls(
                weights,
                biases,
                mean_radius_m=meta["mean_radius_m"],
                body_name=meta["body_name"],
                length_unit=meta["length_unit"],
                source_mesh=meta["source_mesh"],
                source_licence=meta["source_licence"],
                fit_errors=meta["fit_errors"],
                rotation_z_deg=meta["rotation_z_deg"],
                target_m=meta.get("target_m"),
                target_altitude_m=meta.get("target_altitude_m"),
                activation=meta["activation"],
                info=meta.get("info") or {},
            )
        except (TypeError, ValueError) as exc:
            raise bad(str(exc)) from exc


def _is_sine_layer(activation: str, layer: int) -> bool:
    """Whether hidden layer ``layer`` (0 = first) is sine under ``activation`` (else tanh)."""
    return activation == "sine" or (activation == "sin-tanh" and layer == 0)


def _check_layers(weights: Sequence[np.ndarray], biases: Sequence[np.ndarray]) -> None:
    """Raise ValueError unless the layers chain 3 -> ... -> 1 with matching biases."""
    if len(weights) < 1 or len(weights) != len(biases):
        raise ValueError(f"need as many weight as bias arrays (>= 1), got {len(weights)}")
    n_in = 3
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        if w.ndim != 2 or w.shape[1] != n_in:
            raise ValueError(f"weight_{i} has shape {w.shape}, expected (n, {n_in})")
        if b.shape != (w.shape[0],):
            raise ValueError(f"bias_{i} has shape {b.shape}, expected ({w.shape[0]},)")
        n_in = w.shape[0]
    if n_in != 1:
        raise ValueError(f"last layer has {n_in} outputs, expected 1")


def shipped_model_path(name: str) -> Path:
    """Path of a shipped model file ("psyche" or "67p").

    Looks first in ``spacegc_envs/_meshes/`` (where the wheel puts the repository's ``meshes/``
    folder), then in ``meshes/`` next to the package (source and editable checkouts).
    """
    key = name.lower()
    if key not in SHIPPED_MODELS:
        raise ValueError(f"unknown shipped model {name!r}; available: {sorted(SHIPPED_MODELS)}")
    package_dir = Path(__file__).resolve().parents[1]
    candidates = [
        package_dir / "_meshes" / SHIPPED_MODELS[key],
        package_dir.parent / "meshes" / SHIPPED_MODELS[key],
    ]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    tried = ", ".join(str(c) for c in candidates)
    raise FileNotFoundError(f"shipped surface model {name!r} not found (looked in: {tried})")


def load_shipped_model(name: str) -> SurfaceModel:
    """Load a shipped surface model: "psyche" or "67p" (case-insensitive)."""
    return SurfaceModel.load(shipped_model_path(name))
