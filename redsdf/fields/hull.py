"""Face planes of a link's convex hull: a lower bound of its distance, tighter than its box.

Each face of a convex hull H lies on a plane ``n·x = b`` (``n`` the outward unit normal). The
signed distance to the convex polytope cut out by any subset of those planes is at least

    p(x) = max_k (n_k·x - b_k),

with equality inside it. That polytope contains H and H contains the link, so ``p`` never
exceeds the link's signed distance, inside or out (inside the link, the way to its surface is
never longer than the way to the polytope's). The maximum with the link's box distance
(another lower bound) is a lower bound too, and at least as tight as either:

    g(x) = max(box(x), p(x)).

Rounded links gain the most: a box leaves the corners' air, the hull's planes do not. A hull
has hundreds of faces; :func:`hull_planes` keeps the ``count`` of them that raise the bound the
most over points about the link (greedily), so the prior costs ``count`` dot products a link.
"""

from __future__ import annotations

import numpy as np
import trimesh

from redsdf.errors import RedsdfError

#: sample points per link for the greedy choice, and how far from the surface they reach (m)
SELECTION_POINTS = 4096
SELECTION_REACH = (0.001, 0.5)


def plane_distances(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``n_k·x - b_k`` ``(N, K)`` (m) at ``points`` ``(N, 3)``, planes ``normals`` ``(K, 3)``, ``offsets`` ``(K,)``."""
    return points @ normals.T - offsets


def box_distance(points: np.ndarray, centre: np.ndarray, half_extents: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Signed distance ``(N,)`` (m) from ``points`` ``(N, 3)`` to a box (rotation columns are its axes)."""
    excess = np.abs((points - centre) @ rotation) - half_extents
    return np.linalg.norm(np.clip(excess, 0.0, None), axis=1) + np.clip(excess.max(axis=1), None, 0.0)


def selection_points(mesh: trimesh.Trimesh, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(points (SELECTION_POINTS, 3), offset (SELECTION_POINTS,))`` (m) about ``mesh``: surface
    points moved out along their normal by a log-uniform ``offset`` within
    :data:`SELECTION_REACH`, the shells where the prior acts."""
    rng = np.random.default_rng(seed)
    base, face = trimesh.sample.sample_surface(mesh, SELECTION_POINTS, seed=int(rng.integers(2**31)))
    low, high = np.log(SELECTION_REACH)
    offset = np.exp(rng.uniform(low, high, SELECTION_POINTS))
    return base + mesh.face_normals[face] * offset[:, None], offset


def hull_planes(mesh: trimesh.Trimesh, box: tuple[np.ndarray, np.ndarray, np.ndarray], count: int,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` face planes of ``mesh``'s convex hull that tighten ``max(box, planes)`` the most.

    Args:
        mesh: the link's geometry (m), in the frame the planes are wanted in.
        box: ``(centre (3,), half_extents (3,), rotation (3, 3))`` of the box the planes add to.
        count: planes to keep, at least 1.
        seed: seed of the points the choice is measured on.

    Returns:
        ``(normals (count, 3), offsets (count,))``, outward unit normals and ``n·x`` on the plane
        (m). The greedy choice adds, in turn, the plane that raises the mean bound the most,
        each point weighted by one over its offset from the surface (a millimetre near the
        link counts as much as a centimetre farther out); once no plane helps, the first is
        repeated (a repeated plane leaves the maximum as it is).
    """
    if count < 1:
        raise RedsdfError(f"a link needs at least one hull plane, got {count}: use count >= 1")
    hull = mesh.convex_hull
    normals = np.asarray(hull.face_normals, dtype=np.float64)
    offsets = np.einsum("ij,ij->i", normals, hull.triangles[:, 0])
    _, unique = np.unique(np.round(np.column_stack([normals, offsets]), 9), axis=0, return_index=True)
    normals, offsets = normals[np.sort(unique)], offsets[np.sort(unique)]
    points, offset = selection_points(mesh, seed)
    bound = box_distance(points, *box)
    weight = 1.0 / offset
    candidates = plane_distances(points, normals, offsets)
    chosen: list[int] = []
    for _ in range(min(count, len(normals))):
        gain = (np.clip(candidates - bound[:, None], 0.0, None) * weight[:, None]).sum(axis=0)
        best = int(np.argmax(gain))
        if gain[best] <= 0.0 and chosen:
            break
        chosen.append(best)
        bound = np.maximum(bound, candidates[:, best])
    chosen += [chosen[0]] * (count - len(chosen))
    return normals[chosen], offsets[chosen]
