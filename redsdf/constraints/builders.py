"""Ready-made constraints: joint limits, user functions, distance fields and primitive obstacles."""

from __future__ import annotations

from typing import Callable, Sequence

import torch

from redsdf.constraints.base import Constraint, ConstraintValue, batch_jacobians
from redsdf.constraints.distinct import distinct_points
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField, check_points
from redsdf.fields.primitives import Box, Capsule, Plane, Sphere, Vector

StateFn = Callable[..., torch.Tensor]


def check_radii(radii: torch.Tensor | None, groups: int) -> torch.Tensor | None:
    """``radii`` ``(G, P)`` (m) of spheres centred at a constraint's points, checked to have ``G = groups`` rows."""
    if radii is not None and (radii.ndim != 2 or radii.shape[0] != groups):
        raise RedsdfError(f"radii must have shape (G, P) with G={groups}, got {tuple(radii.shape)}")
    return radii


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


class FieldConstraint(Constraint):
    """Distances from points placed by the state to one or more distance fields.

    ``points_fn(s)`` (or ``points_fn(s, z)``) returns points ``(B, G, P, 3)`` in metres in the
    fields' frame, e.g. ``G`` robot links with ``P`` collision points each (``(B, G, 3)`` means
    ``P = 1``). For field ``f`` and group ``g``: ``k[f * G + g] = margin - reduce_p (d_f(x_gp) - r_gp)``,
    so ``N = F * G``, with ``r`` the radii of spheres centred at the points (0 for plain points):
    ``k < 0`` keeps every point of every sphere ``margin`` away. Reductions:

    * ``"min"``: the exact closest point; the Jacobian is that point's, so it jumps when the
      closest point changes.
    * ``"softmin"``: ``-T log sum_p exp(-d_p / T)`` with temperature ``T`` (m). Smooth, and
      never larger than the minimum (by at most ``T log P``), so the constraint is conservative.

    Only the :class:`~redsdf.fields.DistanceField` protocol is used: each field's
    ``distance_and_gradient``; fields that keep the base-class autograd gradient are
    differentiated together in one backward pass. dk/ds follows by the chain rule through the
    points' Jacobian, from ``points_jacobian(s[, z]) -> (x, dx/ds[, dx/dz])`` with shapes
    ``(B, G, P, 3)``, ``(B, G, P, 3, S)``, ``(B, G, P, 3, Z)`` when given, else by autograd
    (one backward pass per point coordinate: give the closed form, e.g. a robot's kinematic
    Jacobian, when there are many points).

    Args:
        field: a distance field, or a sequence of them (one per obstacle).
        points_fn: state -> points, as above.
        margin: safety distance (m): ``k < 0`` means every point is farther than ``margin``.
        groups: ``G``, the number of point groups ``points_fn`` returns.
        state_dim: ``S``.
        reduce: ``"min"`` or ``"softmin"``.
        temperature: soft-min temperature (m).
        external_dim: ``Z`` when ``points_fn`` also takes the external state ``z``.
        points_jacobian: optional closed-form points Jacobian, as above.
        radii: ``(G, P)`` sphere radii (m) at the points, e.g.
            :attr:`~redsdf.envs.points.RobotPoints.radii`; ``None`` for points.
        point_ids: ``(G, P)`` integer ids of the points, e.g.
            :attr:`~redsdf.envs.points.RobotPoints.index`: slots of a group with equal ids
            hold the same point (padding), and the fields are evaluated once per distinct point
            (:mod:`redsdf.constraints.distinct`); ``None`` evaluates every slot.
    """

    def __init__(self, field: DistanceField | Sequence[DistanceField], points_fn: StateFn, margin: float,
                 groups: int, state_dim: int, reduce: str = "min", temperature: float = 0.01,
                 external_dim: int = 0, points_jacobian: StateFn | None = None, radii: torch.Tensor | None = None,
                 point_ids: torch.Tensor | None = None):
        fields = [field] if isinstance(field, DistanceField) else list(field)
        if not fields or not all(isinstance(f, DistanceField) for f in fields):
            raise RedsdfError("FieldConstraint needs a DistanceField or a non-empty list of them")
        if any(f.q_dim for f in fields):
            raise RedsdfError("articulated fields need their configuration: wrap them in a FunctionConstraint")
        if reduce not in ("min", "softmin"):
            raise RedsdfError(f"reduce must be 'min' or 'softmin', got {reduce!r}")
        if not temperature > 0:
            raise RedsdfError(f"soft-min temperature must be positive, got {temperature}")
        if not callable(points_fn):
            raise RedsdfError("FieldConstraint needs a callable points_fn(s) -> (B, G, P, 3)")
        super().__init__(len(fields) * groups, state_dim, external_dim)
        self.radii = check_radii(radii, groups)
        self.distinct = distinct_points(point_ids, groups)
        self.fields = torch.nn.ModuleList(fields)
        self.points_fn = points_fn
        self.points_jacobian = points_jacobian
        self.margin = float(margin)
        self.groups = groups
        self.reduce = reduce
        self.temperature = float(temperature)
        base = DistanceField.distance_and_gradient
        self._joint = [i for i, f in enumerate(fields) if type(f).distance_and_gradient is base]

    def _points(self, s, z):
        x = self.points_fn(s, z) if self.external_dim else self.points_fn(s)
        return self._as_groups(x, s)

    def _as_groups(self, x, s):
        if x.ndim == 3:
            x = x.unsqueeze(2)
        if x.ndim != 4 or x.shape[:2] != (s.shape[0], self.groups) or x.shape[-1] != 3:
            raise RedsdfError(
                f"points_fn returned {tuple(x.shape)}, expected (B, G, P, 3) with B={s.shape[0]}, G={self.groups}"
            )
        return x

    def _distances(self, x: torch.Tensor, grad: bool,
                   cutoff: float | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Distances ``(F, B, G, P)`` (screened beyond ``cutoff``, if given, without ``grad``) and,
        if ``grad``, gradients ``(F, B, G, P, 3)``."""
        if self.distinct is None:
            return self._field_distances(x, grad, cutoff)
        d, g = self._field_distances(self.distinct.gather(x), grad, cutoff)
        return self.distinct.to_slots(d, 2), None if g is None else self.distinct.to_slots(g, 2)

    def _field_distances(self, x: torch.Tensor, grad: bool,
                         cutoff: float | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Distances ``(F, ...)`` of every field at points ``x`` ``(..., 3)`` and, if ``grad``, gradients ``(F, ..., 3)``."""
        check_points(x)
        if not grad:
            return torch.stack([f.distance(x) if cutoff is None else f.screened_distance(x, cutoff=cutoff)
                                for f in self.fields]), None
        d = [None] * len(self.fields)
        g = [None] * len(self.fields)
        if self._joint:
            with torch.enable_grad():
                leaves = [x.detach().requires_grad_(True) for _ in self._joint]
                out = [self.fields[i].distance(leaf) for i, leaf in zip(self._joint, leaves)]
                grads = torch.autograd.grad(torch.stack(out).sum(), leaves)
            for i, di, gi in zip(self._joint, out, grads):
                d[i], g[i] = di.detach(), gi
        for i, f in enumerate(self.fields):
            if d[i] is None:
                d[i], g[i] = f.distance_and_gradient(x)
        return torch.stack(d), torch.stack(g)

    def _reduce(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reduced clearances ``(F, B, G)`` of distances ``(F, B, G, P)`` and the weights ``(F, B, G, P)`` of each point."""
        if self.radii is not None:
            d = d - self.radii.to(d)
        if d.shape[-1] == 1:
            return d[..., 0], torch.ones_like(d)
        if self.reduce == "min":
            dmin, arg = d.min(dim=-1)
            return dmin, torch.zeros_like(d).scatter_(-1, arg.unsqueeze(-1), 1.0)
        scaled = -d / self.temperature
        return -self.temperature * torch.logsumexp(scaled, dim=-1), torch.softmax(scaled, dim=-1)

    def _rows(self, dred: torch.Tensor) -> torch.Tensor:
        return self.margin - dred.movedim(0, 1).reshape(dred.shape[1], -1)

    def value(self, s, z=None):
        return self.screened_value(s, z, cutoff=None)

    def screened_value(self, s, z=None, cutoff=0.2):
        d, _ = self._distances(self._points(s, z), grad=False, cutoff=cutoff)
        return self._rows(self._reduce(d)[0])

    def _points_and_jacobians(self, s, z, with_z):
        use_z = with_z and self.external_dim > 0
        if self.points_jacobian is not None:
            out = self.points_jacobian(s, z) if self.external_dim else self.points_jacobian(s)
            x = self._as_groups(out[0], s)
            jac = out[1].reshape(*x.shape, self.state_dim)
            jac_z = out[2].reshape(*x.shape, self.external_dim) if use_z else None
            return x, jac, jac_z

        x, jacs = batch_jacobians(self._points, s, z, use_z)
        return x, jacs[0], jacs[1] if use_z else None

    def evaluate(self, s, z=None, with_z=False):
        x, dx_ds, dx_dz = self._points_and_jacobians(s, z, with_z)
        d, grad = self._distances(x, grad=True)
        dred, w = self._reduce(d)
        # dk/ds = -sum_p w_p (grad d_p)^T dx_p/ds per field and group, as (B, G) batched products
        b, g, p = x.shape[:3]
        wg = (-w.unsqueeze(-1) * grad).permute(1, 2, 0, 3, 4).reshape(b, g, -1, p * 3)  # (B, G, F, 3P)
        jac = self._chain(wg, dx_ds)
        jac_z = None if dx_dz is None else self._chain(wg, dx_dz)
        return ConstraintValue(self._rows(dred), jac, jac_z)

    def _chain(self, wg: torch.Tensor, dx: torch.Tensor) -> torch.Tensor:
        """``wg @ dx`` over (B, G), rows reordered field-major: ``(B, F * G, D)``."""
        b, g = dx.shape[:2]
        prod = wg @ dx.reshape(b, g, -1, dx.shape[-1])  # (B, G, F, D)
        return prod.transpose(1, 2).reshape(b, self.dim, dx.shape[-1])


def sphere_obstacle(center: Vector, radius: float, points_fn: StateFn, margin: float, groups: int,
                    state_dim: int, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) outside a sphere; ``kwargs`` go to :class:`FieldConstraint`."""
    return FieldConstraint(Sphere(center, radius), points_fn, margin, groups, state_dim, **kwargs)


def box_obstacle(center: Vector, half_extents: Vector, points_fn: StateFn, margin: float, groups: int,
                 state_dim: int, rotation: torch.Tensor | None = None, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) outside a (rotated) box; see :class:`~redsdf.fields.Box`."""
    return FieldConstraint(Box(center, half_extents, rotation), points_fn, margin, groups, state_dim, **kwargs)


def capsule_obstacle(a: Vector, b: Vector, radius: float, points_fn: StateFn, margin: float, groups: int,
                     state_dim: int, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) outside the capsule of ``radius`` around segment ``a``-``b``."""
    return FieldConstraint(Capsule(a, b, radius), points_fn, margin, groups, state_dim, **kwargs)


def plane_obstacle(normal: Vector, offset: float, points_fn: StateFn, margin: float, groups: int,
                   state_dim: int, **kwargs) -> FieldConstraint:
    """Keep the points ``margin`` (m) on the side of the plane ``n·x = offset`` that ``normal`` points to."""
    return FieldConstraint(Plane(normal, offset), points_fn, margin, groups, state_dim, **kwargs)
