"""Safety audit against the exact geometry, not the learned fields.

Every task checks every step with :class:`MeshAudit` (arm tasks: the robot's posed link
meshes against the table / shelf mesh and the posed human's link meshes, with python-fcl
BVH mesh-mesh distances) or in closed form: :func:`disc_room_distance` (navigation) and
:func:`box_clearances` (air hockey: the mallet and the arm's joints inside the table). The
result, :class:`AuditResult`, goes into the step's info. The vectorized tasks
(:mod:`redsdf.envs.vector`) check all their environments at once with :meth:`MeshAudit.check_batch`
(a batched sphere-to-box screen, fcl only where the screen cannot rule out the margin) and
:func:`disc_room_distances`.

The minimum distance is exact: link pairs are visited in the order of a cheap lower bound
(bounding spheres of moving links, axis-aligned boxes whose union holds a static mesh) and the search
stops once the bound exceeds the best exact distance found. For a link and a static mesh the
bound is also the pair's last exact distance less how far the link can have moved since then
(:meth:`LinkSet.motion_bounds`, :data:`MOTION_SLACK` aside): from one step to the next that bound
is tight, so fcl runs only on the pairs that may be the closest, and not at all for a link that
has not moved (its last distance is reused). fcl reports 0 for intersecting triangle meshes (it
does not measure penetration depth), so a contact has ``exact_distance`` 0 and ``contact`` True.
A link wholly inside an obstacle without crossing its surface is not seen; with the tasks' speeds
and step lengths a link cannot get there without crossing first.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import fcl
import numpy as np
import trimesh

from redsdf.errors import RedsdfError

#: what (m) the motion bound gives away for the rounding of its rotation term (√ of a difference near 0)
MOTION_SLACK = 1e-7


@dataclass
class AuditResult:
    """One step's exact check: ``exact_distance`` (m, min over pairs, 0 at contact), ``contact``,
    ``margin_violation`` (exact distance below the declared margin) and the closest pair."""

    exact_distance: float
    contact: bool
    margin_violation: bool
    closest: tuple[str, str]

    def as_info(self) -> dict:
        """The info keys of a task step."""
        return {"exact_distance": self.exact_distance, "contact": self.contact,
                "margin_violation": self.margin_violation, "closest_pair": self.closest}


def _bvh(mesh: trimesh.Trimesh) -> fcl.CollisionObject:
    model = fcl.BVHModel()
    model.beginModel(len(mesh.vertices), len(mesh.faces))
    model.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    model.endModel()
    return fcl.CollisionObject(model)


def enclosing_sphere(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """A sphere ``(centre (3,), radius)`` (m) containing ``mesh``: about its bounds' centre (not the
    minimal one, which takes seconds on the human's 10k-vertex links)."""
    centre = mesh.bounds.mean(axis=0)
    return centre, float(np.linalg.norm(np.asarray(mesh.vertices) - centre, axis=1).max())


@dataclass
class BatchAudit:
    """The check of ``N`` environments at once (arrays of shape ``(N,)``), see :meth:`MeshAudit.check_batch`.

    ``exact_distance`` is exact where ``bound`` is False; where ``bound`` is True the screen showed
    every link ``margin`` or more from every obstacle and ``exact_distance`` is that lower bound
    (m), so ``contact`` and ``margin_violation`` (both False there) are exact everywhere.
    ``closest`` holds ``(robot part, obstacle part)`` tuples (object array).
    """

    exact_distance: np.ndarray
    contact: np.ndarray
    margin_violation: np.ndarray
    closest: np.ndarray
    bound: np.ndarray

    def as_info(self) -> dict:
        """The info keys of a vector task step (each an ``(N,)`` array), ``exact_distance_is_bound`` added."""
        return {"exact_distance": self.exact_distance, "contact": self.contact,
                "margin_violation": self.margin_violation, "closest_pair": self.closest,
                "exact_distance_is_bound": self.bound}


