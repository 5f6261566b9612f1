"""A robot's collision points grouped by link, with their kinematic Jacobian, for field constraints.

Two kinds of collision geometry:

* covering spheres (:meth:`Robot.collision_spheres`): each link's surface lies inside the union
  of its spheres, so keeping every sphere's centre ``radius + margin`` from an obstacle keeps the
  whole link ``margin`` away (up to the field's error); the spheres stick out of the link by
  at most ``protrusion``, which is how conservative they are;
* surface points (:meth:`Robot.surface_points`): the constraint holds at the points only, and an
  obstacle's edge can reach between them.

One forward-kinematics pass per state serves every constraint of a step: the last result is
kept and reused while the same state comes back (ATACOM evaluates all its constraints at one
state). Points can be expressed in another object's frame (e.g. the human's, whose field was
trained in the human model's own frame).
"""

from __future__ import annotations

import numpy as np
import torch

from redsdf.errors import RedsdfError


class RobotPoints:
    """Collision points ``(B, G, P, 3)`` (m) on a robot's links, their radii ``(G, P)`` (m) and their
    Jacobian ``(B, G, P, 3, Q)``.

    Group ``g`` holds the spheres or points of one link (links in :attr:`group_links`). With
    surface points, a link keeps the first ``per_link`` of its points in farthest-point order
    (:meth:`Robot.surface_points` samples by farthest points, so every prefix is spread over the
    link), and the radii are 0. Groups with fewer members repeat their first one, which changes
    neither a min nor a soft-min by more than the soft-min's ``T log`` (number of copies) bound.
    :attr:`index` ``(G, P)`` names each slot's point, so constraints given it as ``point_ids``
    evaluate their fields once per distinct point (:mod:`redsdf.constraints.distinct`).

    Args:
        robot: the :class:`~redsdf.kinematics.Robot` (its base pose places it in the world).
        spheres: the most (m) a covering sphere may stick out of its link; ``None`` for surface
            points instead.
        n_points: surface points sampled over all links (:meth:`Robot.surface_points`).
        per_link: most surface points kept per link (P).
        exclude: links whose points are dropped (e.g. the fixed base link, which cannot move away).
        seed: selects the surface point set.
    """

    def __init__(self, robot, spheres: float | None = 0.02, n_points: int = 512, per_link: int = 16,
                 exclude: tuple[str, ...] = (), seed: int = 0):
        unknown = sorted(set(exclude) - set(robot.link_names))
        if unknown:
            raise RedsdfError(f"exclude names {unknown} that are not links of '{robot.name}': use robot.link_names")
        self.robot = robot
        self.spheres = None if spheres is None else float(spheres)
        self.n_points = int(n_points)
        self.seed = int(seed)
        if self.spheres is None:
            link = robot.surface_points(self.n_points, self.seed)[0].numpy()
            radius = np.zeros(len(link))
        else:
            link, _, radius = (v.numpy() for v in robot.collision_spheres(self.spheres))
        keep = [k for k in dict.fromkeys(link.tolist()) if robot.link_names[k] not in exclude]
        if not keep:
            raise RedsdfError("no collision points left after excluding links: exclude fewer links or "
                              "sample more points")
        members = [np.flatnonzero(link == k)[: per_link if self.spheres is None else None] for k in keep]
        width = max(len(m) for m in members)
        self.group_links = [robot.link_names[k] for k in keep]
        self.index = torch.as_tensor(np.stack([np.concatenate([m, np.full(width - len(m), m[0])]) for m in members]))
        self.radii = torch.as_tensor(radius)[self.index]
        self._last: tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]] | None = None

    @property
    def groups(self) -> int:
        """G, the number of point groups (links)."""
        return self.index.shape[0]

    def _all_points(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.spheres is None:
            return self.robot.collision_points_and_jacobian(q, self.n_points, self.seed)
        return self.robot.sphere_centres_and_jacobian(q, self.spheres)

    def __call__(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Points ``(B, G, P, 3)`` (m, world frame) and their Jacobian ``(B, G, P, 3, Q)`` at ``q`` ``(B, Q)``."""
        if torch.compiler.is_compiling():  # a traced graph shares the FK itself (common subexpressions)
            return self._grouped(q)
        out = self._cached(q)
        if out is not None:
            return out
        out = self._grouped(q)
        self._last = (q.detach().clone(), out)
        return out

    def positions(self, q: torch.Tensor) -> torch.Tensor:
        """The points ``(B, G, P, 3)`` (m, world frame) of :meth:`__call__` at ``q`` ``(B, Q)``, without
        their Jacobian (the last call's, if it was at ``q``)."""
        cached = None if torch.compiler.is_compiling() else self._cached(q)
        if cached is not None:
            return cached[0]
        if self.spheres is None:
            return self.robot.collision_points(q, self.n_points, self.seed)[:, self.index]
        return self.robot.sphere_centres(q, self.spheres)[:, self.index]

    def _cached(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The last :meth:`__call__`'s points and Jacobian if it was at ``q``, else ``None``."""
        if self._last is not None and self._last[0].shape == q.shape and self._last[0].dtype == q.dtype \
                and torch.equal(self._last[0], q):
            return self._last[1]
        return None

    def positions_in_frame(self, q: torch.Tensor, world_from_frame: torch.Tensor) -> torch.Tensor:
        """:meth:`positions` in the frame whose pose in the world is ``world_from_frame`` (4, 4), as
        :meth:`in_frame`."""
        return self._to_frame(self.positions(q), world_from_frame)

    @staticmethod
    def _to_frame(x: torch.Tensor, world_from_frame: torch.Tensor) -> torch.Tensor:
        """World points ``x`` ``(..., 3)`` in the frame posed at ``world_from_frame`` (4, 4): ``Rᵀ (x - t)``."""
        return (x - world_from_frame[:3, 3].to(x)) @ world_from_frame[:3, :3].to(x)

    def _grouped(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, jac = self._all_points(q)
        return x[:, self.index], jac[:, self.index]

    def in_frame(self, q: torch.Tensor, world_from_frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Points and Jacobian as :meth:`__call__`, expressed in the frame whose pose in the world is
        ``world_from_frame`` (4, 4): ``x_f = Rᵀ (x - t)``, ``dx_f/dq = Rᵀ dx/dq``."""
        x, jac = self(q)
        rot = world_from_frame[:3, :3].to(x)
        return self._to_frame(x, world_from_frame), torch.einsum("ji,bgpjq->bgpiq", rot, jac)
