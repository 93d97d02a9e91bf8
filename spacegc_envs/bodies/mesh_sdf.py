"""Mesh loading (with units and checks) and a fast exact signed distance, outside positive.

``trimesh.proximity.signed_distance`` is positive *inside* and decides inside/outside by ray tests,
which cost about 3 ms per point on a 18k-face mesh without embree: too slow for the ~10^5 samples a
fit needs; and ``trimesh.proximity.closest_point`` gets slow far from the body (its candidate box is
as large as the distance, so it spans most of the body). Here the closest point is exact, searched
among the triangles having a vertex within ``d_v + L`` of the point (``d_v``: distance to the
nearest vertex, ``L``: longest edge; any point of a triangle is within ``L`` of each of its
vertices, so the closest triangle is always among them), a thin cap even far away. The sign comes
from the angle-weighted pseudo-normal of the closest feature (face, edge or vertex; Baerentzen &
Aanaes 2005), exact for a closed, consistently oriented mesh; degenerate cases fall back to
trimesh's ray test.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from spacegc_envs.bodies.units import unit_to_m

# Barycentric coordinate below which the closest point counts as lying on an edge/vertex. A loose
# value is safe: on a closed mesh the edge/vertex pseudo-normal gives the right sign for points
# whose closest point is merely near that edge or vertex.
_BARY_TOL = 1e-6


def load_mesh_m(
    path: str | Path, unit: str, *, allow_open: bool = False, rotation_z_deg: float = 0.0
) -> trimesh.Trimesh:
    """Load a triangle mesh (OBJ, PLY, STL, ... via trimesh) and scale it to metres.

    Not-watertight meshes are refused (ValueError) unless ``allow_open``: inside/outside, hence the
    altitude's sign, is undefined near a hole. With ``allow_open`` they are fitted with a warning.
    Inward-facing meshes (negative volume) are inverted. ``rotation_z_deg`` rotates the mesh
    about +z (counter-clockwise) after scaling.
    """
    scale = unit_to_m(unit)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(f"could not read mesh {path}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh {path} contains no triangles")
    if not mesh.is_watertight:
        message = (
            f"mesh {path} is not watertight (it has holes or non-manifold edges), so inside and "
            "outside, hence the altitude's sign, are ill-defined near its holes"
        )
        if not allow_open:
            raise ValueError(message + "; pass allow_open=True (CLI: --allow-open) to fit anyway")
        warnings.warn(message + "; fitting anyway (allow_open)", stacklevel=2)
    elif mesh.volume < 0:
        mesh.invert()  # faces wound inward: make normals point out
    mesh.apply_scale(scale)
    if rotation_z_deg:
        mesh.apply_transform(
            trimesh.transformations.rotation_matrix(np.radians(rotation_z_deg), [0, 0, 1])
        )
    return mesh


def mean_radius_m(mesh: trimesh.Trimesh) -> float:
    """Volume-equivalent radius (m) of a closed mesh in metres."""
    return float((3.0 * abs(mesh.volume) / (4.0 * np.pi)) ** (1.0 / 3.0))


class SignedDistance:
    """Exact signed distance to a closed triangle mesh, positive outside (``f(points) -> (N,)``)."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh
        face_normals = mesh.face_normals
        self._face_normals = face_normals
        # Angle-weighted vertex pseudo-normals and edge pseudo-normals (sum of the two faces').
        corner_terms = mesh.face_angles[:, :, None] * face_normals[:, None, :]
        vertex_normals = np.zeros((len(mesh.vertices), 3))
        np.add.at(vertex_normals, mesh.faces.ravel(), corner_terms.reshape(-1, 3))
        edge_normals = np.zeros((len(mesh.edges_unique), 3))
        np.add.at(edge_normals, mesh.faces_unique_edges.ravel(), np.repeat(face_normals, 3, axis=0))
        self._vertex_normals = vertex_normals
        self._edge_normals = edge_normals
        self._faces_edges = mesh.faces_unique_edges  # row k: edge (v_k, v_(k+1) mod 3)
        self._vertex_tree = cKDTree(mesh.vertices)
        self._vertex_faces = mesh.vertex_faces  # padded with -1
        self._triangles = mesh.triangles
        self._max_edge_m = float(mesh.edges_unique_length.max())

    def closest_point(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points, distances and triangle ids (exact) for points (N, 3)."""
        nearest_vertex_m, _ = self._vertex_tree.query(points)
        # 1.000001: keep triangles whose far vertex sits exactly at the bound despite rounding
        radius = nearest_vertex_m * 1.000001 + self._max_edge_m * 1.000001
        vertex_lists = self._vertex_tree.query_ball_point(points, radius)
        point_ids, face_ids = [], []
        for i, verts in enumerate(vertex_lists):
            faces = np.unique(self._vertex_faces[verts].ravel())
            faces = faces[faces >= 0]
            face_ids.append(faces)
            point_ids.append(np.full(len(faces), i))
        point_ids = np.concatenate(point_ids)
        face_ids = np.concatenate(face_ids)
        candidates = trimesh.triangles.closest_point(self._triangles[face_ids], points[point_ids])
        dist2 = np.einsum(
            "ij,ij->i", candidates - points[point_ids], candidates - points[point_ids]
        )
        # per point, the candidate with the smallest distance: sort by (point, distance)
        order = np.lexsort((dist2, point_ids))
        first = order[np.searchsorted(point_ids[order], np.arange(len(points)))]
        return candidates[first], np.sqrt(dist2[first]), face_ids[first]

    def __call__(self, points_m: np.ndarray) -> np.ndarray:
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        closest, distance, tri = self.closest_point(points)
        bary = trimesh.triangles.points_to_barycentric(self.mesh.triangles[tri], closest)
        small = ~(bary > _BARY_TOL)  # NaN (degenerate face) counts as small
        n_small = small.sum(axis=1)
        normals = self._face_normals[tri].copy()
        on_edge = n_small == 1
        if on_edge.any():
            j = np.argmax(small[on_edge], axis=1)  # vertex opposite the edge
            edge = self._faces_edges[tri[on_edge], (j + 1) % 3]
            normals[on_edge] = self._edge_normals[edge]
        on_vertex = n_small >= 2
        if on_vertex.any():
            j = np.argmax(~small[on_vertex], axis=1)  # the vertex itself (barycentric ~ 1)
            normals[on_vertex] = self._vertex_normals[self.mesh.faces[tri[on_vertex], j]]
        side = np.einsum("ij,ij->i", points - closest, normals)
        sign = np.sign(side)
        unsure = (sign == 0) & (distance > 0)
        if unsure.any():  # degenerate geometry: fall back to ray tests for these few points
            inside = self.mesh.ray.contains_points(points[unsure])
            sign[unsure] = np.where(inside, -1.0, 1.0)
        return sign * distance
