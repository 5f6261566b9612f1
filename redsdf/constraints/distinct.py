"""Evaluate each distinct point of a padded point layout once.

Field constraints take points in a ``(G, P)`` layout: ``P`` slots per group, where a group with
fewer points repeats some of them (:class:`~redsdf.kinematics.RobotPoints` pads each link's
covering spheres with its first sphere). A field evaluated on the whole layout computes each
repeat again: for the Panda's 94 covering spheres, padded to 10 links x 14 slots, a third of
the field's work. :class:`DistinctPoints` maps the layout to its ``M`` distinct points and the
results back onto the slots, so a constraint evaluates its field ``M`` times and gets the same
values and gradients as on every slot. :class:`EverySlot` is the same interface for layouts
without repeats (every slot its own point), at the cost of views only.
"""

from __future__ import annotations

import torch

from redsdf.errors import RedsdfError


class DistinctPoints:
    """The ``M`` distinct points of a ``(G, P)`` slot layout, from the slots' point ids.

    Args:
        point_ids: ``(G, P)`` integers; slots of one group with equal ids must hold the same
            point (e.g. :attr:`~redsdf.kinematics.RobotPoints.index`). Equal ids in different
            groups are different points: each group is evaluated in its own right.

    Attributes:
        take: ``(M,)`` flat slot index ``g * P + p`` of each distinct point (its first slot).
        group: ``(M,)`` the group of each distinct point.
        spread: ``(G, P)`` the distinct point each slot holds.
    """

    def __init__(self, point_ids: torch.Tensor):
        groups, slots = point_ids.shape
        first: dict[tuple[int, int], int] = {}
        take, spread = [], []
        for slot, point in enumerate(point_ids.reshape(-1).tolist()):
            key = (slot // slots, point)
            if key not in first:
                first[key] = len(take)
                take.append(slot)
            spread.append(first[key])
        self.take = torch.tensor(take)
        self.group = self.take // slots
        self.spread = torch.tensor(spread).reshape(groups, slots)

    @property
    def count(self) -> int:
        """M, the number of distinct points."""
        return len(self.take)

    def gather(self, x: torch.Tensor) -> torch.Tensor:
        """The distinct points' entries ``(B, M, ...)`` of per-slot values ``x`` ``(B, G, P, ...)``."""
        if tuple(x.shape[1:3]) != tuple(self.spread.shape):
            raise RedsdfError(f"the points come in {tuple(x.shape[1:3])} groups x slots but point_ids has shape "
                              f"{tuple(self.spread.shape)}: give one id per point slot")
        return x.flatten(1, 2)[:, self.take.to(x.device)]

    def to_slots(self, v: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """Per-point values ``v`` with the ``M`` points at ``dim`` onto the slots: ``M`` becomes ``(G, P)``."""
        return v.index_select(dim, self.spread.reshape(-1).to(v.device)).unflatten(dim, tuple(self.spread.shape))

    def from_slots(self, v: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """Per-slot values ``v`` (``(G, P)`` at ``dim``, ``dim + 1``) summed onto their ``M`` points."""
        flat = v.flatten(dim, dim + 1)
        shape = list(flat.shape)
        shape[dim] = self.count
        return flat.new_zeros(shape).index_add_(dim, self.spread.reshape(-1).to(v.device), flat)

    def group_sum(self, v: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """Per-point values ``v`` (``M`` at ``dim``) summed over each group's points: ``M`` becomes ``G``."""
        shape = list(v.shape)
        shape[dim] = self.spread.shape[0]
        return v.new_zeros(shape).index_add_(dim, self.group.to(v.device), v)


class EverySlot:
    """The layout of :class:`DistinctPoints` when every one of the ``(G, P)`` slots is its own point.

    Args:
        groups, slots: ``G`` and ``P``.
    """

    def __init__(self, groups: int, slots: int):
        self.shape = (groups, slots)
        self.group = torch.arange(groups).repeat_interleave(slots)

    @property
    def count(self) -> int:
        """M = G * P."""
        return self.shape[0] * self.shape[1]

    def gather(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``(B, G, P, ...)`` as ``(B, G * P, ...)`` (a view)."""
        return x.flatten(1, 2)

    def to_slots(self, v: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """``v`` with ``G * P`` entries at ``dim`` as ``(G, P)`` (a view)."""
        return v.unflatten(dim, self.shape)

    def from_slots(self, v: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """``v`` with ``(G, P)`` at ``dim``, ``dim + 1`` as ``G * P`` entries (a view)."""
        return v.flatten(dim, dim + 1)

    def group_sum(self, v: torch.Tensor, dim: int = 1) -> torch.Tensor:
        """``v`` with ``G * P`` entries at ``dim`` summed over each group: ``G`` entries."""
        return v.unflatten(dim, self.shape).sum(dim + 1)


def distinct_points(point_ids: torch.Tensor | None, groups: int) -> DistinctPoints | None:
    """:class:`DistinctPoints` of ``point_ids`` ``(G, P)``, checked to have ``G = groups`` rows (``None``: ``None``)."""
    if point_ids is None:
        return None
    if not isinstance(point_ids, torch.Tensor) or point_ids.ndim != 2 or point_ids.shape[0] != groups \
            or point_ids.is_floating_point():
        shape = tuple(point_ids.shape) if isinstance(point_ids, torch.Tensor) else type(point_ids).__name__
        raise RedsdfError(f"point_ids must be an integer tensor of shape (G, P) with G={groups}, got {shape}: "
                          "pass RobotPoints.index")
    return DistinctPoints(point_ids)
