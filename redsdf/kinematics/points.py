"""Collision points on link surfaces, sampled once in each link's frame.

Sampling: ``oversample * P`` candidates are drawn area-weighted over the union of all link
meshes posed at the robot's home configuration (so every square metre of surface is equally
likely, whatever link it belongs to), then farthest-point sampling keeps ``P`` of them, which
spreads the points evenly over the surface instead of leaving random clumps and holes. Each
point keeps its link and its coordinates in that link's frame, so posing it later is one
rigid transform per point.
"""

from __future__ import annotations

import numpy as np
import trimesh

_MIN_CANDIDATES = 2048
_MAX_CANDIDATES = 200_000


def farthest_point_indices(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``count`` rows of ``points`` (N, 3) chosen by greedy farthest-point sampling."""
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = rng.integers(len(points))
    nearest = np.linalg.norm(points - points[chosen[0]], axis=1)
    for i in range(1, count):
        chosen[i] = int(np.argmax(nearest))
        np.minimum(nearest, np.linalg.norm(points - points[chosen[i]], axis=1), out=nearest)
    return chosen


def sample_surface_points(
    meshes: list[trimesh.Trimesh], home_poses: np.ndarray, count: int, seed: int = 0, oversample: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """Spread ``count`` points evenly over the surfaces of posed link meshes.

    Args:
        meshes: one mesh per link, each in its link frame (m).
        home_poses: (M, 4, 4) link poses used to place the meshes for even spacing.
        count: number of points P (>= 1).
        seed: random seed; the same seed gives the same points.
        oversample: candidates drawn per kept point before farthest-point sampling.

    Returns:
        ``(mesh_index (P,) int64, local (P, 3) float64)``: which mesh each point lies on and its
        coordinates in that mesh's link frame.
    """
    rng = np.random.default_rng(seed)
    areas = np.concatenate([m.area_faces for m in meshes])
    owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
    n_candidates = int(np.clip(oversample * count, max(_MIN_CANDIDATES, count), max(_MAX_CANDIDATES, count)))
    faces = rng.choice(len(areas), size=n_candidates, p=areas / areas.sum())
    triangles = np.concatenate([m.triangles for m in meshes])[faces]
    u, v = rng.random((2, n_candidates, 1))
    flip = (u + v) > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    local = triangles[:, 0] + u * (triangles[:, 1] - triangles[:, 0]) + v * (triangles[:, 2] - triangles[:, 0])
    mesh_index = owner[faces]
    rotation, translation = home_poses[mesh_index, :3, :3], home_poses[mesh_index, :3, 3]
    world = np.einsum("nij,nj->ni", rotation, local) + translation
    keep = farthest_point_indices(world, count, rng)
    return mesh_index[keep].astype(np.int64), local[keep]
