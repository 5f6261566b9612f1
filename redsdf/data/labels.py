"""Exact signed-distance labels for points around a triangle mesh (libigl, float64).

The sign comes from the generalized winding number, which stays correct on meshes that are
not watertight; the magnitude is the exact distance to the closest triangle. The label's
gradient direction (the unit vector from the closest point, flipped inside) is returned as
the normal target: unlike the surface normal carried along an offset, it is right near
concavities and far away.
"""

from __future__ import annotations

import igl
import numpy as np
import trimesh
from tqdm.auto import tqdm

_CHUNK = 65536


def signed_distance_gradient(points: np.ndarray, closest: np.ndarray, signed: np.ndarray,
                             closest_face_normal: np.ndarray) -> np.ndarray:
    """Unit gradient (N, 3) of a signed distance ``signed`` (N,) whose closest points are
    ``closest`` (N, 3): away from the closest point outside, towards it inside, and the
    closest face's normal (N, 3) for points on the surface (distance below 1e-9 m)."""
    offset = points - closest
    length = np.linalg.norm(offset, axis=1)
    return np.where((length < 1e-9)[:, None], closest_face_normal,
                    offset / np.maximum(length, 1e-300)[:, None] * np.sign(signed)[:, None])


def exact_signed_distance(mesh: trimesh.Trimesh, points: np.ndarray, progress: bool = False,
                          desc: str = "labelling") -> tuple[np.ndarray, np.ndarray]:
    """Exact signed distance and its gradient direction at ``points``.

    Args:
        mesh: triangle mesh in metres.
        points: ``(N, 3)`` query points in metres.
        progress: show a progress bar over chunks of points.

    Returns:
        ``(distance (N,), normal (N, 3))`` in float64: positive outside, negative inside;
        ``normal`` is the unit gradient of the signed distance, taken from the closest face's
        normal where the point lies on the surface (distance below 1e-9 m).
    """
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    points = np.ascontiguousarray(points, dtype=np.float64)
    distance = np.empty(len(points))
    normal = np.empty((len(points), 3))
    face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
    starts = range(0, len(points), _CHUNK)
    for start in tqdm(starts, desc=desc, unit="chunk", disable=not progress, leave=False):
        chunk = points[start:start + _CHUNK]
        s, face, closest, _ = igl.signed_distance(
            chunk, vertices, faces, sign_type=igl.SIGNED_DISTANCE_TYPE_WINDING_NUMBER)
        # igl returns (1 - 2w) times the distance, w the winding number: on an open mesh w is
        # fractional and so is that factor; keep its sign, take the magnitude from the closest point
        s = np.where(s < 0, -1.0, 1.0) * np.linalg.norm(chunk - closest, axis=1)
        distance[start:start + _CHUNK] = s
        normal[start:start + _CHUNK] = signed_distance_gradient(chunk, closest, s, face_normals[face])
    return distance, normal
