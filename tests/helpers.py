"""Helpers shared by the tests: the finite-difference Jacobian every Jacobian test checks against,
and small analytic fields with known distances."""

import torch

from redsdf.fields.base import DistanceField


def fd_jacobian(fn, x: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """Central finite differences of ``fn`` in the last dimension of ``x`` ``(..., D)``: ``(*fn(x).shape, D)``.

    For a batched ``fn(x) (B, N)`` of ``x`` ``(B, D)`` that is the Jacobian ``(B, N, D)``; for a
    field ``d(x) (P,)`` of points ``(P, 3)``, the gradient ``(P, 3)``. Use float64 inputs.
    """
    cols = []
    for i in range(x.shape[-1]):
        step = torch.zeros_like(x)
        step[..., i] = h
        cols.append((fn(x + step) - fn(x - step)) / (2 * h))
    return torch.stack(cols, dim=-1)


def stochastic_matrix(n: int, seed: int) -> torch.Tensor:
    """A random row-stochastic ``(n, n)`` float64 transition matrix, skewed so transitions differ."""
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, n, generator=g, dtype=torch.float64) ** 2
    return p / p.sum(1, keepdim=True)


class MovingSphere(DistanceField):
    """A sphere of radius 0.1 whose centre is the configuration: d(x, q) = |x - (q0, q1, 0)| - 0.1."""

    q_dim = 2

    def distance(self, x, q=None):
        centre = torch.cat([q, torch.zeros_like(q[..., :1])], dim=-1)
        return torch.linalg.vector_norm(x - centre, dim=-1) - 0.1
