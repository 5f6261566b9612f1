"""What every learned critic shares: small networks, a Polyak-averaged target, one training step."""

from __future__ import annotations

import copy
from typing import Sequence

import torch
from torch import nn

from redsdf.critics.targets import check_discount
from redsdf.errors import RedsdfError


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers of ``sizes`` with SiLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


def mlp_with_input_jacobian(body: nn.Sequential, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The output ``y`` ``(B, O)`` of an :func:`mlp` at inputs ``x`` ``(B, D)`` and ``dy/dx`` ``(B, O, D)``.

    Forward mode in closed form, layer by layer (``J ← W J``, then ``J ← silu'(h) J``; the body
    starts with a Linear layer): no autograd
    graph, so a constraint built on a critic gets its Jacobian at the cost of a few small matrix
    products, also under ``torch.no_grad`` and ``torch.compile``.
    """
    y, jac = x, None
    for layer in body:
        if isinstance(layer, nn.Linear):
            y = torch.nn.functional.linear(y, layer.weight, layer.bias)
            jac = layer.weight.expand(x.shape[0], -1, -1) if jac is None else layer.weight @ jac
        elif isinstance(layer, nn.SiLU):
            gate = torch.sigmoid(y)
            jac = (gate * (1.0 + y * (1.0 - gate)))[..., None] * jac
            y = y * gate
        else:
            raise RedsdfError(f"mlp_with_input_jacobian handles Linear and SiLU layers, not {type(layer).__name__}")
    return y, jac


def check_dims(owner: str, **dims: tuple[int, int]) -> None:
    """Raise :class:`RedsdfError` unless each ``name=(value, lowest)`` is an integer >= lowest."""
    for name, (value, low) in dims.items():
        if not isinstance(value, int) or value < low:
            raise RedsdfError(f"{owner} {name} must be an integer >= {low}, got {value!r}")


class TargetCritic(nn.Module):
    """An online network, its target copy ``θ' ← (1 − τ) θ' + τ θ`` and Adam on the online one.

    Subclasses define :meth:`loss` on a batch; :meth:`update` takes one step of it.

    Args:
        network: the online network; the target starts as its copy (no gradients).
        gamma: discount in [0, 1).
        lr: Adam's learning rate.
        tau: Polyak rate in (0, 1].
    """

    def __init__(self, network: nn.Module, gamma: float = 0.99, lr: float = 3e-4, tau: float = 0.005):
        super().__init__()
        if not 0 < tau <= 1:
            raise RedsdfError(f"the Polyak rate tau must be in (0, 1], got {tau!r}")
        self.gamma = check_discount(gamma)
        self.tau = float(tau)
        self.online = network
        self.target = copy.deepcopy(network).requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=lr)

    def loss(self, batch) -> torch.Tensor:
        """The training loss on ``batch`` (a scalar tensor)."""
        raise NotImplementedError

    def update(self, batch) -> float:
        """One gradient step on :meth:`loss` and one Polyak step of the target; returns the loss."""
        loss = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        with torch.no_grad():
            for online, target in zip(self.online.parameters(), self.target.parameters()):
                target.lerp_(online, self.tau)
        return float(loss.detach())
