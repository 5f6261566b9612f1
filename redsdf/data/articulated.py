"""Datasets of articulated objects: a robot (or the human) from URDF in many configurations.

Each configuration is sampled within the joint limits (or taken from a motion), checked for
self-collision, and its links posed; points are drawn around the posed links as for a mesh
(:mod:`redsdf.data.sampling`) and labelled with the exact signed distance to the union of
the links: the minimum over links of each link's exact signed distance, computed in the
link's own frame against a distance tree built once. A link whose bounding sphere is farther
than the best distance found so far is skipped, which is exact.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import igl
import numpy as np
import torch
import trimesh
from tqdm.auto import tqdm

from redsdf.data.dataset import PointDataset
from redsdf.data.labels import signed_distance_gradient
from redsdf.data.sampling import ROBOT_SAMPLING, SURFACE, SamplingConfig, sample_points
from redsdf.errors import RedsdfError
from redsdf.kinematics import human_motion


class LinkDistance:
    """Exact signed distance to one link's collision mesh, in the link's frame (m)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self.tree = igl.AABB()
        self.tree.init(self.vertices, self.faces)
        self.center = mesh.bounds.mean(axis=0)
        self.radius = float(np.linalg.norm(self.vertices - self.center, axis=1).max())

    def signed_distance(self, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(distance (N,), unit gradient (N, 3))`` at link-frame points ``local`` (N, 3)."""
        sq, face, closest = self.tree.squared_distance(self.vertices, self.faces, local)
        inside = igl.fast_winding_number(self.vertices, self.faces, local) > 0.5
        signed = np.where(inside, -1.0, 1.0) * np.sqrt(sq)
        return signed, signed_distance_gradient(local, closest, signed, self.face_normals[face])


def union_signed_distance(links: list[LinkDistance], poses: np.ndarray, points: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) and its unit gradient (N, 3) to the union of posed links.

    Args:
        links: one :class:`LinkDistance` per link, in the order of ``poses``.
        poses: (K, 4, 4) world poses of the links. points: (N, 3) world points (m).
    """
    best = np.full(len(points), np.inf)
    normal = np.zeros((len(points), 3))
    centers = np.einsum("kij,kj->ki", poses[:, :3, :3], np.stack([link.center for link in links])) + poses[:, :3, 3]
    radii = np.array([link.radius for link in links])[:, None]
    bounds = np.linalg.norm(points[None] - centers[:, None], axis=-1) - radii
    for k in np.argsort(bounds.min(axis=1)):
        todo = np.flatnonzero(bounds[k] < best)  # a link farther than the best so far cannot win
        if len(todo) == 0:
            continue
        rot, trans = poses[k, :3, :3], poses[k, :3, 3]
        d, grad = links[k].signed_distance((points[todo] - trans) @ rot)
        better = d < best[todo]
        best[todo[better]] = d[better]
        normal[todo[better]] = grad[better] @ rot.T
    return best, normal


@dataclass
class PosedRobot:
    """A robot's link distances and the poses of one configuration."""

    links: list[LinkDistance]
    names: list[str]

    @classmethod
    def of(cls, robot) -> "PosedRobot":
        meshes = robot.collision_meshes
        if not meshes:
            raise RedsdfError(f"robot '{robot.name}' has no collision or visual geometry to learn a field of")
        return cls([LinkDistance(m) for m in meshes.values()], list(meshes))

    def poses(self, robot, q: torch.Tensor) -> np.ndarray:
        all_poses = robot.fk(torch.as_tensor(q, dtype=torch.float64)).numpy()
        return all_poses[[robot.link_names.index(n) for n in self.names]]

    def union_mesh(self, robot, poses: np.ndarray) -> trimesh.Trimesh:
        meshes = robot.collision_meshes
        return trimesh.util.concatenate([meshes[n].copy().apply_transform(p) for n, p in zip(self.names, poses)])


def sample_free_configurations(robot, n: int, seed: int, max_tries_factor: int = 50,
                               progress: bool = False) -> torch.Tensor:
    """(n, Q) configurations uniform within the joint limits and free of self-collision."""
    gen = torch.Generator().manual_seed(seed)
    kept, tried = [], 0
    with tqdm(total=n, desc="collision-free configurations", disable=not progress, leave=False) as bar:
        while len(kept) < n:
            if tried >= max_tries_factor * n:
                raise RedsdfError(f"only {len(kept)} of {tried} random configurations of '{robot.name}' are free of "
                                  "self-collision: fix joints with Robot.from_urdf(fixed_joints=...) or "
                                  "allow link pairs")
            for q in robot.sample_configurations(max(16, n - len(kept)), generator=gen, dtype=torch.float64):
                tried += 1
                if not robot.self_collision(q):
                    kept.append(q)
                    bar.update(1)
                    if len(kept) == n:
                        break
    return torch.stack(kept)


def human_configurations(robot, n: int, seed: int) -> torch.Tensor:
    """(n, Q) configurations of the human model ``robot`` (float64, rad): half generated
    motions (walk, reach, handover, bend), half random collision-free poses."""
    kinds = ("walk", "reach", "handover", "bend")
    per_kind = n // (2 * len(kinds))
    motions = [human_motion(k, per_kind, seed=seed + i, robot=robot).to(torch.float64) for i, k in enumerate(kinds)]
    random = sample_free_configurations(robot, n - per_kind * len(kinds), seed=seed)
    return torch.cat([*motions, random])


def generate_robot_dataset(robot, configs: torch.Tensor, sampling: SamplingConfig = ROBOT_SAMPLING,
                           source: str = "", progress: bool = True) -> PointDataset:
    """Points around ``robot`` posed at each of ``configs`` (C, Q), labelled exactly.

    The counts of ``sampling`` are per configuration. The dataset's centre is the centre of
    the bounds of all posed links and its radius encloses them all; its box (the far prior
    of a field trained on it) is those bounds, a lower bound of the distance for any of the
    sampled configurations.
    """
    posed = PosedRobot.of(robot)
    rows = {k: [] for k in ("points", "distance", "normal", "region", "config_index")}
    lows, highs = [], []
    for c, q in enumerate(tqdm(configs, desc="labelling configurations", disable=not progress, unit="config")):
        poses = posed.poses(robot, q)
        union = posed.union_mesh(robot, poses)
        seeded = SamplingConfig(**{**sampling.as_dict(), "seed": sampling.seed + c})
        points, surface_normal, region = sample_points(union, seeded)
        distance, normal = union_signed_distance(posed.links, poses, points)
        # surface points inside another link keep their label
        on_surface = (region == SURFACE) & (np.abs(distance) < 1e-6)
        normal[on_surface] = surface_normal[on_surface]
        for key, value in (("points", points), ("distance", distance), ("normal", normal), ("region", region),
                           ("config_index", np.full(len(points), c, dtype=np.int32))):
            rows[key].append(value)
        lows.append(union.bounds[0])
        highs.append(union.bounds[1])
    data = {k: np.concatenate(v) for k, v in rows.items()}
    lower, upper = np.min(lows, axis=0), np.max(highs, axis=0)
    centre = (lower + upper) / 2
    radius = float(np.linalg.norm(np.stack([lower, upper]) - centre, axis=1).max())
    return PointDataset(
        points=data["points"], distance=data["distance"], normal=data["normal"],
        weight=np.ones(len(data["points"])), region=data["region"].astype(np.uint8),
        config_index=data["config_index"], configs=configs.numpy().astype(np.float32),
        attrs={"units": "m", "centre": centre.tolist(), "bounding_radius": radius,
               "box_center": centre.tolist(), "box_half_extents": ((upper - lower) / 2 + 1e-6).tolist(),
               "box_rotation": np.eye(3).tolist(), "source": source or robot.name,
               "source_hash": hashlib.sha256(robot.urdf_path.read_bytes()).hexdigest(),
               "generator": {**sampling.as_dict(), "configs": len(configs), "joint_names": list(robot.joint_names)}},
    )
