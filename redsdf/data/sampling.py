"""Training points around a mesh: on the surface, near it, in a mid shell and far away.

Every point, wherever it was drawn, is then labelled with the exact signed distance
(:mod:`redsdf.data.labels`); the way a point was drawn only decides where points are dense.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from redsdf._settings import check_settings, setting
from redsdf.errors import RedsdfError

#: region codes stored per point in the dataset
SURFACE, NEAR, MID, FAR = 0, 1, 2, 3
REGION_NAMES = {SURFACE: "surface", NEAR: "near", MID: "mid", FAR: "far"}


@dataclass(frozen=True)
class SamplingConfig:
    """How many points to draw where. Distances in metres.

    surface: points on the faces, area-weighted (label 0, normal = face normal).
    near: surface points moved along the normal by N(0, near_sigma), both sides.
    mid: half moved along the normal by a log-uniform offset in [near_sigma, mid_max] (either
        side), half uniform in the bounding box grown by mid_max.
    far: uniform directions about the centre, at radius R + far_radius u² (u uniform in [0, 1],
        R the bounding radius): denser near the object.
    """

    surface: int = setting(50_000, "points on the surface", minimum=0)
    near: int = setting(300_000, "points offset along the normal by N(0, near_sigma)", minimum=0)
    mid: int = setting(150_000, "points near_sigma .. mid_max off the surface, and in the grown box", minimum=0)
    far: int = setting(150_000, "points in the far shell", minimum=0)
    near_sigma: float = setting(0.01, "std of near offsets, m", above=0)
    mid_max: float = setting(0.5, "largest mid offset, m", above=0)
    far_radius: float = setting(3.0, "the far shell reaches this far beyond the bounding sphere, m", above=0)
    seed: int = setting(0, "seed of the sampling", minimum=0, maximum=2**32 - 1)

    def __post_init__(self):
        check_settings(self)
        if self.surface + self.near + self.mid + self.far == 0:
            raise RedsdfError("all point counts are zero: ask for at least some near or surface points",
                              params=("near", "surface"))
        if not 0 < self.near_sigma < self.mid_max < self.far_radius:
            raise RedsdfError("need 0 < near_sigma < mid_max < far_radius (metres), got "
                              f"{self.near_sigma}, {self.mid_max}, {self.far_radius}",
                              params=("near_sigma", "mid_max", "far_radius"))

    def as_dict(self) -> dict:
        return asdict(self)


#: points drawn per configuration of an articulated object by default
ROBOT_SAMPLING = SamplingConfig(surface=100, near=300, mid=100, far=20)


def bounding_sphere(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """Centre (3,) of the mesh's axis-aligned bounds and the radius (m) that encloses all vertices."""
    centre = mesh.bounds.mean(axis=0)
    radius = float(np.linalg.norm(mesh.vertices - centre, axis=1).max())
    return centre, radius


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_points(mesh: trimesh.Trimesh, config: SamplingConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draw points as ``config`` says.

    Returns:
        ``(points (N, 3), surface_normal (N, 3), region (N,))``: the surface normal is the
        face normal for surface points and zero elsewhere; region codes are SURFACE/NEAR/MID/FAR.
    """
    rng = np.random.default_rng(config.seed)
    centre, radius = bounding_sphere(mesh)
    n_mid_offset = config.mid // 2
    n_on_faces = config.surface + config.near + n_mid_offset
    on_faces, face_index = trimesh.sample.sample_surface(mesh, n_on_faces, seed=int(rng.integers(2**31)))
    normals = mesh.face_normals[face_index]
    surface = slice(0, config.surface)
    near = slice(config.surface, config.surface + config.near)
    mid = slice(config.surface + config.near, n_on_faces)

    near_points = on_faces[near] + normals[near] * rng.normal(0.0, config.near_sigma, (config.near, 1))
    log_offset = rng.uniform(np.log(config.near_sigma), np.log(config.mid_max), (n_mid_offset, 1))
    side = rng.choice([-1.0, 1.0], size=(n_mid_offset, 1))
    mid_offset_points = on_faces[mid] + normals[mid] * side * np.exp(log_offset)
    lo, hi = mesh.bounds[0] - config.mid_max, mesh.bounds[1] + config.mid_max
    mid_box_points = rng.uniform(lo, hi, (config.mid - n_mid_offset, 3))
    # distance beyond the bounding sphere: far_radius * u², denser close to the object where the
    # network's extrapolation has to be pinned down, sparser far out where the prior rules
    far_r = radius + config.far_radius * rng.uniform(0.0, 1.0, (config.far, 1)) ** 2
    far_points = centre + _unit_vectors(rng, config.far) * far_r

    points = np.concatenate([on_faces[surface], near_points, mid_offset_points, mid_box_points, far_points])
    surface_normal = np.zeros_like(points)
    surface_normal[surface] = normals[surface]
    region = np.concatenate([np.full(config.surface, SURFACE), np.full(config.near, NEAR),
                             np.full(config.mid, MID), np.full(config.far, FAR)]).astype(np.uint8)
    return points, surface_normal, region
