"""Analytic stand-ins for the tasks' learned fields: exact box unions and posed bounding spheres.

They implement the :class:`~redsdf.fields.DistanceField` protocol, so a task accepts them in
place of a field file (``TableEnv(table_field=table_boxes())``). They separate what ATACOM and
the constraints do from what a learned field gets wrong: tests and ``benchmarks/safety_random.py
--fields analytic`` use them.
"""

from __future__ import annotations

import numpy as np
import torch

from redsdf.data.meshes import shelf_parts, table_parts
from redsdf.envs.audit import enclosing_sphere
from redsdf.fields.base import DistanceField
from redsdf.fields.primitives import Box
from redsdf.fields.union import FieldUnion


def _boxes(parts) -> FieldUnion:
    return FieldUnion([Box(center, [e / 2 for e in extents]) for extents, center in parts])


def table_boxes() -> FieldUnion:
    """Exact signed distance (outside) to ``builtin:table``, as the union of its five boxes (m)."""
    return _boxes(table_parts())


def shelf_boxes() -> FieldUnion:
    """Exact signed distance (outside) to ``builtin:shelf``, as the union of its five boxes (m)."""
    return _boxes(shelf_parts())


class LinkSpheres(DistanceField):
    """Articulated field of a robot: the distance to the union of its links' bounding spheres.

    ``d(x, q) = min_k ||x - c_k(q)|| - r_k`` with ``c_k(q)`` the world centre of link ``k``'s
    enclosing sphere (:func:`~redsdf.envs.audit.enclosing_sphere`) at configuration ``q`` (robot FK,
    autograd-differentiable in ``x``
    and ``q``). Each sphere contains its link, so ``d`` never exceeds the true distance: a
    conservative (loose) articulated field, e.g. for the HRI human without a trained field.

    Args:
        robot: a :class:`~redsdf.kinematics.Robot`; its frame (base pose included) is the field's.
    """

    def __init__(self, robot):
        super().__init__()
        meshes = robot.collision_meshes
        self.robot = robot
        self.q_dim = robot.num_joints
        self.index = [robot.link_names.index(n) for n in meshes]
        spheres = [enclosing_sphere(m) for m in meshes.values()]
        self.register_buffer("centres", torch.tensor(np.array([c for c, _ in spheres]), dtype=torch.float64))
        self.register_buffer("radii", torch.tensor([r for _, r in spheres], dtype=torch.float64))

    @property
    def certified_overestimate(self) -> float:
        """0: each sphere contains its link, so the field never reads above the true distance."""
        return 0.0

    def distance(self, x, q=None):
        q = q.to(x).expand(*x.shape[:-1], self.q_dim)
        poses = self.robot.fk(q.reshape(-1, self.q_dim))[:, self.index]  # (M, K, 4, 4)
        centres = (poses[..., :3, :3] @ self.centres.to(x).unsqueeze(-1)).squeeze(-1) + poses[..., :3, 3]
        gap = torch.linalg.vector_norm(x.reshape(-1, 1, 3) - centres, dim=-1) - self.radii.to(x)
        return gap.amin(dim=-1).reshape(x.shape[:-1])
