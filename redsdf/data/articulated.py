"""Datasets of articulated objects: a robot (or the human) from URDF in many configurations.

Each configuration is sampled within the joint limits (or taken from a motion), checked for
self-collision, and its links posed; points are drawn around the posed links as for a mesh
(:mod:`redsdf.data.sampling`) and labelled with the exact signed distance to the union of
the links: the minimum over links of each link's exact signed distance, computed in the
link's own frame against a distance tree built once. A link whose bounding sphere is farther
than the best distance found so far is skipped, which is exact.

:func:`generate_robot_dataset` gives the labels of the per-configuration recipe (pose the union
mesh, :func:`~redsdf.data.sampling.sample_points` on it, :func:`union_signed_distance`) to
rounding, faster: the union's arrays are posed from per-link arrays built once (face areas do
not change under a rigid motion), and the per-link distance queries of a batch of
configurations are made in one libigl call per link (each call rebuilds the link's winding-number
tree, which dominates small queries). ``workers`` processes share the batches.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import signal
from dataclasses import dataclass, field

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

_FORKED: dict = {}
"""What forked workers read (inherited, not pickled): the collision checker, or the posed robot, poses and sampling."""


def _worker_signals() -> None:
    """A forked worker leaves interrupts to its parent and ends quietly when the pool ends it
    (it would otherwise inherit the CLI's handlers that turn signals into exceptions)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _pool(workers: int):
    """A pool of ``workers`` forked processes that inherit ``_FORKED``."""
    return multiprocessing.get_context("fork").Pool(workers, initializer=_worker_signals)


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
        self.lower, self.upper = self.vertices.min(axis=0), self.vertices.max(axis=0)
        # a closed, consistently oriented surface has winding number 0 outside its bounding box
        self.closed = bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)

    def signed_distance(self, local: np.ndarray, box_sign: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(distance (N,), unit gradient (N, 3))`` at link-frame points ``local`` (N, 3).

        Args:
            box_sign: on a :attr:`closed` mesh, take points outside the bounding box as outside
                without their winding number (the same sign: the winding number is 0 there).
        """
        sq, face, closest = self.tree.squared_distance(self.vertices, self.faces, local)
        if box_sign and self.closed:
            inside = np.zeros(len(local), dtype=bool)
            boxed = np.flatnonzero(((local >= self.lower) & (local <= self.upper)).all(axis=1))
            inside[boxed] = igl.fast_winding_number(self.vertices, self.faces, local[boxed]) > 0.5
        else:
            inside = igl.fast_winding_number(self.vertices, self.faces, local) > 0.5
        signed = np.where(inside, -1.0, 1.0) * np.sqrt(sq)
        return signed, signed_distance_gradient(local, closest, signed, self.face_normals[face])

    def box_bound(self, local: np.ndarray) -> np.ndarray:
        """(N,) lower bound of the signed distance at link-frame points ``local`` (N, 3) on a
        :attr:`closed` mesh: the signed distance to its bounding box (a closed surface inside the
        box is at least as far from an outside point, and an inside point's ray to the nearest box
        face crosses it)."""
        below, above = self.lower - local, local - self.upper
        outside = np.linalg.norm(np.maximum(np.maximum(below, above), 0.0), axis=1)
        return np.where(outside > 0, outside, np.maximum(below, above).max(axis=1))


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


def _union_signed_distance_batch(links: list[LinkDistance], poses: np.ndarray, points: np.ndarray,
                                 config: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`union_signed_distance` for the points of several configurations at once.

    Args:
        links: K link distances. poses: (B, K, 4, 4) link poses of B configurations.
        points: (N, 3) world points (m). config: (N,) configuration of each point, in [0, B).

    Each point is first labelled by its link with the lowest bound, then by every other link whose
    bound is below the best distance so far: exact, as in :func:`union_signed_distance`, and ties
    go to the link that comes first in :func:`union_signed_distance`'s order, so both give the
    same label and normal up to rounding. One libigl call per link and pass serves all B configurations.
    """
    centres = np.stack([link.center for link in links])  # (K, 3)
    radii = np.array([link.radius for link in links])
    world = np.einsum("bkij,kj->bki", poses[:, :, :3, :3], centres) + poses[:, :, :3, 3]  # (B, K, 3)
    bounds = np.empty((len(points), len(links)))
    rank = np.empty((len(points), len(links)), dtype=np.int64)
    for b in range(len(poses)):
        rows = np.flatnonzero(config == b)
        bounds[rows] = np.linalg.norm(points[rows, None] - world[b], axis=-1) - radii
        order = np.argsort(bounds[rows].min(axis=0))  # union_signed_distance's order of links
        rank[rows[:, None], order] = np.arange(len(links))
    for k, link in enumerate(links):  # the tighter box bound of closed links prunes more
        if link.closed:
            local = np.einsum("nj,nji->ni", points - poses[config, k, :3, 3], poses[config, k, :3, :3])
            np.maximum(bounds[:, k], link.box_bound(local), out=bounds[:, k])
    best = np.full(len(points), np.inf)
    best_rank = np.zeros(len(points), dtype=np.int64)
    normal = np.zeros((len(points), 3))
    first = np.argmin(bounds, axis=1)
    for second_pass in (False, True):
        for k in range(len(links)):
            todo = np.flatnonzero((bounds[:, k] < best) & (first != k) if second_pass else first == k)
            if len(todo) == 0:
                continue
            # grouped by configuration: the same matrix products as union_signed_distance
            todo = todo[np.argsort(config[todo], kind="stable")]
            groups = np.split(np.arange(len(todo)), np.flatnonzero(np.diff(config[todo])) + 1)
            rot = poses[config[todo[[g[0] for g in groups]]], k, :3, :3]
            trans = poses[config[todo[[g[0] for g in groups]]], k, :3, 3]
            local = np.concatenate([(points[todo[g]] - t) @ r for g, r, t in zip(groups, rot, trans)])
            d, grad = links[k].signed_distance(local, box_sign=True)
            better = (d < best[todo]) | ((d == best[todo]) & (rank[todo, k] < best_rank[todo]))
            best[todo[better]] = d[better]
            best_rank[todo[better]] = rank[todo[better], k]
            for g, r in zip(groups, rot):
                win = g[better[g]]
                normal[todo[win]] = grad[win] @ r.T
    return best, normal


class _FaceNormals:
    """``trimesh.Trimesh.face_normals`` of a triangle soup, computed only for the faces indexed."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self._vertices, self._faces = vertices, faces

    def __getitem__(self, index) -> np.ndarray:
        unit, valid = trimesh.triangles.normals(self._vertices[self._faces[index]])
        padded = np.zeros((len(valid), 3))
        padded[valid] = unit
        return padded


class _UnionArrays:
    """The union of a robot's link meshes at one configuration as the arrays
    :func:`~redsdf.data.sampling.sample_points` reads from a ``trimesh.Trimesh`` (``vertices``,
    ``faces``, ``face_normals``, ``area_faces``, ``bounds``), posed without building a mesh; the face
    normals are computed as trimesh does, for the faces sampled only."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, area_faces: np.ndarray):
        self.vertices, self.faces, self.area_faces = vertices, faces, area_faces
        self.face_normals = _FaceNormals(vertices, faces)
        self.bounds = np.stack([vertices.min(axis=0), vertices.max(axis=0)])


@dataclass
class PosedRobot:
    """A robot's link distances and the poses of one configuration."""

    links: list[LinkDistance]
    names: list[str]
    # per link, in the order of names: homogeneous local vertices (V_k, 4); the union's faces and areas
    _vertices: list[np.ndarray] = field(default_factory=list, repr=False)
    _faces: np.ndarray | None = field(default=None, repr=False)
    _areas: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def of(cls, robot) -> "PosedRobot":
        meshes = robot.collision_meshes
        if not meshes:
            raise RedsdfError(f"robot '{robot.name}' has no collision or visual geometry to learn a field of")
        parts = list(meshes.values())
        starts = np.cumsum([0] + [len(m.vertices) for m in parts[:-1]])
        return cls([LinkDistance(m) for m in parts], list(meshes),
                   [np.column_stack((m.vertices, np.ones(len(m.vertices)))) for m in parts],
                   np.concatenate([np.asarray(m.faces, dtype=np.int64) + s for m, s in zip(parts, starts)]),
                   np.concatenate([m.area_faces for m in parts]))

    def poses(self, robot, q: torch.Tensor) -> np.ndarray:
        """(K, 4, 4) world poses of the links at one configuration ``q`` (Q,); (..., K, 4, 4) for (..., Q)."""
        all_poses = robot.fk(torch.as_tensor(q, dtype=torch.float64)).numpy()
        return all_poses[..., [robot.link_names.index(n) for n in self.names], :, :]

    def _union_arrays(self, poses: np.ndarray) -> _UnionArrays:
        """The posed union (see :class:`_UnionArrays`) for link poses (K, 4, 4): the arithmetic of
        ``trimesh.Trimesh.apply_transform``, so the vertices are those of :meth:`union_mesh`."""
        identity = np.abs(poses - np.eye(4)).max(axis=(1, 2)) < 1e-8
        vertices = np.concatenate([v[:, :3] if same else np.dot(p, v.T).T[:, :3]
                                   for v, p, same in zip(self._vertices, poses, identity)])
        return _UnionArrays(vertices, self._faces, self._areas)

    def union_mesh(self, robot, poses: np.ndarray) -> trimesh.Trimesh:
        meshes = robot.collision_meshes
        return trimesh.util.concatenate([meshes[n].copy().apply_transform(p) for n, p in zip(self.names, poses)])


def _collides(poses: np.ndarray) -> list[bool]:
    """Self-collision of each of the link poses (n, L, 4, 4), by the checker a forked worker inherits."""
    checker = _FORKED["checker"]
    return [bool(checker.colliding_pairs(p)) for p in poses]


def sample_free_configurations(robot, n: int, seed: int, max_tries_factor: int = 50,
                               progress: bool = False, workers: int = 1) -> torch.Tensor:
    """(n, Q) configurations uniform within the joint limits (coupled joints following their
    leaders, see :meth:`~redsdf.kinematics.Robot.sample_configurations`) and free of self-collision.

    Candidates are drawn in blocks and posed by one FK call per block; ``workers`` forked processes
    check a block's candidates (the result does not depend on ``workers``).
    """
    if workers < 1:
        raise RedsdfError(f"workers must be at least 1, got {workers}")
    gen = torch.Generator().manual_seed(seed)
    checker = robot.collision_checker
    kept, tried = [], 0
    _FORKED.update(checker=checker)
    pool = _pool(workers) if workers > 1 else None
    try:
        with tqdm(total=n, desc="collision-free configurations", disable=not progress, leave=False) as bar:
            while len(kept) < n:
                if tried >= max_tries_factor * n:
                    raise RedsdfError(f"only {len(kept)} of {tried} random configurations of '{robot.name}' are free "
                                      "of self-collision: fix joints with Robot.from_urdf(fixed_joints=...) or "
                                      "allow link pairs")
                block = robot.sample_configurations(max(16, n - len(kept)), generator=gen, dtype=torch.float64)
                poses = robot.fk(block).numpy()
                if pool is None:
                    collides = _collides(poses)
                else:
                    collides = [c for part in pool.map(_collides, np.array_split(poses, 4 * workers)) for c in part]
                for q, hit in zip(block, collides):
                    tried += 1
                    if not hit:
                        kept.append(q)
                        bar.update(1)
                        if len(kept) == n:
                            break
    finally:
        if pool is not None:
            pool.terminate()
        _FORKED.clear()
    return torch.stack(kept)


def human_configurations(robot, n: int, seed: int) -> torch.Tensor:
    """(n, Q) configurations of the human model ``robot`` (float64, rad): half generated
    motions (walk, reach, handover, bend), half random collision-free poses."""
    kinds = ("walk", "reach", "handover", "bend")
    per_kind = n // (2 * len(kinds))
    motions = [human_motion(k, per_kind, seed=seed + i, robot=robot).to(torch.float64) for i, k in enumerate(kinds)]
    random = sample_free_configurations(robot, n - per_kind * len(kinds), seed=seed)
    return torch.cat([*motions, random])


_BATCH = 32
"""Configurations labelled per libigl call (per link): enough to amortise the winding-number
tree a call builds, few enough to keep a batch's arrays small."""



def _label_batch(start: int, posed: PosedRobot | None = None, poses: np.ndarray | None = None,
                 sampling: SamplingConfig | None = None) -> dict[str, np.ndarray]:
    """Points and labels of configurations ``start .. start + _BATCH`` (fewer at the end) of ``poses``
    (C, K, 4, 4); the arguments default to the ones a forked worker inherits in ``_FORKED``."""
    posed = posed or _FORKED["posed"]
    poses = (_FORKED["poses"] if poses is None else poses)[start:start + _BATCH]
    sampling = sampling or _FORKED["sampling"]
    drawn, bounds = [], []
    for b, pose in enumerate(poses):
        union = posed._union_arrays(pose)
        drawn.append(sample_points(union, SamplingConfig(**{**sampling.as_dict(), "seed": sampling.seed + start + b})))
        bounds.append(union.bounds)
    points, surface_normal, region = (np.concatenate(parts) for parts in zip(*drawn))
    config = np.repeat(np.arange(len(poses)), [len(d[0]) for d in drawn])
    distance, normal = _union_signed_distance_batch(posed.links, poses, points, config)
    _keep_surface_normals(normal, surface_normal, distance, region)
    return {"points": points, "distance": distance, "normal": normal, "region": region,
            "config_index": (config + start).astype(np.int32), "bounds": np.stack(bounds)}


def _keep_surface_normals(normal: np.ndarray, surface_normal: np.ndarray, distance: np.ndarray,
                          region: np.ndarray) -> None:
    """Give surface points on the union's surface (|distance| < 1 um) their face normal, in place;
    surface points inside another link keep their label's gradient."""
    on_surface = (region == SURFACE) & (np.abs(distance) < 1e-6)
    normal[on_surface] = surface_normal[on_surface]


def reference_labels(robot, configs: torch.Tensor, sampling: SamplingConfig = ROBOT_SAMPLING
                     ) -> dict[str, np.ndarray]:
    """The per-configuration recipe whose labels :func:`generate_robot_dataset` reproduces: pose the
    union mesh (:meth:`PosedRobot.union_mesh`), draw with :func:`~redsdf.data.sampling.sample_points`
    and label with :func:`union_signed_distance`, one configuration ``c`` of ``configs`` (C, Q) at a
    time with seed ``sampling.seed + c``. Slow; the reference of the tests and benchmarks.

    Returns:
        ``points (N, 3)``, ``distance (N,)``, ``normal (N, 3)``, ``region (N,)`` and ``config_index (N,)``.
    """
    posed = PosedRobot.of(robot)
    rows = {k: [] for k in ("points", "distance", "normal", "region", "config_index")}
    for c, q in enumerate(configs):
        poses = posed.poses(robot, q)
        points, surface_normal, region = sample_points(
            posed.union_mesh(robot, poses), SamplingConfig(**{**sampling.as_dict(), "seed": sampling.seed + c}))
        distance, normal = union_signed_distance(posed.links, poses, points)
        _keep_surface_normals(normal, surface_normal, distance, region)
        for key, value in zip(rows, (points, distance, normal, region, np.full(len(points), c, dtype=np.int32))):
            rows[key].append(value)
    return {k: np.concatenate(v) for k, v in rows.items()}


def generate_robot_dataset(robot, configs: torch.Tensor, sampling: SamplingConfig = ROBOT_SAMPLING,
                           source: str = "", progress: bool = True, workers: int = 1) -> PointDataset:
    """Points around ``robot`` posed at each of ``configs`` (C, Q), labelled exactly.

    The counts of ``sampling`` are per configuration; configuration ``c`` draws with seed
    ``sampling.seed + c``, so the dataset does not depend on ``workers``. The dataset's centre is
    the centre of the bounds of all posed links and its radius encloses them all; its box (the
    far prior of a field trained on it) is those bounds, a lower bound of the distance for any of
    the sampled configurations.

    Args:
        workers: processes labelling batches of configurations (forked, so Linux/macOS); one
            process per free core is the most that helps.
    """
    if workers < 1:
        raise RedsdfError(f"workers must be at least 1, got {workers}")
    posed = PosedRobot.of(robot)
    poses = posed.poses(robot, configs)
    starts = range(0, len(configs), _BATCH)
    with tqdm(total=len(configs), desc="labelling configurations", disable=not progress, unit="config") as bar:
        if workers == 1 or len(starts) == 1:
            batches = []
            for start in starts:
                batches.append(_label_batch(start, posed, poses, sampling))
                bar.update(len(batches[-1]["bounds"]))
        else:
            _FORKED.update(posed=posed, poses=poses, sampling=sampling)
            try:
                with _pool(min(workers, len(starts))) as pool:
                    batches = []
                    for batch in pool.imap(_label_batch, starts):
                        batches.append(batch)
                        bar.update(len(batch["bounds"]))
            finally:
                _FORKED.clear()
    data = {k: np.concatenate([batch[k] for batch in batches]) for k in batches[0]}
    lower, upper = data["bounds"][:, 0].min(axis=0), data["bounds"][:, 1].max(axis=0)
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