def sphere_box_gaps(centres: np.ndarray, radii: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Lower bounds (m) of the distance from spheres to a union of axis-aligned boxes.

    ``centres`` ``(..., K, 3)`` and ``radii`` ``(K,)`` of spheres, boxes ``lower``/``upper`` ``(P, 3)``:
    ``(..., K)``, each sphere's distance from its centre to the nearest box minus its radius. A body
    inside its sphere is at least that far from every box (negative: the sphere reaches a box)."""
    c = centres[..., None, :]
    outside = np.maximum(np.maximum(lower - c, c - upper), 0.0)
    return np.linalg.norm(outside, axis=-1).min(axis=-1) - radii


class LinkSet:
    """Meshes of the links of an articulated body (link frames), placed from FK poses.

    Args:
        meshes: ``{link name: mesh in the link frame}`` (m), e.g. ``robot.collision_meshes``.
        link_names: the order of the poses given to :meth:`place` (``robot.link_names``).
        prefix: prepended to link names in :attr:`AuditResult.closest`.
        carriers: ``{mesh name: link name}`` for meshes that are not links, e.g. a held tool in
            its carrying link's frame; the other meshes are named after their links.
    """

    def __init__(self, meshes: dict[str, trimesh.Trimesh], link_names: list[str], prefix: str = "",
                 carriers: dict[str, str] | None = None):
        carriers = carriers or {}
        self.names = [prefix + n for n in meshes]
        self.rows = np.array([link_names.index(carriers.get(n, n)) for n in meshes])
        self.objects = [_bvh(m) for m in meshes.values()]
        spheres = [enclosing_sphere(m) for m in meshes.values()]
        self.local_centres = np.array([c for c, _ in spheres])
        self.radii = np.array([r for _, r in spheres])
        self.centres = self.local_centres.copy()
        self.rotations = np.broadcast_to(np.eye(3), (len(self.names), 3, 3)).copy()

    def place(self, poses: np.ndarray, world_from_body: np.ndarray | None = None) -> None:
        """Pose the links: ``poses`` (L, 4, 4) link-to-body transforms, then ``world_from_body`` (4, 4)."""
        poses = poses[self.rows]
        if world_from_body is not None:
            poses = world_from_body @ poses
        for obj, pose in zip(self.objects, poses):
            obj.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
        self.centres = self.sphere_centres(poses)
        self.rotations = poses[:, :3, :3].copy()

    def motion_bounds(self, centres: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """How far (m, (..., K)) any point of each link can be from where it was when its enclosing sphere
        had ``centres`` (..., K, 3) and the link ``rotations`` (..., K, 3, 3), at the current placement:
        |Δc| + ‖R - R₀‖₂ r, with ‖R - R₀‖₂ = √(3 - tr(R R₀ᵀ)) = 2 sin(θ/2) for the turn θ between them."""
        turn = np.sqrt(np.maximum(3.0 - np.einsum("...kij,...kij->...k", self.rotations, rotations), 0.0))
        return np.linalg.norm(self.centres - centres, axis=-1) + turn * self.radii

    def sphere_centres(self, poses: np.ndarray) -> np.ndarray:
        """World centres ``(..., K, 3)`` of the links' enclosing spheres for their world poses ``(..., K, 4, 4)``."""
        return np.einsum("...kij,kj->...ki", poses[..., :3, :3], self.local_centres) + poses[..., :3, 3]


class StaticMesh:
    """An obstacle mesh fixed in the world (m), with axis-aligned boxes whose union holds it, for the lower bound.

    Args:
        mesh: the obstacle (world frame).
        name: its name in :attr:`AuditResult.closest`.
        boxes: ``(extents, centre)`` pairs (m) of boxes whose union contains the mesh (e.g. the parts
            of :func:`~redsdf.data.meshes.table_parts`): a tighter bound than the mesh's one box;
            ``None``: the mesh's axis-aligned bounds.
    """

    def __init__(self, mesh: trimesh.Trimesh, name: str, boxes=None):
        self.name = name
        self.object = _bvh(mesh)
        if boxes is None:
            self.lower, self.upper = np.asarray(mesh.bounds[:1], dtype=float), np.asarray(mesh.bounds[1:], dtype=float)
        else:
            half = np.array([e for e, _ in boxes], dtype=float) / 2
            centre = np.array([c for _, c in boxes], dtype=float)
            self.lower, self.upper = centre - half, centre + half


def _exact(a: fcl.CollisionObject, b: fcl.CollisionObject) -> float:
    return float(fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()))


