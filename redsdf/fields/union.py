"""The union of rigid distance fields: ``d = min_i d_i``.

Outside every member the minimum of exact signed distances is the exact distance to the union;
inside, it is a bound (the union's depth is the largest member's, not the smallest). The
gradient is the nearest member's, in closed form where the members have one.
"""

from __future__ import annotations

from typing import Sequence

import torch

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField, check_points, largest_certified_overestimate


class FieldUnion(DistanceField):
    """The union of rigid fields: ``d = min_i d_i`` (exact outside for exact members), closed-form gradient.

    Args:
        fields: the members, rigid :class:`DistanceField` objects in one frame (m).
    """

    def __init__(self, fields: Sequence[DistanceField]):
        super().__init__()
        if not fields or any(not isinstance(f, DistanceField) or f.q_dim for f in fields):
            raise RedsdfError("FieldUnion needs a non-empty list of rigid (not articulated) DistanceField objects")
        self.members = torch.nn.ModuleList(fields)

    @property
    def certified_overestimate(self) -> float | None:
        """The largest of the members' certified overestimates (m), None if any member has none."""
        return largest_certified_overestimate(self.members)

    def distance(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """Distances ``(...)`` (m) at points ``x`` ``(..., 3)``: the smallest member's."""
        return torch.stack([f.distance(x) for f in self.members]).amin(dim=0)

    def distance_and_gradient(self, x: torch.Tensor, q: torch.Tensor | None = None,
                              create_graph: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Distances ``(...)`` and gradients ``(..., 3)``: the nearest member's value and gradient."""
        if create_graph:
            return super().distance_and_gradient(x, q, create_graph=True)
        check_points(x, q, self.q_dim)
        parts = [f.distance_and_gradient(x) for f in self.members]
        d = torch.stack([p[0] for p in parts])  # (F, ...)
        grad = torch.stack([p[1] for p in parts])  # (F, ..., 3)
        best = d.argmin(dim=0, keepdim=True)
        return d.gather(0, best)[0], grad.gather(0, best.unsqueeze(-1).expand(1, *grad.shape[1:]))[0]
