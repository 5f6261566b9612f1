"""Self-collision checks between link collision geometries with python-fcl.

Rule: every pair of links that carry geometry is checked, except

1. adjacent links: one is the other's nearest geometry-carrying ancestor in the kinematic
   tree (links without geometry in between, e.g. the human's ``*_virtual`` joint frames or a
   Panda ``link8`` flange, are skipped over), and
2. pairs already in contact at the home configuration (when ``ignore_home_contacts``): such
   overlaps come from how the model was built (touching shells at a joint), not from a pose,
3. pairs named in ``allowed_pairs`` (like an SRDF's ``disable_collisions``).

Boxes, cylinders and spheres are checked as exact primitives, meshes as BVH triangle soups.
A pair is handed to python-fcl only when the two links' enclosing spheres overlap (an exact
test: links whose enclosing spheres are apart cannot touch), which skips most pairs of a
many-link robot.
"""

from __future__ import annotations

import itertools
from typing import Iterable

import fcl
import numpy as np

from redsdf.kinematics.geometry import Shape

_SPHERE_MARGIN = 1e-6  # m added to the enclosing spheres' reach against rounding


def _fcl_geometry(shape: Shape):
    if shape.kind == "box":
        return fcl.Box(*shape.size)
    if shape.kind == "cylinder":
        return fcl.Cylinder(*shape.size)
    if shape.kind == "sphere":
        return fcl.Sphere(shape.size[0])
    model = fcl.BVHModel()
    model.beginModel(len(shape.mesh.vertices), len(shape.mesh.faces))
    model.addSubModel(np.asarray(shape.mesh.vertices, dtype=np.float64), np.asarray(shape.mesh.faces, dtype=np.int32))
    model.endModel()
    return model


def enclosing_sphere(parts: list[Shape]) -> tuple[np.ndarray, float]:
    """Centre (3,) in the link frame and radius (m) of a sphere that contains every shape of a
    link: each primitive's exact bounding sphere, each mesh's vertices."""
    centres, radii = [], []
    for shape in parts:
        if shape.kind == "mesh":
            vertices = np.asarray(shape.mesh.vertices) @ shape.origin[:3, :3].T + shape.origin[:3, 3]
            centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
            centres.append(centre)
            radii.append(float(np.linalg.norm(vertices - centre, axis=1).max()))
        else:
            centres.append(shape.origin[:3, 3])
            if shape.kind == "box":
                radii.append(float(np.linalg.norm(shape.size)) / 2)
            elif shape.kind == "cylinder":
                radii.append(float(np.hypot(shape.size[0], shape.size[1] / 2)))
            else:
                radii.append(float(shape.size[0]))
    centres, radii = np.array(centres), np.array(radii)
    centre = (np.min(centres - radii[:, None], axis=0) + np.max(centres + radii[:, None], axis=0)) / 2
    return centre, float(np.max(np.linalg.norm(centres - centre, axis=1) + radii))


def adjacent_pairs(shape_links: list[str], parent: dict[str, str | None]) -> set[frozenset[str]]:
    """Pairs (link, nearest geometry-carrying ancestor) among ``shape_links``.

    Args:
        shape_links: names of links that carry geometry.
        parent: every link's parent link (``None`` for the root).
    """
    with_shapes = set(shape_links)
    pairs = set()
    for link in shape_links:
        ancestor = parent[link]
        while ancestor is not None and ancestor not in with_shapes:
            ancestor = parent[ancestor]
        if ancestor is not None:
            pairs.add(frozenset((link, ancestor)))
    return pairs


class SelfCollisionChecker:
    """Checks one configuration's link poses for contact between non-excluded link pairs.

    Args:
        shapes: collision shapes per link (link frame).
        parent: every link's parent link (``None`` for the root).
        link_index: link name -> row of the ``poses`` array given to the methods.
        home_poses: (L, 4, 4) link poses at the home configuration, for rule 2.
        ignore_home_contacts: exclude pairs that touch at home (rule 2).
        allowed_pairs: link pairs never checked (rule 3).
    """

    def __init__(self, shapes: dict[str, list[Shape]], parent: dict[str, str | None], link_index: dict[str, int],
                 home_poses: np.ndarray, ignore_home_contacts: bool = True,
                 allowed_pairs: Iterable[tuple[str, str]] = ()):
        self._spheres = {name: enclosing_sphere(parts) for name, parts in shapes.items()}
        self._objects = {
            name: [(fcl.CollisionObject(_fcl_geometry(s)), s.origin) for s in parts] for name, parts in shapes.items()
        }
        self._link_index = link_index
        skipped = adjacent_pairs(list(shapes), parent) | {frozenset(p) for p in allowed_pairs}
        self.pairs = [
            (a, b) for a, b in itertools.combinations(shapes, 2) if frozenset((a, b)) not in skipped
        ]
        if ignore_home_contacts:
            touching = set(self.colliding_pairs(home_poses))
            self.pairs = [p for p in self.pairs if p not in touching]

    @property
    def pairs(self) -> list[tuple[str, str]]:
        """The checked link pairs."""
        return self._pairs

    @pairs.setter
    def pairs(self, pairs: list[tuple[str, str]]) -> None:
        self._pairs = list(pairs)
        spheres = self._spheres
        # (2, P) rows into the pose array, (2, P, 4) homogeneous local centres, (P,) summed radii
        self._pair_rows = np.array([[self._link_index[a] for a, _ in pairs], [self._link_index[b] for _, b in pairs]],
                                   dtype=np.int64).reshape(2, -1)
        self._pair_centres = np.array([[np.append(spheres[n][0], 1.0) for n in names] for names in zip(*pairs)]
                                      ).reshape(2, -1, 4)
        self._pair_reach = np.array([spheres[a][1] + spheres[b][1] for a, b in pairs]) + _SPHERE_MARGIN

    def _place(self, poses: np.ndarray) -> None:
        for name, objects in self._objects.items():
            pose = poses[self._link_index[name]]
            for obj, origin in objects:
                world = pose @ origin
                obj.setTransform(fcl.Transform(world[:3, :3], world[:3, 3]))

    def colliding_pairs(self, poses: np.ndarray) -> list[tuple[str, str]]:
        """Checked link pairs whose geometries intersect, for link poses (L, 4, 4) in metres."""
        self._place(poses)
        request = fcl.CollisionRequest()
        hits = []
        world = np.einsum("kpij,kpj->kpi", poses[self._pair_rows, :3], self._pair_centres)  # (2, P, 3)
        near = np.flatnonzero(np.linalg.norm(world[0] - world[1], axis=1) <= self._pair_reach)
        for a, b in (self._pairs[i] for i in near):
            if any(
                fcl.collide(oa, ob, request, fcl.CollisionResult())
                for (oa, _), (ob, _) in itertools.product(self._objects[a], self._objects[b])
            ):
                hits.append((a, b))
        return hits
