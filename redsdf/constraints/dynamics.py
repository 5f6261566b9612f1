"""Control-affine dynamics ``ṡ = f(s) + G(s) u`` (first order) or ``q̈ = f(s) + G(s) u`` (second order)."""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from redsdf.errors import RedsdfError

StateFn = Callable[[torch.Tensor], torch.Tensor]


class ControlAffine(nn.Module):
    """Control-affine system, batched over the leading dimension.

    First order (``order=1``): state ``s`` ``(B, S)``, ``ṡ = f(s) + G(s) u`` with
    ``f(s)`` ``(B, S)`` and ``G(s)`` ``(B, S, U)``.

    Second order (``order=2``): ``s = [q, q̇]`` ``(B, 2Q)``, ``q̈ = f(s) + G(s) u`` with
    ``f(s)`` ``(B, Q)`` and ``G(s)`` ``(B, Q, U)``; constraints are functions of ``q``.

    ``f=None`` means no drift; ``G=None`` means the identity (``U`` equals the driven
    dimension). Both cases skip the corresponding products in ATACOM.

    Args:
        f: drift, or ``None``.
        G: input matrix, or ``None``.
        state_dim: ``S`` (``2Q`` for second order).
        control_dim: ``U``.
        order: 1 or 2.
    """

    def __init__(self, f: StateFn | None, G: StateFn | None, state_dim: int, control_dim: int, order: int = 1):
        super().__init__()
        if order not in (1, 2):
            raise RedsdfError(f"dynamics order must be 1 or 2, got {order!r}")
        if not isinstance(state_dim, int) or state_dim < 1 or (order == 2 and state_dim % 2):
            raise RedsdfError(f"state_dim must be a positive integer (even for second order), got {state_dim!r}")
        if not isinstance(control_dim, int) or control_dim < 1:
            raise RedsdfError(f"control_dim must be a positive integer, got {control_dim!r}")
        self.order = order
        self.state_dim = state_dim
        self.config_dim = state_dim // order
        self.control_dim = control_dim
        if G is None and control_dim != self.config_dim:
            raise RedsdfError(
                f"G=None means the identity, which needs control_dim == {self.config_dim}, got {control_dim}: pass G"
            )
        self.f = f
        self.G = G

    def drift(self, s: torch.Tensor) -> torch.Tensor | None:
        """``f(s)``: ``(B, S)`` (order 1) or ``(B, Q)`` (order 2); ``None`` for no drift."""
        return None if self.f is None else self._checked(self.f(s), (s.shape[0], self.config_dim), "f")

    def input_matrix(self, s: torch.Tensor) -> torch.Tensor | None:
        """``G(s)``: ``(B, S, U)`` (order 1) or ``(B, Q, U)`` (order 2); ``None`` for the identity."""
        if self.G is None:
            return None
        return self._checked(self.G(s), (s.shape[0], self.config_dim, self.control_dim), "G")

    @staticmethod
    def _checked(out: torch.Tensor, shape: tuple[int, ...], name: str) -> torch.Tensor:
        if not isinstance(out, torch.Tensor) or tuple(out.shape) != shape:
            got = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
            raise RedsdfError(f"dynamics {name}(s) returned {got}, expected {shape}")
        return out

    def forward(self, s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """State derivative ``ṡ`` ``(B, S)`` for controls ``u`` ``(B, U)``."""
        f, g = self.drift(s), self.input_matrix(s)
        rate = u if g is None else (g @ u.unsqueeze(-1)).squeeze(-1)
        if f is not None:
            rate = rate + f
        if self.order == 1:
            return rate
        return torch.cat([s[:, self.config_dim:], rate], dim=-1)

    def step(self, s: torch.Tensor, u: torch.Tensor, dt: float) -> torch.Tensor:
        """One explicit Euler step of length ``dt`` (s); second order uses semi-implicit Euler."""
        rate = self.forward(s, u)
        if self.order == 1:
            return s + dt * rate
        q, qd = s[:, : self.config_dim], s[:, self.config_dim:]
        qd_next = qd + dt * rate[:, self.config_dim:]
        return torch.cat([q + dt * qd_next, qd_next], dim=-1)

    @classmethod
    def single_integrator(cls, dim: int) -> "ControlAffine":
        """``ṡ = u`` with ``s, u`` ``(B, dim)``: velocity control, e.g. joint velocities (rad/s)."""
        return cls(None, None, dim, dim)

    @classmethod
    def double_integrator(cls, dim: int) -> "ControlAffine":
        """``q̈ = u`` with ``s = [q, q̇]`` ``(B, 2 dim)``: acceleration control."""
        return cls(None, None, 2 * dim, dim, order=2)

    @classmethod
    def differential_drive(cls) -> "ControlAffine":
        """Unicycle ``q = [x, y, θ]`` (m, m, rad), ``u = [v, ω]`` (m/s, rad/s):
        ``G = [[cos θ, 0], [sin θ, 0], [0, 1]]``, no drift."""
        return cls(None, _differential_drive_g, 3, 2)


def _differential_drive_g(s: torch.Tensor) -> torch.Tensor:
    theta = s[:, 2]
    zero, one = torch.zeros_like(theta), torch.ones_like(theta)
    rows = [torch.cos(theta), zero, torch.sin(theta), zero, zero, one]
    return torch.stack(rows, dim=-1).reshape(-1, 3, 2)
