"""Shared helpers for the constraint tests."""

import pytest
import torch


def fd_jacobian(fn, x: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """Central finite-difference Jacobian of a batched ``fn(x) (B, N)`` at ``x`` ``(B, D)``: ``(B, N, D)``."""
    cols = []
    for i in range(x.shape[1]):
        step = torch.zeros_like(x)
        step[:, i] = h
        cols.append((fn(x + step) - fn(x - step)) / (2 * h))
    return torch.stack(cols, dim=-1)


@pytest.fixture
def fd():
    return fd_jacobian
