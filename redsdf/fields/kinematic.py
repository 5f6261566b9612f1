"""Link frames of an articulated object: where its links are, and their boxes as far prior.

A robot's (or the human's) signed distance depends on q only through where its links are, so
an articulated ReDSDF sees a point in each link's frame, ``x_l = R_l(q)ᵀ (x - t_l(q))`` for the
L links that carry geometry, and learns one field per link on it
(:class:`redsdf.fields.redsdf.ReDSDF` with ``kinematics``). The same frames give a
configuration-dependent far prior, the minimum over links of the signed distance to each
link's oriented bounding box:

    g(x, q) = min_l box_l(x_l).

Each link lies inside its box, so outside every box g never exceeds the true distance to the
posed union of links: a lower bound for that configuration, far tighter than one box around
every pose of a dataset.

The link poses come from the robot's forward kinematics (pytorch-kinematics), which needs
the robot model at run time: the field stores how to load it (a :func:`load_robot` name or a
URDF path), never the model itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from redsdf.errors import RedsdfError


def link_boxes(robot) -> dict:
    """The kinematics config of ``robot``: its geometry links and an oriented bounding box per link.

    Returns ``{"links": [L names], "box_centers": (L, 3), "box_half_extents": (L, 3),
    "box_rotations": (L, 3, 3)}`` as lists, in metres and in each link's frame (rotation
    columns are the box axes). A small pad (0.1 mm) keeps surface points inside their box.
    """
    centers, halves, rotations = [], [], []
    meshes = robot.collision_meshes
    for mesh in meshes.values():
        obb = mesh.bounding_box_oriented
        transform = np.asarray(obb.primitive.transform)
        centers.append(transform[:3, 3].tolist())
        halves.append((np.asarray(obb.primitive.extents) / 2 + 1e-4).tolist())
        rotations.append(transform[:3, :3].tolist())
    return {"links": list(meshes), "box_centers": centers, "box_half_extents": halves, "box_rotations": rotations}


def load_robot_spec(robot_spec: str):
    """The robot a field or dataset names: a :func:`redsdf.kinematics.load_robot` name or a URDF
    path; anything else is a one-line :class:`RedsdfError`."""
    from redsdf.kinematics import Robot, load_robot
    from redsdf.kinematics.urdf_assets import MODELS

    if robot_spec in MODELS:
        return load_robot(robot_spec)
    if Path(robot_spec).suffix.lower() == ".urdf":
        return Robot.from_urdf(robot_spec)
    raise RedsdfError(f"the field's robot '{robot_spec}' is neither a named model ({', '.join(MODELS)}) nor a "
                      "URDF path: retrain the field from a dataset made with --robot NAME or --urdf PATH")


class LinkFrames(nn.Module):
    """World-to-link transforms of an articulated object, link-local coordinates and the link boxes.

    Args:
        robot: a :func:`redsdf.kinematics.load_robot` name or a URDF path.
        links: the L link names that carry geometry, in the order of the boxes.
        box_centers, box_half_extents, box_rotations: ``(L, 3)``, ``(L, 3)``, ``(L, 3, 3)``
            oriented bounding boxes in the links' frames (m).

    Each link's box centre and half-diagonal (``link_radii`` (L,), m) are the origin and the
    length unit of that link's network in a kinematic ReDSDF.
    """

    def __init__(self, robot: str, links: Sequence[str], box_centers, box_half_extents, box_rotations):
        super().__init__()
        self.robot_spec = str(robot)
        self.links = list(links)
        self.register_buffer("box_centers", torch.tensor(box_centers, dtype=torch.float32))
        self.register_buffer("box_half_extents", torch.tensor(box_half_extents, dtype=torch.float32))
        self.register_buffer("box_rotations", torch.tensor(box_rotations, dtype=torch.float32))
        if self.box_centers.shape != (len(self.links), 3) or self.box_rotations.shape != (len(self.links), 3, 3):
            raise RedsdfError("kinematics config: one box centre, half-extent and rotation per link is needed")
        self.register_buffer("link_radii", torch.linalg.vector_norm(self.box_half_extents, dim=-1),
                             persistent=False)
        self._robot = None
        self._index: list[int] | None = None

    @property
    def robot(self):
        """The robot model, loaded on first use."""
        if self._robot is None:
            robot = load_robot_spec(self.robot_spec)
            missing = sorted(set(self.links) - set(robot.link_names))
            if missing:
                raise RedsdfError(f"robot '{self.robot_spec}' has no links {missing}: the field was trained on "
                                  "another model; retrain it")
            self._robot, self._index = robot, [robot.link_names.index(n) for n in self.links]
        return self._robot

    @property
    def num_joints(self) -> int:
        return self.robot.num_joints

    def poses(self, q: torch.Tensor) -> torch.Tensor:
        """World-to-link transforms ``(..., L, 3, 4)`` ``[Rᵀ | -Rᵀ t]`` for configurations ``q`` ``(..., Q)``."""
        robot = self.robot
        link_to_world = robot.fk(q)[..., self._index, :, :]
        rot_t = link_to_world[..., :3, :3].transpose(-1, -2)
        return torch.cat([rot_t, -(rot_t @ link_to_world[..., :3, 3:])], dim=-1)

    @staticmethod
    def local(x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Points ``x`` ``(..., 3)`` in every link's frame ``(..., L, 3)``, given ``poses`` ``(..., L, 3, 4)``."""
        poses = poses.to(x)
        return torch.einsum("...lij,...j->...li", poses[..., :3], x) + poses[..., 3]

    def ball_distances(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Signed distance ``(..., L)`` (m) from ``x`` ``(..., 3)`` to each link's bounding ball (its
        box's centre, radius ``link_radii``) at ``poses`` ``(..., L, 3, 4)``: a lower bound of
        :meth:`box_distances`, at a fraction of their cost."""
        poses = poses.to(x)
        # a box centre c_l in the world: x = R (c_l - b) for the world-to-link transform [Rᵀ | b]
        centres = torch.einsum("...ji,...j->...i", poses[..., :3], self.box_centers.to(x) - poses[..., 3])
        return torch.linalg.vector_norm(x.unsqueeze(-2) - centres, dim=-1) - self.link_radii.to(x)

    def box_distances(self, offset: torch.Tensor) -> torch.Tensor:
        """Signed distance ``(..., L)`` (m) to each link's box from ``offset`` ``(..., L, 3)``, the
        points in each link's frame minus that link's box centre."""
        in_box = torch.einsum("...li,lij->...lj", offset, self.box_rotations.to(offset))
        excess = in_box.abs() - self.box_half_extents.to(offset)
        outside = torch.linalg.vector_norm(excess.clamp(min=0.0), dim=-1)
        inside = excess.amax(dim=-1).clamp(max=0.0)
        return outside + inside
