"""Evaluate a learned field in the precision of its own weights, whatever the caller's dtype.

Controllers such as ATACOM compute in float64 (the slack's gain spans many decades near the
boundary), but a field learned to millimetres gains nothing from float64 weights: float32
distances differ by about 1e-7 m, and the HRI task's human constraint runs about 1.5x faster.
"""

from __future__ import annotations

import torch

from redsdf.fields.base import DistanceField


class NativePrecision(DistanceField):
    """``field`` evaluated in the dtype of its parameters; inputs are cast in, distances cast back.

    The casts are differentiable, so gradients (with respect to ``x`` and ``q``) come back in
    the caller's dtype. A field without parameters is evaluated in the caller's dtype.

    Args:
        field: any :class:`DistanceField`; its ``q_dim``, ``metadata``, ``exact`` and
            ``certified_overestimate`` are passed through.
    """

    def __init__(self, field: DistanceField):
        super().__init__()
        self.field = field
        self.q_dim = field.q_dim
        self.metadata = getattr(field, "metadata", {})
        self.exact = field.exact

    @property
    def certified_overestimate(self) -> float | None:
        """The wrapped field's (a union's is its members' largest, not in any metadata)."""
        return self.field.certified_overestimate

    def distance(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """Signed distance ``(...)`` in m, in ``x``'s dtype, at points ``x`` ``(..., 3)`` (m) and
        configurations ``q`` ``(..., Q)``."""
        dtype = self.compute_dtype or x.dtype
        d = self.field.distance(x.to(dtype), None if q is None else q.to(dtype))
        return d.to(x.dtype)

    def screened_distance(self, x: torch.Tensor, q: torch.Tensor | None = None, cutoff: float = 0.2) -> torch.Tensor:
        """The wrapped field's :meth:`~redsdf.fields.DistanceField.screened_distance`, in ``x``'s dtype."""
        dtype = self.compute_dtype or x.dtype
        return self.field.screened_distance(x.to(dtype), None if q is None else q.to(dtype), cutoff).to(x.dtype)

    def far_bound(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """The wrapped field's :meth:`~redsdf.fields.DistanceField.far_bound`, in ``x``'s dtype."""
        dtype = self.compute_dtype or x.dtype
        return self.field.far_bound(x.to(dtype), None if q is None else q.to(dtype)).to(x.dtype)

    @property
    def has_link_poses(self) -> bool:
        return self.field.has_link_poses

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """The wrapped field's link poses, in its own dtype."""
        return self.field.link_poses(q.to(self.compute_dtype or q.dtype))

    def distance_at_poses(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        dtype = self.compute_dtype or x.dtype
        return self.field.distance_at_poses(x.to(dtype), poses.to(dtype)).to(x.dtype)
