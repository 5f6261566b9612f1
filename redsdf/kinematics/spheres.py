"""Spheres that cover a link's surface and stick out of it by at most a set distance.

A distance constraint on a link's surface points only holds at those points: an obstacle's
edge can reach between them (on the Panda, 16 points per link leave surface points up to
3-10 cm from the nearest collision point; ``python -m benchmarks.collision_coverage``). A constraint
on covering spheres holds for the whole link: if every sphere of centre ``c`` and radius ``r``
keeps ``d(c) >= r + margin`` from an obstacle with an exact (1-Lipschitz) distance ``d``, every
point of every sphere is ``margin`` away, and so is the surface they cover. This is how cuRobo
represents robots; its spheres are fitted by optimisation, ours by the greedy cover below.

Construction, per mesh:

1. Candidate centres on a grid inside the mesh, each with its inscribed radius ``ρ`` (the
   distance to the surface, exact signed distances from libigl with winding-number signs).
   A surface sample that no candidate can reach becomes a candidate itself, with ``ρ = 0``.
2. A candidate may take radius ``ρ + protrusion``. Every point of that sphere is within
   ``protrusion`` of the inscribed ball, so it sticks out of the mesh by at most ``protrusion``:
   that is how conservative the spheres are.
3. Greedy set cover of a dense area-weighted surface sample: take the candidate that covers
   the most uncovered samples until all are covered.
4. Each sample is assigned to the chosen sphere it is deepest inside, and each sphere's radius
   shrinks to its farthest assigned sample.

The samples are covered exactly; a surface point between samples lies outside the spheres by
about the samples' spacing at most (Panda links at 2 cm: 1.9 mm; :func:`uncovered_distance`
measures it).
"""

from __future__ import annotations

import hashlib

import igl
import numpy as np
import torch
import trimesh

from redsdf.errors import RedsdfError

SAMPLE_SPACING = 0.004
"""Surface samples are drawn at one per ``SAMPLE_SPACING²`` (m²) of area, ..."""

SAMPLE_RANGE = (3000, 20000)
"""... and at least and at most this many per mesh."""

GRID_CELLS_ACROSS = 5
"""The candidate grid has at least this many cells across the mesh's thinnest extent."""

MAX_CANDIDATES = 2000
"""Candidate centres kept per mesh (a seeded random subset of the grid beyond that)."""

_COVERS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # covers by mesh content and settings (0.15 s per Panda link)


def _interior_candidates(mesh: trimesh.Trimesh, spacing: float,
                         rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Grid points inside ``mesh`` (N, 3) and their distances to its surface (N,), in m."""
    step = min(spacing, float(mesh.extents.min()) / GRID_CELLS_ACROSS)
    low, high = mesh.bounds
    axes = [np.arange(a + step / 2, b, step) for a, b in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    signed = igl.signed_distance(grid, np.asarray(mesh.vertices, dtype=np.float64),
                                 np.asarray(mesh.faces, dtype=np.int64))[0]
    inside = np.flatnonzero(signed < 0)
    if len(inside) > MAX_CANDIDATES:
        inside = np.sort(rng.choice(inside, MAX_CANDIDATES, replace=False))
    return grid[inside], -signed[inside]


def cover_with_spheres(mesh: trimesh.Trimesh, protrusion: float, spacing: float = 0.01,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering the surface of ``mesh``, each sticking out of it by at most ``protrusion``.

    Args:
        mesh: a closed triangle mesh (m).
        protrusion: the most a sphere may reach outside the mesh (m, > 0). Smaller values give
            tighter and more spheres (the Panda's moving links take 2-14 each at 2 cm, 4-21
            at 1.5 cm).
        spacing: candidate grid spacing (m), refined for thin meshes.
        seed: seed of the surface sample.

    Returns:
        ``(centres (S, 3) in the mesh frame, radii (S,))``, in m, largest coverage first.
    """
    if not protrusion > 0:
        raise RedsdfError(f"sphere protrusion must be positive (m), got {protrusion}")
    content = hashlib.sha1(np.ascontiguousarray(mesh.vertices).tobytes() + np.ascontiguousarray(mesh.faces).tobytes())
    key = (content.hexdigest(), float(protrusion), float(spacing), int(seed))
    if key not in _COVERS:
        _COVERS[key] = _greedy_cover(mesh, protrusion, spacing, seed)
    centres, radii = _COVERS[key]
    return centres.copy(), radii.copy()


def _greedy_cover(mesh: trimesh.Trimesh, protrusion: float, spacing: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1-4 of the module docstring."""
    rng = np.random.default_rng(seed)
    centres, inscribed = _interior_candidates(mesh, spacing, rng)
    if len(centres) == 0:
        raise RedsdfError("mesh has no interior grid point to centre a sphere on: is it closed and non-degenerate?")
    count = int(np.clip(mesh.area / SAMPLE_SPACING**2, *SAMPLE_RANGE))
    surface = trimesh.sample.sample_surface(mesh, count, seed=seed)[0]
    gap = torch.cdist(torch.as_tensor(centres, dtype=torch.float32),
                      torch.as_tensor(surface, dtype=torch.float32)).numpy()
    # (N, M), >= 0 where the candidate covers the sample
    depth = (inscribed + protrusion)[:, None].astype(np.float32) - gap
    alone = np.flatnonzero((depth < 0).all(axis=0))
    if len(alone):  # samples no interior candidate reaches (sharp corners, thin parts) centre their own sphere
        centres = np.concatenate([centres, surface[alone]])
        inscribed = np.concatenate([inscribed, np.zeros(len(alone))])
        extra = torch.cdist(torch.as_tensor(surface[alone], dtype=torch.float32),
                            torch.as_tensor(surface, dtype=torch.float32)).numpy()
        gap = np.concatenate([gap, extra])
        depth = np.concatenate([depth, np.float32(protrusion) - extra])
    covers = depth >= 0
    uncovered = np.ones(len(surface), dtype=bool)
    gain = covers.sum(axis=1)  # uncovered samples each candidate covers, updated as samples get covered
    chosen: list[int] = []
    while uncovered.any():
        best = int(np.argmax(gain))
        chosen.append(best)
        newly = np.flatnonzero(covers[best] & uncovered)
        uncovered[newly] = False
        gain -= covers[:, newly].sum(axis=1)
    owner = np.argmax(depth[chosen], axis=0)  # each sample's deepest chosen sphere
    radii = np.array([gap[c, owner == i].max(initial=0.0) for i, c in enumerate(chosen)], dtype=np.float64)
    used = radii > 0
    return centres[chosen][used], radii[used]


def uncovered_distance(surface: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """How far (m) each point of ``surface`` (M, 3) lies outside the union of the spheres (0 inside)."""
    gap = torch.cdist(torch.as_tensor(surface), torch.as_tensor(centres)).numpy() - radii[None]
    return np.clip(gap.min(axis=1), 0.0, None)
