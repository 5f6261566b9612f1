"""A distance constraint to an articulated field whose configuration is the external state.

:class:`~redsdf.constraints.FieldConstraint` takes rigid fields only; a moving human is an
articulated field ``d(x, z)`` with its configuration ``z`` as the external state, so ATACOM
needs ``dk/dz`` for the drift term ``J_z ż``. Both Jacobians come from one autograd pass.
"""

from __future__ import annotations

from typing import Callable

import torch

from redsdf.constraints.base import Constraint, ConstraintValue
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField

PointsJacobian = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class ArticulatedFieldConstraint(Constraint):
    """``k[g] = margin - softmin_p d(x_gp(s), z)`` ``(B, G)`` for an articulated field ``d(x, z)``.

    Args:
        field: an articulated :class:`~redsdf.fields.DistanceField` with ``q_dim = Z``.
        points_jacobian: ``s (B, S) -> (x (B, G, P, 3), dx/ds (B, G, P, 3, S))``, points in the
            field's frame (m); they do not depend on ``z``.
        margin: safety distance (m).
        groups: G.
        state_dim: S.
        temperature: soft-min temperature T (m); the soft-min is below the minimum by at most
            ``T log P``, so the constraint is conservative.
    """

    def __init__(self, field: DistanceField, points_jacobian: PointsJacobian, margin: float, groups: int,
                 state_dim: int, temperature: float = 0.005):
        if not isinstance(field, DistanceField) or not field.q_dim:
            raise RedsdfError("ArticulatedFieldConstraint needs an articulated field (q_dim > 0): use FieldConstraint")
        if not temperature > 0:
            raise RedsdfError(f"soft-min temperature must be positive, got {temperature}")
        super().__init__(groups, state_dim, field.q_dim)
        self.field = field
        self.points_jacobian = points_jacobian
        self.margin = float(margin)
        self.temperature = float(temperature)

    def _rows(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rows ``(B, G)`` and soft-min weights ``(B, G, P)`` of distances ``(B, G, P)``."""
        scaled = -d / self.temperature
        return self.margin + self.temperature * torch.logsumexp(scaled, dim=-1), torch.softmax(scaled, dim=-1)

    def value(self, s, z=None):
        x, _ = self.points_jacobian(s)
        return self._rows(self.field.distance(x, z[:, None, None, :]))[0]

    def evaluate(self, s, z=None, with_z=False):
        x, dx_ds = self.points_jacobian(s)
        with torch.enable_grad():
            x_leaf = x.detach().requires_grad_(True)
            # one copy of z per group: the backward pass of sum_p w_p d_p (w held fixed) gives each
            # point's w_p ∇x d_p and each group's sum_p w_p ∂d_p/∂z; a kinematic field runs its
            # FK once per group, not once per point
            z_leaf = z.detach()[:, None, None, :].expand(*x.shape[:-3], x.shape[-3], 1, z.shape[-1]).contiguous()
            leaves = [x_leaf, z_leaf.requires_grad_(True)] if with_z else [x_leaf]
            d = self.field.distance(x_leaf, z_leaf)
            k, w = self._rows(d.detach())
            grads = torch.autograd.grad((w * d).sum(), leaves)
        jac = -torch.einsum("bgpi,bgpis->bgs", grads[0], dx_ds)
        jac_z = -grads[1].squeeze(-2) if with_z else None
        return ConstraintValue(k, jac, jac_z)