class MeshAudit:
    """Exact minimum distance between a robot's links and static meshes / other link sets.

    Args:
        robot_links: the robot's :class:`LinkSet`.
        static: obstacle meshes fixed in the world.
        bodies: other moving link sets (e.g. the human), placed by the caller each step.
        margin: the declared safety margin (m) for :attr:`AuditResult.margin_violation`.
    """

    def __init__(self, robot_links: LinkSet, static: list[StaticMesh], bodies: list[LinkSet] = (), margin: float = 0.0):
        self.robot = robot_links
        self.static = list(static)
        self.bodies = list(bodies)
        self.margin = float(margin)
        links, obstacles = len(robot_links.names), len(self.static)
        # per (robot link, static mesh): its last exact distance (NaN: none yet) and the link's placement then
        self._known = np.full((obstacles, links), np.nan)
        self._known_centres = np.zeros((obstacles, links, 3))
        self._known_rotations = np.zeros((obstacles, links, 3, 3))

    def _candidates(self) -> list[tuple[float, int, object, str, int | None, float | None]]:
        """(lower bound, robot link, other fcl object, other name, static mesh index or ``None`` for a body,
        the pair's known exact distance where the link has not moved since, else ``None``) for every pair."""
        rows = []
        c, r = self.robot.centres, self.robot.radii
        moved = self.robot.motion_bounds(self._known_centres, self._known_rotations)  # (S, K)
        still = (np.isfinite(self._known) & (self._known_centres == c).all(axis=-1)
                 & (self._known_rotations == self.robot.rotations).all(axis=(-2, -1)))  # (S, K): placed as then
        for j, obstacle in enumerate(self.static):
            since = self._known[j] - moved[j] - MOTION_SLACK  # NaN where none is known: fmax takes the screen
            gap = np.fmax(sphere_box_gaps(c, r, obstacle.lower, obstacle.upper), since)
            rows += [(g, k, obstacle.object, obstacle.name, j, self._known[j, k] if still[j, k] else None)
                     for k, g in enumerate(gap)]
        for body in self.bodies:
            gap = np.linalg.norm(c[:, None] - body.centres[None], axis=-1) - r[:, None] - body.radii[None]
            rows += [(gap[k, j], k, body.objects[j], body.names[j], None, None)
                     for k in range(len(c)) for j in range(len(body.names))]
        rows.sort(key=lambda row: row[0])
        return rows

    def check(self) -> AuditResult:
        """The exact check of the current placement (call :meth:`LinkSet.place` first)."""
        best, pair = np.inf, ("", "")
        for bound, k, other, name, obstacle, known in self._candidates():
            if bound >= best:
                break
            d = known if known is not None else _exact(self.robot.objects[k], other)
            if obstacle is not None and known is None:
                self._known[obstacle, k] = d
                self._known_centres[obstacle, k] = self.robot.centres[k]
                self._known_rotations[obstacle, k] = self.robot.rotations[k]
            if d < best:
                best, pair = d, (self.robot.names[k], name)
            if best <= 0.0:
                break
        contact = best <= 0.0
        return AuditResult(max(best, 0.0), bool(contact), bool(best < self.margin), pair)

    def check_batch(self, poses: np.ndarray, body_poses: Sequence[np.ndarray] = (), exact: bool = False) -> BatchAudit:
        """Check ``N`` placements of the robot (and of the moving bodies) at once.

        ``poses`` ``(N, L, 4, 4)``: world link poses in the order of the robot's ``link_names``
        (``robot.fk`` of ``(N, S)``); ``body_poses``: for each of :attr:`bodies`, its world link
        poses ``(N, L_b, 4, 4)`` in its ``link_names`` order. One batched screen bounds every
        environment's distance from below (:func:`sphere_box_gaps` for the static meshes, sphere to
        sphere for the bodies); fcl runs (:meth:`check`) only where that bound is below the
        margin, or everywhere with ``exact``. Elsewhere the bound is reported and flagged
        (:class:`BatchAudit`). Leaves the links placed as the last environment fcl checked.

        Raises:
            RedsdfError: ``body_poses`` does not give one array per moving body.
        """
        if len(body_poses) != len(self.bodies):
            raise RedsdfError(f"check_batch needs the poses of all {len(self.bodies)} moving bodies, got "
                              f"{len(body_poses)}: pass one (N, L, 4, 4) array per body")
        poses = np.asarray(poses, dtype=float)
        n = len(poses)
        c, r = self.robot.sphere_centres(poses[:, self.robot.rows]), self.robot.radii
        gaps = [sphere_box_gaps(c, r, o.lower, o.upper) for o in self.static]
        names = [(k, o.name) for o in self.static for k in range(len(r))]
        for body, placed in zip(self.bodies, body_poses):
            other = body.sphere_centres(np.asarray(placed, dtype=float)[:, body.rows])
            gap = np.linalg.norm(c[:, :, None] - other[:, None], axis=-1) - r[:, None] - body.radii
            gaps += [gap.reshape(n, -1)]
            names += [(k, body.names[j]) for k in range(len(r)) for j in range(len(body.names))]
        flat = np.concatenate([g.reshape(n, -1) for g in gaps], axis=1)
        nearest = flat.argmin(axis=1)
        distance = flat[np.arange(n), nearest]
        closest = np.empty(n, dtype=object)
        closest[:] = [(self.robot.names[names[m][0]], names[m][1]) for m in nearest]
        contact, violation = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        bound = np.full(n, not exact)
        for i in (np.arange(n) if exact else np.flatnonzero(distance < self.margin)):
            self.robot.place(poses[i])
            for body, placed in zip(self.bodies, body_poses):
                body.place(placed[i])
            result = self.check()
            distance[i], contact[i], violation[i] = result.exact_distance, result.contact, result.margin_violation
            closest[i], bound[i] = result.closest, False
        return BatchAudit(distance, contact, violation, closest, bound)


