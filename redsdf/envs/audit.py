"""Safety audit against the exact geometry, not the learned fields.

Every task checks every step with :class:`MeshAudit` (arm tasks: the robot's posed link
meshes against the table / shelf mesh and the posed human's link meshes, with python-fcl
BVH mesh-mesh distances) or in closed form: :func:`disc_room_distance` (navigation) and
:func:`box_clearances` (air hockey: the mallet and the arm's joints inside the table). The
result, :class:`AuditResult`, goes into the step's info.

The minimum distance is exact: link pairs are visited in the order of a cheap lower bound
(bounding spheres of moving links, the axis-aligned box of a static mesh) and the search
stops once the bound exceeds the best exact distance found. fcl reports 0 for intersecting
triangle meshes (it does not measure penetration depth), so a contact has ``exact_distance``
0 and ``contact`` True. A link wholly inside an obstacle without crossing its surface is not
seen; with the tasks' speeds and step lengths a link cannot get there without crossing first.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
import trimesh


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

    def place(self, poses: np.ndarray, world_from_body: np.ndarray | None = None) -> None:
        """Pose the links: ``poses`` (L, 4, 4) link-to-body transforms, then ``world_from_body`` (4, 4)."""
        poses = poses[self.rows]
        if world_from_body is not None:
            poses = world_from_body @ poses
        for obj, pose in zip(self.objects, poses):
            obj.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
        self.centres = np.einsum("kij,kj->ki", poses[:, :3, :3], self.local_centres) + poses[:, :3, 3]


class StaticMesh:
    """An obstacle mesh fixed in the world (m), with its axis-aligned bounds for the lower bound."""

    def __init__(self, mesh: trimesh.Trimesh, name: str):
        self.name = name
        self.object = _bvh(mesh)
        self.lower, self.upper = np.asarray(mesh.bounds[0], dtype=float), np.asarray(mesh.bounds[1], dtype=float)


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

    def _candidates(self) -> list[tuple[float, int, object, str]]:
        """(lower bound, robot link, other fcl object, other name) for every pair."""
        rows = []
        c, r = self.robot.centres, self.robot.radii
        for obstacle in self.static:
            gap = np.linalg.norm(np.maximum(np.maximum(obstacle.lower - c, c - obstacle.upper), 0.0), axis=1) - r
            rows += [(g, k, obstacle.object, obstacle.name) for k, g in enumerate(gap)]
        for body in self.bodies:
            gap = np.linalg.norm(c[:, None] - body.centres[None], axis=-1) - r[:, None] - body.radii[None]
            rows += [(gap[k, j], k, body.objects[j], body.names[j])
                     for k in range(len(c)) for j in range(len(body.names))]
        rows.sort(key=lambda row: row[0])
        return rows

    def check(self) -> AuditResult:
        """The exact check of the current placement (call :meth:`LinkSet.place` first)."""
        best, pair = np.inf, ("", "")
        for bound, k, other, name in self._candidates():
            if bound >= best:
                break
            d = _exact(self.robot.objects[k], other)
            if d < best:
                best, pair = d, (self.robot.names[k], name)
            if best <= 0.0:
                break
        contact = best <= 0.0
        return AuditResult(max(best, 0.0), bool(contact), bool(best < self.margin), pair)


def disc_room_distance(position: np.ndarray, radius: float, room: tuple[float, float],
                       obstacle: np.ndarray, obstacle_radius: float) -> tuple[float, str]:
    """Exact clearance (m) of a disc robot at ``position`` (2,) with ``radius`` in the room
    ``[0, room[0]] x [0, room[1]]`` with a disc obstacle at ``obstacle`` (2,): negative when they
    overlap. Returns the distance and what is closest (``"wall"`` or ``"obstacle"``)."""
    walls = box_clearances(position[None], np.array([radius]), np.zeros(2), np.asarray(room, dtype=float)).min()
    disc = float(np.linalg.norm(position - obstacle)) - radius - obstacle_radius
    return (float(walls), "wall") if walls <= disc else (disc, "obstacle")


def box_clearances(points: np.ndarray, radii: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Exact clearances (m) of discs at ``points`` (P, 2) with ``radii`` (P,) from the four sides of
    the box ``lower <= x <= upper`` ((2,) each; ``±inf`` for an open side) that they must stay in:
    ``(P, 4)`` in the order x low, x high, y low, y high; negative where a disc crosses a side."""
    return np.concatenate([points - lower, upper - points], axis=-1)[:, [0, 2, 1, 3]] - radii[:, None]
