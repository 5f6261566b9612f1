"""Self-collision checks between link collision geometries with python-fcl.

Rule: every pair of links that carry geometry is checked, except

1. adjacent links: one is the other's nearest geometry-carrying ancestor in the kinematic
   tree (links without geometry in between, e.g. the human's ``*_virtual`` joint frames or a
   Panda ``link8`` flange, are skipped over), and
2. pairs already in contact at the home configuration (when ``ignore_home_contacts``): such
   overlaps come from how the model was built (touching shells at a joint), not from a pose,
3. pairs named in ``allowed_pairs`` (like an SRDF's ``disable_collisions``).

Boxes, cylinders and spheres are checked as exact primitives, meshes as BVH triangle soups.
"""

from __future__ import annotations

import itertools
from typing import Iterable

import fcl
import numpy as np

from redsdf.kinematics.geometry import Shape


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
        self._objects = {
            name: [(fcl.CollisionObject(_fcl_geometry(s)), s.origin) for s in parts] for name, parts in shapes.items()
        }
        self._link_index = link_index
        skipped = adjacent_pairs(list(shapes), parent) | {frozenset(p) for p in allowed_pairs}
        self.pairs: list[tuple[str, str]] = [
            (a, b) for a, b in itertools.combinations(shapes, 2) if frozenset((a, b)) not in skipped
        ]
        if ignore_home_contacts:
            touching = set(self.colliding_pairs(home_poses))
            self.pairs = [p for p in self.pairs if p not in touching]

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
        for a, b in self.pairs:
            if any(
                fcl.collide(oa, ob, request, fcl.CollisionResult())
                for (oa, _), (ob, _) in itertools.product(self._objects[a], self._objects[b])
            ):
                hits.append((a, b))
        return hits
