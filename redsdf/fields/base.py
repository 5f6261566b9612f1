"""The distance-field protocol shared by every field in redsdf.

A field maps points ``x`` of shape ``(..., 3)`` in metres (and, for articulated objects, a
configuration ``q`` of shape ``(..., Q)`` that broadcasts against the leading dimensions of
``x``) to signed distances of shape ``(...)`` in metres: positive outside, negative inside.

Dtypes at the public entry points (``forward`` and ``distance_and_gradient``): a learned field
computes in the dtype of its parameters, a field without parameters (an analytic primitive) in
the dtype of the points, so a float64 or float16 query never meets float32 weights. Floating
points get distances (and gradients) back in their own dtype. Integer points are converted to
that compute dtype (``torch.get_default_dtype()`` for a field without parameters), never
truncated, and their answers come back in it. Boolean and complex points are refused.
"""

from __future__ import annotations

from typing import Iterable

import torch
from torch import nn

from redsdf._checks import value_checks_enabled
from redsdf.errors import RedsdfError


def check_points(x: torch.Tensor, q: torch.Tensor | None = None, q_dim: int = 0) -> None:
    """Raise :class:`RedsdfError` if ``x`` (or ``q``) has the wrong shape or is not finite
    (the finiteness check is skipped inside :func:`redsdf._checks.inputs_checked`)."""
    if not isinstance(x, torch.Tensor):
        raise RedsdfError(f"points must be a torch.Tensor of shape (..., 3), got {type(x).__name__}")
    for name, t in (("points", x), ("configuration q", q)):
        if isinstance(t, torch.Tensor) and (t.dtype == torch.bool or t.is_complex()):
            raise RedsdfError(f"{name} must be real numbers, got dtype {t.dtype}: convert them to float")
    if x.ndim == 0 or x.shape[-1] != 3:
        raise RedsdfError(f"points must have shape (..., 3), got {tuple(x.shape)}: put x, y, z in the last dimension")
    if value_checks_enabled() and not torch.isfinite(x).all():
        raise RedsdfError("points contain NaN or inf: filter them out before querying the field")
    if q_dim == 0:
        if q is not None and q.numel() > 0:
            raise RedsdfError("this field is not articulated: call it without a configuration q")
        return
    if q is None:
        raise RedsdfError(f"this field is articulated with {q_dim} joints: pass q of shape (..., {q_dim})")
    if q.ndim == 0 or q.shape[-1] != q_dim:
        raise RedsdfError(f"q must have shape (..., {q_dim}), got {tuple(q.shape)}")
    if value_checks_enabled() and not torch.isfinite(q).all():
        raise RedsdfError("configuration q contains NaN or inf: check the joint values")


