"""One distance constraint for every field: points placed by the state, kept a margin from the fields.

For points ``x_gp`` ``(B, G, P, 3)`` placed by the state (``G`` groups, e.g. robot links, of
``P`` points or sphere centres with radii ``r_gp``) and fields ``d_f``::

    k[f * G + g] = margin - reduce_p (d_f(x_gp, q) - r_gp)              (B, F * G)

``k < 0`` keeps every point of every sphere ``margin`` away from every field. A rigid field
has no configuration ``q``; its points may depend on an external state ``z`` (e.g. a point
relative to a moving obstacle). An articulated field ``d(x, q)`` (a human, a robot) takes its
configuration from the external state, ``q = z[:Q]``, so ATACOM gets ``dk/dz`` for its drift
term ``J_z ż`` from the same backward pass as ``dk/ds``.

Look-ahead (articulated fields): with ``τ > 0`` each group also keeps the margin from where
the body will be ``τ`` seconds on at its present speed (speed-and-separation monitoring, as
in ISO/TS 15066). To first order ``d(x, q + τ q̇) = d - τ r`` with ``r = -Σ_p w_p ∂d_p/∂q · q̇``
the rate (m/s) at which the body closes on the group, so the union of "now" and "in τ" is
``k + τ max(r, 0)``. The external state is then ``[q, q̇]``, and its rate (the body's
acceleration) enters ATACOM's drift term.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
from torch import nn

from redsdf.constraints.base import Constraint, ConstraintValue, batch_jacobians
from redsdf.constraints.distinct import DistinctPoints, EverySlot, distinct_points
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField, check_points, required_certified_overestimate

PointsFn = Callable[..., torch.Tensor]
PointsJacobian = Callable[..., tuple[torch.Tensor, ...]]
REDUCTIONS = ("min", "softmin")


def check_radii(radii: torch.Tensor | None, groups: int) -> torch.Tensor | None:
    """``radii`` ``(G, P)`` (m) of spheres centred at a constraint's points, checked to have ``G = groups`` rows."""
    if radii is not None and (not isinstance(radii, torch.Tensor) or radii.ndim != 2 or radii.shape[0] != groups):
        shape = tuple(radii.shape) if isinstance(radii, torch.Tensor) else type(radii).__name__
        raise RedsdfError(f"radii must be a tensor of shape (G, P) with G={groups}, got {shape}")
    return radii


def _is_number(value) -> bool:
    """Whether ``value`` is a finite real number (an infinite margin or temperature makes every state unsafe)."""
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


