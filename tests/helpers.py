"""Helpers shared by the tests: the finite-difference Jacobian every Jacobian test checks against,
and small analytic fields with known distances."""

import torch

from redsdf.fields.base import DistanceField


def fd_jacobian(fn, x: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """Central finite-difference Jacobian of a batched ``fn(x) (B, ...)`` at ``x`` ``(B, D)``: ``(B, ..., D)``."""
    cols = []
    for i in range(x.shape[1]):
        step = torch.zeros_like(x)
        step[:, i] = h
        cols.append((fn(x + step) - fn(x - step)) / (2 * h))
    return torch.stack(cols, dim=-1)


class MovingSphere(DistanceField):
    """A sphere of radius 0.1 whose centre is the configuration: d(x, q) = |x - (q0, q1, 0)| - 0.1."""

    q_dim = 2

    def distance(self, x, q=None):
        centre = torch.cat([q, torch.zeros_like(q[..., :1])], dim=-1)
        return torch.linalg.vector_norm(x - centre, dim=-1) - 0.1
