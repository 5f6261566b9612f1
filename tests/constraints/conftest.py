"""Shared helpers for the constraint tests; they run on one torch thread to leave the machine free."""

import pytest
import torch


@pytest.fixture(autouse=True)
def one_thread():
    """Run each constraint test on one torch thread and restore the previous setting after it."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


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