class FieldConstraint(Constraint):
    """Keep points placed by the state ``margin`` (m) away from one or more distance fields; see the module docstring.

    Reductions over each group's points:

    * ``"min"``: the exact closest point; its Jacobian jumps when the closest point changes.
    * ``"softmin"``: ``-T log Σ_p exp(-d_p / T)`` with temperature ``T`` (m); smooth, and below the
      minimum by at most ``T log P``, so the constraint is conservative.

    Jacobians: ``dk/ds = -Σ_p w_p ∇d_p · dx_p/ds`` (``w`` the reduction's weights), through the
    points' Jacobian from ``points_jacobian`` when given (e.g. a robot's kinematic Jacobian),
    else by autograd of ``points`` (one backward pass per point coordinate). Fields with a
    closed-form gradient (:meth:`~redsdf.fields.DistanceField.distance_and_gradient` overridden,
    e.g. the primitives) use it; the others, and articulated fields (which need ``∂d/∂q``), are
    differentiated together by one backward pass of the weighted sum.

    Args:
        field: a :class:`~redsdf.fields.DistanceField` or a sequence of rigid ones (one per
            obstacle, ``F`` of them); an articulated field (``q_dim > 0``) stands alone.
        points: ``s (B, S) -> x (B, G, P, 3)`` (m, in the fields' frame; ``(B, G, 3)`` means
            ``P = 1``), or ``(s, z) -> x`` when ``external_dim > 0``.
        margin: safety distance (m), at least 0; ``"certified"``: the largest of the fields'
            :attr:`~redsdf.fields.DistanceField.certified_overestimate` (a clearance on top is
            ``clearance + field.certified_overestimate``).
        groups: ``G``.
        state_dim: ``S``.
        reduce: ``"min"`` or ``"softmin"``.
        temperature: soft-min temperature ``T`` (m).
        external_dim: ``Z`` when a rigid field's points also take the external state ``z``; an
            articulated field's external state is its configuration (``Q``, or ``2 Q`` with
            look-ahead), so leave it 0 there.
        points_jacobian: the closed form of ``points`` with its Jacobians:
            ``s -> (x, dx/ds (B, G, P, 3, S))``, or ``(s, z) -> (x, dx/ds, dx/dz (B, G, P, 3, Z))``.
        radii: ``(G, P)`` sphere radii (m) at the points (e.g.
            :attr:`~redsdf.kinematics.RobotPoints.radii`); ``None`` for points.
        point_ids: ``(G, P)`` integer ids (e.g. :attr:`~redsdf.kinematics.RobotPoints.index`): slots
            of a group with equal ids hold the same point, and the fields are evaluated once per
            distinct point (:mod:`redsdf.constraints.distinct`); ``None``: every slot.
        look_ahead: ``τ`` (s) for an articulated field, 0 for none. With ``τ > 0``, ``dk/dq̇`` is
            exact, and ``dk/ds``, ``dk/dq`` leave out the look-ahead term's own change (second
            derivatives of ``d``): they are those of the present distance.
        screen_beyond: rigid fields only, ``None`` (exact, the default) or a distance (m) above
            ``margin``: the fields run only at points whose far-field bound
            (:meth:`~redsdf.fields.DistanceField.far_bound`, a learned ReDSDF's box prior) is at
            most this, and the bound's value and gradient stand in elsewhere
            (:meth:`~redsdf.fields.DistanceField.screened_distance`). Far from the object the learned
            field tends to its prior, so the rows jump there by the field's own ``|d - g|`` (under
            1 mm at 0.2 m for ``builtin:table``), where the slack's gain makes them inactive. A
            batch of many states, most of whose points are far, then evaluates the network on
            the few near ones (the vector tasks). Under ``torch.compile`` (ATACOM's ``compile=True``)
            :meth:`evaluate` is exact instead: the screen's variable sizes would break its graph.
    """

    def __init__(self, field: DistanceField | Sequence[DistanceField], points: PointsFn, margin: float | str,
                 groups: int, state_dim: int, reduce: str = "min", temperature: float = 0.01,
                 external_dim: int = 0, points_jacobian: PointsJacobian | None = None,
                 radii: torch.Tensor | None = None, point_ids: torch.Tensor | None = None,
                 look_ahead: float = 0.0, screen_beyond: float | None = None):
        fields = [field] if isinstance(field, DistanceField) else list(field)
        if not fields or not all(isinstance(f, DistanceField) for f in fields):
            raise RedsdfError("FieldConstraint needs a DistanceField or a non-empty list of them")
        articulated = any(f.q_dim for f in fields)
        if articulated and len(fields) > 1:
            raise RedsdfError("an articulated field takes the external state as its configuration: "
                              "give it a FieldConstraint of its own")
        if articulated and external_dim:
            raise RedsdfError("an articulated field's external state is its configuration: leave external_dim at 0 "
                              "(its points take the state s only)")
        if look_ahead and not articulated:
            raise RedsdfError("look_ahead needs an articulated field (it predicts the body's configuration)")
        if reduce not in REDUCTIONS:
            raise RedsdfError(f"reduce must be 'min' or 'softmin', got {reduce!r}")
        if isinstance(margin, str) and margin == "certified":
            margin = required_certified_overestimate(fields, "margin='certified': a field here")
        for name, value, positive in (("temperature", temperature, True), ("margin", margin, False),
                                      ("look_ahead", look_ahead, False)):
            if not _is_number(value) or not (float(value) > 0 if positive else float(value) >= 0):
                raise RedsdfError(f"FieldConstraint {name} must be a number {'> 0' if positive else '>= 0'}, "
                                  f"got {value!r}")
        if not callable(points):
            raise RedsdfError("FieldConstraint needs a callable points(s) -> (B, G, P, 3)")
        if screen_beyond is not None:
            if articulated:
                raise RedsdfError("screen_beyond is for rigid fields: leave it None for an articulated field")
            if not _is_number(screen_beyond) or not float(screen_beyond) > float(margin):
                raise RedsdfError(f"screen_beyond must be None or a distance (m) above the margin {float(margin)}, "
                                  f"got {screen_beyond!r}")
        q_dim = fields[0].q_dim if articulated else 0
        super().__init__(len(fields) * groups, state_dim, q_dim * (2 if look_ahead > 0 else 1) or external_dim)
        self.fields = nn.ModuleList(fields)
        self.points = points
        self.points_jacobian = points_jacobian
        self.margin = float(margin)
        self.groups = groups
        self.reduce = reduce
        self.temperature = float(temperature)
        self.look_ahead = float(look_ahead)
        self.screen_beyond = None if screen_beyond is None else float(screen_beyond)
        self.q_dim = q_dim
        self.radii = check_radii(radii, groups)
        self.distinct = distinct_points(point_ids, groups)
        base = DistanceField.distance_and_gradient
        self._closed_form = [not articulated and type(f).distance_and_gradient is not base for f in fields]

    @property
    def points_take_z(self) -> bool:
        """Whether the points depend on the external state (rigid fields with ``external_dim > 0``)."""
        return self.external_dim > 0 and not self.q_dim

    # -- points --------------------------------------------------------------------------
    def _points(self, s: torch.Tensor, z: torch.Tensor | None) -> torch.Tensor:
        return self._as_groups(self.points(s, z) if self.points_take_z else self.points(s), s)

    def _as_groups(self, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        if x.ndim == 3:
            x = x.unsqueeze(2)
        if x.ndim != 4 or x.shape[:2] != (s.shape[0], self.groups) or x.shape[-1] != 3:
            raise RedsdfError(
                f"points returned {tuple(x.shape)}, expected (B, G, P, 3) with B={s.shape[0]}, G={self.groups}"
            )
        return x

    def _points_and_jacobians(self, s: torch.Tensor, z: torch.Tensor | None,
                              with_z: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Points ``(B, G, P, 3)``, ``dx/ds`` ``(B, G, P, 3, S)`` and, if ``with_z``, ``dx/dz``."""
        if self.points_jacobian is None:
            x, jacs = batch_jacobians(self._points, s, z, with_z)
            return x, jacs[0], jacs[1] if with_z else None
        out = self.points_jacobian(s, z) if self.points_take_z else self.points_jacobian(s)
        x = self._as_groups(out[0], s)
        jac_z = out[2].reshape(*x.shape, self.external_dim) if with_z else None
        return x, out[1].reshape(*x.shape, self.state_dim), jac_z

    def _layout(self, x: torch.Tensor) -> DistinctPoints | EverySlot:
        """The distinct points of ``x``'s ``(G, P)`` slots: from ``point_ids``, else every slot."""
        return self.distinct if self.distinct is not None else EverySlot(self.groups, x.shape[2])

    # -- distances -----------------------------------------------------------------------
    def _field_distance(self, f: DistanceField, x: torch.Tensor, config: torch.Tensor | None,
                        layout: DistinctPoints | EverySlot) -> torch.Tensor:
        """Distances ``(B, M)`` at the distinct points ``x`` ``(B, M, 3)``; ``config`` ``(B, G, Q)`` is
        each group's configuration (articulated fields), and a kinematic field poses its links once per group."""
        if config is None:
            if self.screen_beyond is None or torch.compiler.is_compiling():  # compiled graphs need fixed shapes
                return f.distance(x)
            return f.screened_distance(x, cutoff=self.screen_beyond)
        group = layout.group.to(x.device)
        if f.has_link_poses:
            return f.distance_at_poses(x, f.link_poses(config)[:, group])
        return f.distance(x, config[:, group])

    def _reduce(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Clearances ``(F, B, G)`` of distances ``(F, B, G, P)`` and each point's weight ``(F, B, G, P)``."""
        if self.radii is not None:
            d = d - self.radii.to(d)
        if d.shape[-1] == 1:
            return d[..., 0], torch.ones_like(d)
        if self.reduce == "min":
            dmin, arg = d.min(dim=-1)
            return dmin, torch.zeros_like(d).scatter_(-1, arg.unsqueeze(-1), 1.0)
        scaled = -d / self.temperature
        return -self.temperature * torch.logsumexp(scaled, dim=-1), torch.softmax(scaled, dim=-1)

    def _rows(self, clearance: torch.Tensor) -> torch.Tensor:
        """Rows ``(B, F * G)``, field-major, of clearances ``(F, B, G)``."""
        return self.margin - clearance.movedim(0, 1).reshape(clearance.shape[1], -1)

    def value(self, s, z=None):
        return self.screened_value(s, z, cutoff=self.screen_beyond)

    def screened_value(self, s, z=None, cutoff=0.2):
        """:meth:`value`, the fields screened beyond ``cutoff`` (m; ``None``: exact) by their far-field
        bounds; exact with look-ahead (the closing speed needs the field's gradient)."""
        if self.look_ahead > 0:
            return self.evaluate(s, z).k
        x = self._points(s, z)
        layout = self._layout(x)
        xd = layout.gather(x)
        check_points(xd)
        q = None if not self.q_dim else z[:, None, : self.q_dim]  # (B, 1, Q), shared by the points
        d = torch.stack([f.distance(xd, q) if cutoff is None else f.screened_distance(xd, q, cutoff)
                         for f in self.fields])
        return self._rows(self._reduce(layout.to_slots(d, 2))[0])

    def far_value(self, s, z=None, cutoff=0.2):
        """:meth:`screened_value`'s rows from the fields' far-field bounds alone, exact for the states
        whose every point's bound exceeds ``cutoff`` (m); with look-ahead, the exact rows."""
        if self.look_ahead > 0:
            return super().far_value(s, z, cutoff)
        x = self._points(s, z)
        layout = self._layout(x)
        xd = layout.gather(x)
        check_points(xd)
        q = None if not self.q_dim else z[:, None, : self.q_dim]
        d = torch.stack([f.far_bound(xd, q) for f in self.fields])  # (F, B, M)
        exact = (d > cutoff).all(-1).all(0)
        return self._rows(self._reduce(layout.to_slots(d, 2))[0]), exact

    def _clearances_and_gradients(self, xd: torch.Tensor, config: torch.Tensor | None, need_q: bool,
                                  layout: DistinctPoints | EverySlot):
        """Clearances ``(F, B, G)``, the weighted point gradients ``Σ_slots w ∇x d`` ``(F, B, M, 3)`` at
        the distinct points ``xd`` ``(B, M, 3)``, and, if ``need_q``, each group's ``Σ_p w_p ∂d_p/∂q``
        ``(B, G, Q)`` at the configuration ``config`` ``(B, Q)``."""
        check_points(xd)
        with torch.enable_grad():
            q_leaf = None
            if config is not None:  # one copy per group: its backward pass gives the group's Σ_p w_p ∂d_p/∂q
                q_leaf = config.detach()[:, None, :].expand(-1, self.groups, -1).contiguous().requires_grad_(need_q)
            x_leaves: dict[int, torch.Tensor] = {}
            closed: dict[int, torch.Tensor] = {}
            parts = []
            for i, f in enumerate(self.fields):
                if self._closed_form[i]:
                    d_i, closed[i] = f.distance_and_gradient(xd)
                else:
                    x_leaves[i] = xd.detach().requires_grad_(True)
                    d_i = self._field_distance(f, x_leaves[i], q_leaf, layout)
                parts.append(d_i)
            d = layout.to_slots(torch.stack(parts), 2)  # (F, B, G, P)
            clearance, w = self._reduce(d.detach())
            leaves = list(x_leaves.values()) + ([q_leaf] if need_q else [])
            grads = torch.autograd.grad((w * d).sum(), leaves) if leaves else ()
        w_points = layout.from_slots(w, 2)  # (F, B, M)
        by_leaf = dict(zip(x_leaves, grads))
        grad_x = torch.stack([by_leaf[i] if i in by_leaf else w_points[i].unsqueeze(-1) * closed[i]
                              for i in range(len(self.fields))])
        return clearance, grad_x, grads[-1] if need_q else None

    def _chain(self, grad_x: torch.Tensor, dx: torch.Tensor, layout: DistinctPoints | EverySlot) -> torch.Tensor:
        """``-Σ_p w_p ∇d_p · dx_p`` per field and group, from ``grad_x`` ``(F, B, M, 3)`` and the distinct
        points' Jacobian ``dx`` ``(B, M, 3, D)``: ``(B, F * G, D)``, field-major."""
        per_point = -torch.einsum("fbmi,bmid->fbmd", grad_x, dx)
        rows = layout.group_sum(per_point, 2)  # (F, B, G, D)
        return rows.movedim(0, 1).reshape(dx.shape[0], self.dim, dx.shape[-1])

    def evaluate(self, s, z=None, with_z=False):
        points_z = with_z and self.points_take_z
        x, dx_ds, dx_dz = self._points_and_jacobians(s, z, points_z)
        layout = self._layout(x)
        config = z[:, : self.q_dim] if self.q_dim else None
        need_q = config is not None and (with_z or self.look_ahead > 0)
        clearance, grad_x, grad_q = self._clearances_and_gradients(layout.gather(x), config, need_q, layout)
        k = self._rows(clearance)
        jac = self._chain(grad_x, layout.gather(dx_ds), layout)
        if not self.q_dim:
            return ConstraintValue(k, jac, self._chain(grad_x, layout.gather(dx_dz), layout) if points_z else None)
        if self.look_ahead == 0:
            return ConstraintValue(k, jac, -grad_q if with_z else None)
        closing = -(grad_q * z[:, None, self.q_dim:]).sum(-1)  # r (B, G), m/s
        k = k + self.look_ahead * closing.clamp_min(0.0)
        if not with_z:
            return ConstraintValue(k, jac)
        approaching = (closing > 0).to(grad_q.dtype).unsqueeze(-1)
        return ConstraintValue(k, jac, torch.cat([-grad_q, -self.look_ahead * approaching * grad_q], dim=-1))
