"""Articulated objects: link frames, their boxes and hull planes as far prior, and the kinematic ReDSDF.

A robot's (or the human's) signed distance depends on q only through where its links are, so
an articulated ReDSDF sees a point in each link's frame, ``x_l = R_l(q)ᵀ (x - t_l(q))`` for the
L links that carry geometry (:class:`LinkFrames`), and learns one field per link on it
(:class:`KinematicReDSDF`). The same frames give a configuration-dependent far prior, the
minimum over links of a lower bound of each link's signed distance: the larger of the distance
to its oriented bounding box and to the polytope of some of its convex hull's face planes
(:mod:`redsdf.fields.hull`):

    g(x, q) = min_l prior_l(x_l),   prior_l = max(box_l, hull_l).

Both are lower bounds of the link's distance, inside and out, so g never exceeds the true
distance to the posed union of links: a lower bound for every configuration, far tighter than
one box around every pose of a dataset, and for rounded links far tighter than their boxes
(a field file without hull planes uses the boxes alone).

The object is a union of rigid links, so its distance is the minimum over links of each
link's distance, a function of x_l alone:

    d(x, q) = min_l d_l(x_l),   d_l = (1 - σ_l) f_l(x_l) + σ_l box_l(x_l),
    f_l = box_l + r_l h_l,      σ_l = sigmoid(α_l (||x_l - c_l|| - ρ_l)),

each link with its own network h_l and gate α_l, ρ_l (:mod:`redsdf.fields.linkwise`,
:mod:`redsdf.fields.gate`), centre c_l and length unit r_l (its box's centre and
half-diagonal), and its prior. h_l starts at zero, so every link starts at a lower bound
of its own distance and the minimum picks the nearest link; trained from the union's labels, a
link whose network started too high would never be the minimum and never learn. Every link
field is learned once for all configurations, so accuracy carries over to poses never seen in
training, and the far field tends to min_l box_l, a lower bound for every q.

The link poses come from the robot's forward kinematics (pytorch-kinematics), which needs
the robot model at run time: the field stores how to load it (a :func:`load_robot` name or a
URDF path), never the model itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch
from torch import nn

from redsdf.errors import RedsdfError
from redsdf.fields import hull
from redsdf.fields.config import EncodingConfig, GateConfig, NetworkConfig, as_config
from redsdf.fields.gate import GatedField, blend
from redsdf.fields.linkwise import linkwise_mlp

#: hull planes kept per link by default (:func:`redsdf.fields.hull.hull_planes`)
HULL_PLANES = 32


def link_priors(robot, hull_planes: int = HULL_PLANES) -> dict:
    """The kinematics config of ``robot``: its geometry links, an oriented bounding box and
    ``hull_planes`` convex-hull face planes per link (0: boxes only).

    Returns ``{"links": [L names], "box_centers": (L, 3), "box_half_extents": (L, 3),
    "box_rotations": (L, 3, 3), "hull_normals": (L, K, 3), "hull_offsets": (L, K)}`` as lists,
    in metres and in each link's frame (rotation columns are the box axes; planes ``n·x = b``
    with outward unit ``n``). A small pad (0.1 mm) keeps surface points inside their box and
    behind their planes.
    """
    centers, halves, rotations, normals, offsets = [], [], [], [], []
    meshes = robot.collision_meshes
    for mesh in meshes.values():
        obb = mesh.bounding_box_oriented
        transform = np.asarray(obb.primitive.transform)
        box = (transform[:3, 3], np.asarray(obb.primitive.extents) / 2 + 1e-4, transform[:3, :3])
        centers.append(box[0].tolist())
        halves.append(box[1].tolist())
        rotations.append(box[2].tolist())
        if hull_planes:
            n, b = hull.hull_planes(mesh, box, hull_planes)
            normals.append(n.tolist())
            offsets.append((b + 1e-4).tolist())
    config = {"links": list(meshes), "box_centers": centers, "box_half_extents": halves, "box_rotations": rotations}
    return config | ({"hull_normals": normals, "hull_offsets": offsets} if hull_planes else {})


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
                      "URDF path: retrain the field from a dataset of a named robot or a URDF")


class LinkFrames(nn.Module):
    """World-to-link transforms of an articulated object, link-local coordinates and the link boxes.

    Args:
        robot: a :func:`redsdf.kinematics.load_robot` name or a URDF path.
        links: the L link names that carry geometry, in the order of the boxes.
        box_centers, box_half_extents, box_rotations: ``(L, 3)``, ``(L, 3)``, ``(L, 3, 3)``
            oriented bounding boxes in the links' frames (m).
        hull_normals, hull_offsets: ``(L, K, 3)``, ``(L, K)`` convex-hull face planes ``n·x = b``
            per link in its frame (m), or None for the boxes alone (:func:`link_priors`).

    Each link's box centre and half-diagonal (``link_radii`` (L,), m) are the origin and the
    length unit of that link's network in a kinematic ReDSDF.
    """

    def __init__(self, robot: str, links: Sequence[str], box_centers, box_half_extents, box_rotations,
                 hull_normals=None, hull_offsets=None):
        super().__init__()
        self.robot_spec = str(robot)
        self.links = list(links)
        self.register_buffer("box_centers", torch.tensor(box_centers, dtype=torch.float32))
        self.register_buffer("box_half_extents", torch.tensor(box_half_extents, dtype=torch.float32))
        self.register_buffer("box_rotations", torch.tensor(box_rotations, dtype=torch.float32))
        if self.box_centers.shape != (len(self.links), 3) or self.box_rotations.shape != (len(self.links), 3, 3):
            raise RedsdfError("kinematics config: one box centre, half-extent and rotation per link is needed")
        if (hull_normals is None) != (hull_offsets is None):
            raise RedsdfError("kinematics config: hull_normals and hull_offsets come together (or neither)")
        self.has_hull = hull_normals is not None
        if self.has_hull:
            normals = torch.tensor(hull_normals, dtype=torch.float32)
            offsets = torch.tensor(hull_offsets, dtype=torch.float32)
            if normals.ndim != 3 or normals.shape[0] != len(self.links) or normals.shape[2] != 3 \
                    or offsets.shape != normals.shape[:2]:
                raise RedsdfError("kinematics config: hull_normals must be (L, K, 3) and hull_offsets (L, K), "
                                  f"L={len(self.links)}: rebuild them with link_priors(robot)")
            self.register_buffer("hull_normals", normals)
            # planes about each box centre, the origin of the offsets the field works with
            self.register_buffer("hull_offsets", offsets - torch.einsum("lkj,lj->lk", normals, self.box_centers))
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

    def prior_distances(self, offset: torch.Tensor) -> torch.Tensor:
        """Each link's prior ``(..., L)`` (m), a lower bound of its signed distance, from ``offset``
        ``(..., L, 3)`` as in :meth:`box_distances`: the larger of the box's distance and the
        hull planes' (module docstring), or the box's alone without hull planes."""
        box = self.box_distances(offset)
        if not self.has_hull:
            return box
        planes = torch.einsum("...li,lki->...lk", offset, self.hull_normals.to(offset)) - self.hull_offsets.to(offset)
        return torch.maximum(box, planes.amax(dim=-1))


class KinematicReDSDF(GatedField):
    """A ReDSDF of an articulated object: the union of per-link ReDSDFs in the links' frames
    (module docstring), with the posed links' boxes and hull planes as far prior.

    Args:
        centre: x_c (3,) in metres, the object's nominal centre.
        bounding_radius: r (m), radius about x_c of the object's poses (the loss's length unit).
        q_dim: number of joints of the robot.
        kinematics: the :class:`LinkFrames` arguments (robot, links and per-link boxes, see
            :func:`link_priors`).
        network: each link's network is ``link_hidden`` x ``link_layers``; encoding: Fourier
            features (no feature grids: they cover a fixed box of space); gate: bounds and start
            in units of each link's r_l (:mod:`redsdf.fields.config`; a dataclass or its plain
            dict, None for the defaults).
    """

    far_field = "links"

    def __init__(self, centre: Sequence[float], bounding_radius: float, q_dim: int, kinematics: Mapping,
                 network: NetworkConfig | Mapping | None = None, encoding: EncodingConfig | Mapping | None = None,
                 gate: GateConfig | Mapping | None = None):
        network, encoding = as_config(NetworkConfig, network), as_config(EncodingConfig, encoding)
        gate = as_config(GateConfig, gate)
        if encoding.grid_levels:
            raise RedsdfError("feature grids cover a fixed box of space: a kinematic field takes none (grid_levels=0)",
                              params=("grid_levels",))
        super().__init__(centre, bounding_radius, q_dim, network, encoding, gate)
        self._kinematics = dict(kinematics)
        self.links = LinkFrames(**kinematics)
        n_links, hidden = len(self.links.links), network.link_hidden
        self.trunk = linkwise_mlp(n_links, [self.features.out_dim(3)] + [hidden] * network.link_layers,
                                  activate_last=True)
        self.distance_head = linkwise_mlp(n_links, [hidden, 1], activate_last=False)
        self.gate_head = linkwise_mlp(n_links, [hidden, 2], activate_last=False)
        nn.init.zeros_(self.distance_head[-1].weight)
        nn.init.zeros_(self.distance_head[-1].bias)
        self.gate.init_head(self.gate_head[-1])

    def geometry_config(self) -> dict:
        return {**super().geometry_config(), "kinematics": dict(self._kinematics)}

    @property
    def has_link_poses(self) -> bool:
        return True

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """World-to-link transforms ``(..., L, 3, 4)`` at configurations ``q`` ``(..., Q)``."""
        return self.links.poses(q)

    def distance_at_poses(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Signed distance ``(...)`` (m) at points ``x`` ``(..., 3)`` given :meth:`link_poses` ``(..., L, 3, 4)``."""
        return self.components(x, poses=poses)["d"]

    def screened_distance(self, x: torch.Tensor, q: torch.Tensor | None = None, cutoff: float = 0.2) -> torch.Tensor:
        """:meth:`distance` ``(...)`` (m) where the link-box prior is at most ``cutoff`` (m); elsewhere
        the prior, or beyond ``cutoff`` of every link's bounding ball the distance to the nearest
        ball: lower bounds of the true distance, which the learned d tends to far from the links.
        The balls screen first, at a fraction of the boxes' cost; the networks run only near a box."""
        poses = self._distinct_link_poses(q)
        ball = self.links.ball_distances(x, poses).amin(-1)
        close = ball <= cutoff
        offset = self._box_offsets(x.expand(*ball.shape, 3)[close],
                                   poses.expand(*ball.shape, *poses.shape[-3:])[close])
        prior = self.links.prior_distances(offset).amin(-1)
        near = prior <= cutoff
        values = prior.clone()  # copies, so that autograd keeps the minima it differentiates
        values[near] = self._offset_components(offset[near])["d"]
        d = ball.clone()
        d[close] = values
        return d

    def far_bound(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """The distance ``(...)`` (m) to the nearest link's bounding ball, which
        :meth:`screened_distance` returns beyond the cutoff of every ball."""
        poses = self.link_poses(q) if torch.compiler.is_compiling() else self._distinct_link_poses(q)
        return self.links.ball_distances(x, poses).amin(-1)

    def _distinct_link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """:meth:`link_poses` ``(..., L, 3, 4)`` of ``q`` ``(..., Q)``, its forward kinematics run once per
        distinct configuration (a shield's rollouts share one per checked time) unless q needs
        its gradient, which every row then gets on its own."""
        if q.requires_grad and torch.is_grad_enabled():
            return self.link_poses(q)
        distinct, inverse = torch.unique(q.reshape(-1, q.shape[-1]), dim=0, return_inverse=True)
        poses = self.link_poses(distinct)[inverse]
        return poses.reshape(*q.shape[:-1], *poses.shape[-3:])

    def components(self, x: torch.Tensor, q: torch.Tensor | None = None,
                   poses: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """All parts of the model at ``x`` (..., 3), each (...): the distance d, the nearest link's
        network f, the prior g (m), that link's gate σ, its sharpness α (1/m) and radius ρ (m),
        and the nearest link's index ``"link"``.

        Precomputed ``poses`` (``link_poses(q)``, broadcastable to x's leading dimensions) may
        stand in for q; training passes them to skip the forward kinematics per step."""
        return self._offset_components(self._box_offsets(x, self.link_poses(q) if poses is None else poses))

    def _box_offsets(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """``x`` (..., 3) from each link box's centre, in the link's frame (..., L, 3) (m)."""
        return LinkFrames.local(x, poses) - self.links.box_centers.to(x)

    def _offset_components(self, offset: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`components` from the points' :meth:`_box_offsets` (..., L, 3): per-link ReDSDFs,
        the nearest one wins."""
        frames = self.links
        radii = frames.link_radii.to(offset)
        lead, n_links = offset.shape[:-2], offset.shape[-2]
        # the links' networks act on (L, N, features), each on its link's clipped input
        h = self.features(self.gate.clip(offset / radii[:, None]).reshape(-1, n_links, 3).transpose(0, 1))
        h = self.trunk(h)
        g = frames.prior_distances(offset)
        # each link's network corrects its prior, from zero at the start: every link
        # starts at a lower bound of its own distance, so the minimum picks the right link
        f = g + self.distance_head(h).squeeze(-1).transpose(0, 1).reshape(*lead, n_links) * radii
        alpha, rho = self.gate.sharpness_and_radius(self.gate_head(h).transpose(0, 1).reshape(*lead, n_links, 2),
                                                    radii)
        sigma = self.gate.weight(torch.linalg.vector_norm(offset, dim=-1), alpha, rho)
        d_min, nearest = blend(f, g, sigma).min(dim=-1)

        def at_nearest(v: torch.Tensor) -> torch.Tensor:
            return v.gather(-1, nearest.unsqueeze(-1)).squeeze(-1)

        return {"d": d_min, "f": at_nearest(f), "g": g.amin(dim=-1), "sigma": at_nearest(sigma),
                "alpha": at_nearest(alpha), "rho": at_nearest(rho), "link": nearest}
