"""A distance constraint to an articulated field whose configuration is the external state.

:class:`~redsdf.constraints.FieldConstraint` takes rigid fields only; a moving human is an
articulated field ``d(x, z)`` with its configuration ``z`` as the external state, so ATACOM
needs ``dk/dz`` for the drift term ``J_z ż``. Both Jacobians come from one autograd pass.

With a look-ahead time ``τ`` the constraint also keeps the margin from where the body will be
``τ`` seconds on at its present speed (speed-and-separation monitoring, as in ISO/TS 15066):
to first order ``d(x, z + τ ż) = d - τ r`` with ``r = -∂d/∂z ż`` the rate (m/s) at which
the body closes on the point, so the union of "now" and "in ``τ``" is
``margin + τ max(r, 0) - d``. The external state is then ``[z, ż]``: the body's speed is part
of the state, and its rate of change (the body's acceleration) enters ATACOM's drift term.
"""

from __future__ import annotations

from typing import Callable

import torch

from redsdf.constraints.base import Constraint, ConstraintValue
from redsdf.constraints.builders import check_radii
from redsdf.constraints.distinct import DistinctPoints, distinct_points
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField

PointsJacobian = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class ArticulatedFieldConstraint(Constraint):
    """``k[g] = margin + τ max(r_g, 0) - softmin_p (d(x_gp(s), z) - ρ_gp)`` ``(B, G)`` for an articulated field ``d(x, z)``.

    ``ρ`` are the radii of spheres centred at the points (0 for plain points).

    ``r_g = -Σ_p w_p ∂d_p/∂z · ż`` (m/s) is the rate at which the body closes on group ``g``
    (``w_p`` the soft-min weights). Without look-ahead (``τ = 0``) the external state is the
    configuration ``z`` ``(Z,)`` and the Jacobians are exact. With ``τ > 0`` it is
    ``[z, ż]`` ``(2 Z,)``; ``dk/dż`` is exact, and ``dk/ds``, ``dk/dz`` leave out the look-ahead
    term's own change with ``s`` and ``z`` (second derivatives of ``d``, whose double backward
    would cost a second pass through the field): they are those of the present distance.

    Args:
        field: an articulated :class:`~redsdf.fields.DistanceField` with ``q_dim = Z``.
        points_jacobian: ``s (B, S) -> (x (B, G, P, 3), dx/ds (B, G, P, 3, S))``, points in the
            field's frame (m); they do not depend on ``z``.
        margin: safety distance (m).
        groups: G.
        state_dim: S.
        temperature: soft-min temperature T (m); the soft-min is below the minimum by at most
            ``T log P``, so the constraint is conservative.
        look_ahead: ``τ`` (s), 0 for none.
        radii: ``(G, P)`` sphere radii ``ρ`` (m) at the points; ``None`` for points.
        point_ids: ``(G, P)`` integer ids (e.g. :attr:`~redsdf.envs.points.RobotPoints.index`):
            slots of a group with equal ids hold the same point, and the field is evaluated once
            per distinct point (:mod:`redsdf.constraints.distinct`); ``None``: every slot.
        points: ``s (B, S) -> x (B, G, P, 3)``, the points of ``points_jacobian`` without their
            Jacobian, for :meth:`value` (e.g. :meth:`~redsdf.envs.points.RobotPoints.positions`);
            ``None``: ``points_jacobian``'s.
    """

    def __init__(self, field: DistanceField, points_jacobian: PointsJacobian, margin: float, groups: int,
                 state_dim: int, temperature: float = 0.005, look_ahead: float = 0.0,
                 radii: torch.Tensor | None = None, point_ids: torch.Tensor | None = None,
                 points: Callable[[torch.Tensor], torch.Tensor] | None = None):
        if not isinstance(field, DistanceField) or not field.q_dim:
            raise RedsdfError("ArticulatedFieldConstraint needs an articulated field (q_dim > 0): use FieldConstraint")
        if not temperature > 0:
            raise RedsdfError(f"soft-min temperature must be positive, got {temperature}")
        if not look_ahead >= 0:
            raise RedsdfError(f"look_ahead must be >= 0 seconds, got {look_ahead}")
        super().__init__(groups, state_dim, field.q_dim * (2 if look_ahead > 0 else 1))
        self.field = field
        self.points_jacobian = points_jacobian
        self.points = points if points is not None else (lambda s: points_jacobian(s)[0])
        self.margin = float(margin)
        self.temperature = float(temperature)
        self.look_ahead = float(look_ahead)
        self.radii = check_radii(radii, groups)
        self.distinct = distinct_points(point_ids, groups)
        self._every_slot: dict[tuple[int, int], DistinctPoints] = {}

    def _rows(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rows ``(B, G)`` and soft-min weights ``(B, G, P)`` of distances ``(B, G, P)``."""
        if self.radii is not None:
            d = d - self.radii.to(d)
        scaled = -d / self.temperature
        return self.margin + self.temperature * torch.logsumexp(scaled, dim=-1), torch.softmax(scaled, dim=-1)

    def _layout(self, x: torch.Tensor) -> DistinctPoints:
        """The distinct points of ``x``'s ``(G, P)`` slots: from ``point_ids``, else every slot."""
        if self.distinct is not None:
            return self.distinct
        slots = tuple(x.shape[1:3])
        if slots not in self._every_slot:  # laid out on first use, when P is known
            self._every_slot[slots] = DistinctPoints(torch.arange(slots[0] * slots[1]).reshape(slots))
        return self._every_slot[slots]

    def _distances(self, points: DistinctPoints, x: torch.Tensor, config: torch.Tensor) -> torch.Tensor:
        """Distances ``(B, M)`` at the distinct points ``x`` ``(B, M, 3)`` of each group's configuration
        ``config`` ``(B, G, Z)``; a kinematic field runs its forward kinematics once per group."""
        if self.field.has_link_poses:
            return self.field.distance_at_poses(x, self.field.link_poses(config)[:, points.group])
        return self.field.distance(x, config[:, points.group])

    def value(self, s, z=None):
        return self.screened_value(s, z, cutoff=None)

    def screened_value(self, s, z=None, cutoff=0.2):
        """:meth:`value`, the field screened beyond ``cutoff`` (m; ``None``: exact); with
        look-ahead exact (the closing speed needs the field's gradient)."""
        if self.look_ahead > 0:
            return self.evaluate(s, z).k
        x = self.points(s)
        points = self._layout(x)
        config = z[:, None, : self.field.q_dim]  # (B, 1, Z), shared by the distinct points
        x = points.gather(x)
        d = self.field.distance(x, config) if cutoff is None else self.field.screened_distance(x, config, cutoff)
        return self._rows(points.to_slots(d))[0]

    def evaluate(self, s, z=None, with_z=False):
        x, dx_ds = self.points_jacobian(s)
        points = self._layout(x)
        config = z[:, : self.field.q_dim]
        need_z = with_z or self.look_ahead > 0
        with torch.enable_grad():
            x_leaf = points.gather(x).detach().requires_grad_(True)
            # one copy of z per group: the backward pass of sum_p w_p d_p (w held fixed) gives each
            # point's w_p ∇x d_p and each group's sum_p w_p ∂d_p/∂z
            z_leaf = config.detach()[:, None, :].expand(-1, x.shape[1], -1).contiguous().requires_grad_(need_z)
            leaves = [x_leaf, z_leaf] if need_z else [x_leaf]
            d = points.to_slots(self._distances(points, x_leaf, z_leaf))
            k, w = self._rows(d.detach())
            grads = torch.autograd.grad((w * d).sum(), leaves)
        # dk/ds = -sum_p w_p ∇x d_p · dx_p/ds, summed per group over its distinct points
        per_point = -torch.einsum("bmi,bmis->bms", grads[0], points.gather(dx_ds))
        jac = per_point.new_zeros(x.shape[0], x.shape[1], s.shape[-1]).index_add(1, points.group.to(x.device), per_point)
        grad_z = grads[1] if need_z else None  # (B, G, Z): sum_p w_p ∂d_p/∂z
        if self.look_ahead == 0:
            return ConstraintValue(k, jac, -grad_z if with_z else None)
        closing = -(grad_z * z[:, None, self.field.q_dim:]).sum(-1)  # r (B, G), m/s
        k = k + self.look_ahead * closing.clamp_min(0.0)
        if not with_z:
            return ConstraintValue(k, jac)
        approaching = (closing > 0).to(grad_z.dtype).unsqueeze(-1)
        return ConstraintValue(k, jac, torch.cat([-grad_z, -self.look_ahead * approaching * grad_z], dim=-1))