class DistanceField(nn.Module):
    """Base class of all fields: ``forward(x, q=None) -> d`` plus its spatial gradient.

    Subclasses implement :meth:`distance`; the base class validates the input in
    :meth:`forward` and derives :meth:`distance_and_gradient` by autograd. Subclasses with a
    closed-form gradient may override it.
    """

    #: number of configuration variables; 0 for a rigid object
    q_dim: int = 0
    #: whether the field is the object's exact signed distance (analytic primitives), which
    #: overestimates nowhere; a learned field's overestimate is measured (``redsdf eval --certify``)
    exact: bool = False

    @property
    def certified_overestimate(self) -> float | None:
        """How far (m) the field may read above the true distance where a margin acts: 0 for an
        exact field, else the ``"certified"`` entry of its file's metadata (the 99.99th
        percentile over the near and mid shells, :mod:`redsdf.evaluation.certify`), None for a
        field never certified."""
        if self.exact:
            return 0.0
        cert = (getattr(self, "metadata", None) or {}).get("certified")
        return None if cert is None else float(cert["overestimate_m"])

    @property
    def compute_dtype(self) -> torch.dtype | None:
        """The dtype the field computes in: its first floating parameter's (None: the caller's)."""
        return next((p.dtype for p in self.parameters() if p.is_floating_point()), None)

    def checked_query(self, x: torch.Tensor, q: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor | None, torch.dtype]:
        """Check ``x`` (..., 3) and ``q`` (..., Q) (:func:`check_points`) and return them in the field's
        compute dtype, with the dtype its answers go back in (see the module docstring)."""
        check_points(x, q, self.q_dim)
        native = self.compute_dtype
        answer = x.dtype if x.is_floating_point() else (native or torch.get_default_dtype())
        dtype = native or answer
        return x.to(dtype), None if q is None else q.to(dtype), answer

    @property
    def has_link_poses(self) -> bool:
        """Whether the field depends on q only through its links' poses (kinematic fields): then
        ``distance(x, q) = distance_at_poses(x, link_poses(q))``, and one forward kinematics can
        serve many points whose q is the same."""
        return False

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """World-to-link transforms ``(..., L, 3, 4)`` at configurations ``q`` ``(..., Q)`` (kinematic fields)."""
        raise RedsdfError(f"{type(self).__name__} has no link poses: only kinematic fields (has_link_poses) do")

    def distance_at_poses(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Signed distance ``(...)`` (m) at points ``x`` ``(..., 3)`` given :meth:`link_poses` ``(..., L, 3, 4)``."""
        raise RedsdfError(f"{type(self).__name__} has no link poses: only kinematic fields (has_link_poses) do")

    def distance(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """Signed distance ``(...)`` in metres at points ``x`` ``(..., 3)``; no input checks."""
        raise NotImplementedError

    def screened_distance(self, x: torch.Tensor, q: torch.Tensor | None = None, cutoff: float = 0.2) -> torch.Tensor:
        """Signed distance ``(...)`` (m) for clearance checks, exact where it is at most ``cutoff`` (m).

        Fields with a cheap far-field lower bound (a learned ReDSDF's box or link boxes) run
        their network only where that bound is at most ``cutoff`` and return a lower bound
        beyond ``cutoff`` elsewhere; the base class is exact everywhere."""
        return self.distance(x, q)

    def far_bound(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """A cheap lower bound ``(...)`` (m) of :meth:`screened_distance` that equals it wherever it
        exceeds the cutoff: where every point's bound does, a screened check needs nothing more.
        Fields that override :meth:`screened_distance` override this too; here both are exact."""
        return self.distance(x, q)

    def forward(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """Signed distance ``(...)`` in metres at points ``x`` ``(..., 3)`` (configuration ``q`` ``(..., Q)``)."""
        x, q, answer = self.checked_query(x, q)
        return self.distance(x, q).to(answer)

    def distance_and_gradient(
        self, x: torch.Tensor, q: torch.Tensor | None = None, create_graph: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``(d, grad)``: distances ``(...)`` and their gradient w.r.t. ``x``, ``(..., 3)``, in the
        dtype the module docstring gives.

        ``create_graph=True`` keeps the graph of the gradient so a loss on it can be
        back-propagated (used in training). Works under ``torch.no_grad()`` too.
        """
        x_in, q, answer = self.checked_query(x, q)
        with torch.enable_grad():
            keep = x.requires_grad and create_graph and x.dtype == answer
            x_req = x if keep else x.detach().to(answer).requires_grad_(True)
            d = self.distance(x_req.to(x_in.dtype), q).to(answer)
            (grad,) = torch.autograd.grad(d.sum(), x_req, create_graph=create_graph)
        if not create_graph:
            d = d.detach()
        return d, grad


def largest_certified_overestimate(fields: Iterable[DistanceField]) -> float | None:
    """The largest :attr:`DistanceField.certified_overestimate` (m) of ``fields``, None if any has none."""
    values = [f.certified_overestimate for f in fields]
    return None if any(v is None for v in values) else max(values)


def required_certified_overestimate(fields: Iterable[DistanceField], role: str) -> float:
    """:func:`largest_certified_overestimate`, refusing uncertified fields: nobody knows how far
    such a field may read too far, so no margin sized on it can be said to hold. ``role`` names
    the fields in the error."""
    value = largest_certified_overestimate(fields)
    if value is None:
        raise RedsdfError(f"{role} has no certified overestimate (no certificate in its file), so no margin can be "
                          "sized on it: certify the file first (redsdf.evaluation.certify, or `redsdf eval` with "
                          "its certify option; docs/fields.md, 'Certified margins'), or give the margin in metres")
    return value