def disc_room_distances(positions: np.ndarray, radius: float, room: tuple[float, float],
                        obstacles: np.ndarray, obstacle_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact clearances (m) of disc robots at ``positions`` ``(N, 2)`` with ``radius`` in the room
    ``[0, room[0]] x [0, room[1]]`` with disc obstacles at ``obstacles`` ``(N, 2)`` (one per robot):
    ``(N,)``, negative where they overlap, and what is closest (``"wall"`` or ``"obstacle"``, ``(N,)``)."""
    positions = np.asarray(positions, dtype=float)
    radii = np.full(len(positions), float(radius))
    walls = box_clearances(positions, radii, np.zeros(2), np.asarray(room, dtype=float)).min(axis=1)
    disc = np.linalg.norm(positions - obstacles, axis=1) - radius - obstacle_radius
    return np.where(walls <= disc, walls, disc), np.where(walls <= disc, "wall", "obstacle")


def disc_room_distance(position: np.ndarray, radius: float, room: tuple[float, float],
                       obstacle: np.ndarray, obstacle_radius: float) -> tuple[float, str]:
    """:func:`disc_room_distances` of one robot at ``position`` (2,) and one obstacle at ``obstacle`` (2,)."""
    d, what = disc_room_distances(np.asarray(position)[None], radius, room, np.asarray(obstacle)[None],
                                  obstacle_radius)
    return float(d[0]), str(what[0])


def box_clearances(points: np.ndarray, radii: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Exact clearances (m) of discs at ``points`` (P, 2) with ``radii`` (P,) from the four sides of
    the box ``lower <= x <= upper`` ((2,) each; ``±inf`` for an open side) that they must stay in:
    ``(P, 4)`` in the order x low, x high, y low, y high; negative where a disc crosses a side."""
    return np.concatenate([points - lower, upper - points], axis=-1)[:, [0, 2, 1, 3]] - radii[:, None]
