"""Ready-made constraints: joint limits, user functions, distance fields and primitive obstacles."""

from __future__ import annotations

from typing import Callable, Sequence

import torch

from redsdf.constraints.base import Constraint, ConstraintValue
from redsdf.constraints.field import FieldConstraint
from redsdf.errors import RedsdfError
from redsdf.fields.primitives import Box, Capsule, Plane, Sphere, Vector

StateFn = Callable[..., torch.Tensor]


def _limits(value: Vector, name: str) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=torch.get_default_dtype()).reshape(-1)
    if t.numel() == 0 or not torch.isfinite(t).all():
        raise RedsdfError(f"{name} must be a non-empty list of finite numbers, got {value!r}")
    return t


class JointLimits(Constraint):
    """Box limits ``lower < s[idx] < upper``: ``k = [s[idx] - upper, lower - s[idx]]`` ``(B, 2Q)``.

    Rows ``0..Q-1`` are the upper limits, ``Q..2Q-1`` the lower ones (units of the state:
    radians for revolute joints). The Jacobian is constant and given in closed form.

    Args:
        lower, upper: ``(Q,)`` limits with ``lower < upper``.
        state_dim: ``S``; defaults to ``Q``.
        indices: ``(Q,)`` state entries that are limited; defaults to ``0..Q-1``.
    """

    def __init__(self, lower: Vector, upper: Vector, state_dim: int | None = None,
                 indices: Sequence[int] | None = None):
        lo, hi = _limits(lower, "lower"), _limits(upper, "upper")
        if lo.shape != hi.shape or not (lo < hi).all():
            raise RedsdfError("joint limits need lower and upper of the same length with lower < upper everywhere")
        q = lo.numel()
        idx = torch.arange(q) if indices is None else torch.as_tensor(list(indices), dtype=torch.long)
        s_dim = q if state_dim is None else state_dim
        if idx.numel() != q or idx.min() < 0 or idx.max() >= s_dim:
            raise RedsdfError(f"joint-limit indices must be {q} entries in [0, {s_dim}), got {idx.tolist()}")
        super().__init__(2 * q, s_dim)
        jac = torch.zeros(2 * q, s_dim)
        rows = torch.arange(q)
        jac[rows, idx] = 1.0
        jac[rows + q, idx] = -1.0
        self.register_buffer("lower", lo)
        self.register_buffer("upper", hi)
        self.register_buffer("indices", idx)
        self.register_buffer("jac_const", jac)
        self._contiguous = bool((idx == torch.arange(q)).all())

    def value(self, s, z=None):
        q = s[:, : self.indices.numel()] if self._contiguous else s[:, self.indices]
        return torch.cat([q - self.upper.to(s), self.lower.to(s) - q], dim=-1)

    def evaluate(self, s, z=None, with_z=False):
        return ConstraintValue(self.value(s), self.jac_const.to(s).expand(s.shape[0], -1, -1))

    def curvature(self, s, s_dot, z=None, z_dot=None, step=None):
        return s.new_zeros(s.shape[0], self.dim)


class FunctionConstraint(Constraint):
    """A user function ``fn(s) -> k`` ``(B, N)`` (or ``fn(s, z)`` when ``external_dim > 0``).

    ``fn`` must be written in torch and treat batch rows independently; its Jacobians come
    from autograd (one backward pass per row). Pass ``jacobian_fn(s[, z]) -> (B, N, S)`` for a closed form
    (then ``dk/dz`` is not available and ``external_dim`` must be 0).
    """

    def __init__(self, fn: StateFn, dim: int, state_dim: int, external_dim: int = 0,
                 jacobian_fn: StateFn | None = None):
        if not callable(fn):
            raise RedsdfError("FunctionConstraint needs a callable fn(s) -> (B, N)")
        if jacobian_fn is not None and external_dim:
            raise RedsdfError("a closed-form jacobian_fn is only supported without an external state: drop one of them")
        super().__init__(dim, state_dim, external_dim)
        self.fn = fn
        self.jacobian_fn = jacobian_fn

    def value(self, s, z=None):
        k = self.fn(s, z) if self.external_dim else self.fn(s)
        if not isinstance(k, torch.Tensor) or k.shape != (s.shape[0], self.dim):
            shape = tuple(k.shape) if isinstance(k, torch.Tensor) else type(k).__name__
            raise RedsdfError(f"constraint function returned {shape}, expected (B, N) = ({s.shape[0]}, {self.dim})")
        return k

    def evaluate(self, s, z=None, with_z=False):
        if self.jacobian_fn is None:
            return super().evaluate(s, z, with_z)
        return ConstraintValue(self.value(s), self.jacobian_fn(s))


def sphere_obstacle(center: Vector, radius: float, points: StateFn, margin: float, groups: int,
                    state_dim: int, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) outside a sphere; ``kwargs`` go to :class:`FieldConstraint`."""
    return FieldConstraint(Sphere(center, radius), points, margin, groups, state_dim, **kwargs)


def box_obstacle(center: Vector, half_extents: Vector, points: StateFn, margin: float, groups: int,
                 state_dim: int, rotation: torch.Tensor | None = None, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) outside a (rotated) box; see :class:`~redsdf.fields.Box`."""
    return FieldConstraint(Box(center, half_extents, rotation), points, margin, groups, state_dim, **kwargs)


def capsule_obstacle(a: Vector, b: Vector, radius: float, points: StateFn, margin: float, groups: int,
                     state_dim: int, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) outside the capsule of ``radius`` around segment ``a``-``b``."""
    return FieldConstraint(Capsule(a, b, radius), points, margin, groups, state_dim, **kwargs)


def plane_obstacle(normal: Vector, offset: float, points: StateFn, margin: float, groups: int,
                   state_dim: int, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) on the side of the plane ``n·x = offset`` that ``normal`` points to."""
    return FieldConstraint(Plane(normal, offset), points, margin, groups, state_dim, **kwargs)
