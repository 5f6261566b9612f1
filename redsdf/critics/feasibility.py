"""A distributional critic of the feasibility value: ``V_F(s) ~ N(μ_F(s), Σ_F(s))`` per constraint row.

:class:`FeasibilityNetwork` maps a state (and optionally an action) to ``μ_F ≥ 0`` (softplus)
and ``Σ_F > 0`` (softplus plus a floor) for each of the ``N`` rows. :class:`FeasibilityCritic`
holds the online network, its Polyak-averaged target network and the optimiser, and trains
on sampled transitions with :func:`~redsdf.critics.feasibility_targets` (least squares on the
mean and on the variance). Replay data stays with the agent that calls :meth:`FeasibilityCritic.update`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from redsdf.critics.base import TargetCritic, check_dims, mlp, mlp_with_input_jacobian
from redsdf.critics.targets import feasibility_targets
from redsdf.errors import RedsdfError


class FeasibilityNetwork(nn.Module):
    """``(s (B, S)[, a (B, A)]) -> (μ (B, N), Σ (B, N))``, ``μ ≥ 0`` and ``Σ ≥ min_var``.

    It starts near ``μ = 0`` with a small variance (the last layer scaled down, biases at
    softplus⁻¹ of about 0.0025 and 6e-6): a learned constraint built on it is inactive until the
    critic has seen violations.

    Args:
        state_dim: ``S``.
        rows: ``N``, one Gaussian per constraint row.
        action_dim: ``A`` (0: a function of the state alone, as a constraint needs).
        hidden: widths of the hidden layers.
        min_var: the variance floor (units of k squared).
    """

    def __init__(self, state_dim: int, rows: int, action_dim: int = 0, hidden: Sequence[int] = (256, 256),
                 min_var: float = 1e-6):
        super().__init__()
        check_dims("FeasibilityNetwork", state_dim=(state_dim, 1), rows=(rows, 1), action_dim=(action_dim, 0))
        if not min_var > 0:
            raise RedsdfError(f"min_var must be positive, got {min_var!r}")
        self.state_dim, self.rows, self.action_dim, self.min_var = state_dim, rows, action_dim, float(min_var)
        self.body = mlp([state_dim + action_dim, *hidden, 2 * rows])
        last = self.body[-1]
        with torch.no_grad():  # V_F ≈ 0 with a small variance: safe everywhere until the data say otherwise
            last.weight.mul_(0.01)
            last.bias.copy_(torch.cat([torch.full((rows,), -6.0), torch.full((rows,), -12.0)]))

    def forward(self, s: torch.Tensor, a: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        if (a is None) != (self.action_dim == 0):
            raise RedsdfError("this critic takes " + ("an action too: pass a (B, A)" if self.action_dim
                                                      else "the state alone: drop the action"))
        if s.shape[-1] != self.state_dim:
            raise RedsdfError(f"states must have {self.state_dim} entries in the last dimension, got {tuple(s.shape)}")
        raw = self.body(s if a is None else torch.cat([s, a], dim=-1))
        mu, var = raw.chunk(2, dim=-1)
        return F.softplus(mu), F.softplus(var) + self.min_var

    def with_input_jacobian(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(μ, Σ)`` ``(B, N)`` of a state-only critic and their Jacobians ``(B, N, S)`` in closed form
        (:func:`~redsdf.critics.base.mlp_with_input_jacobian`; ``softplus' = sigmoid``)."""
        raw, jac = mlp_with_input_jacobian(self.body, s)
        slope = torch.sigmoid(raw)[..., None] * jac
        mu, var = raw.chunk(2, dim=-1)
        return F.softplus(mu), F.softplus(var) + self.min_var, slope[:, :self.rows], slope[:, self.rows:]


@dataclass
class FeasibilityBatch:
    """Sampled transitions for :meth:`FeasibilityCritic.update`.

    Attributes:
        state: ``s`` ``(B, S)``.
        k: the constraint rows at ``s`` ``(B, N)`` (``k < 0`` safe).
        next_state: ``s'`` ``(B, S)``.
        done: ``(B,)`` true where ``s'`` is terminal.
        action, next_action: ``(B, A)`` for a critic of state and action (``a'`` from the
            current policy at ``s'``), else ``None``.
    """

    state: torch.Tensor
    k: torch.Tensor
    next_state: torch.Tensor
    done: torch.Tensor
    action: torch.Tensor | None = None
    next_action: torch.Tensor | None = None


class FeasibilityCritic(TargetCritic):
    """The online :class:`FeasibilityNetwork`, its target network and the training step
    (:class:`~redsdf.critics.base.TargetCritic`).

    Args:
        network: the online network; the target starts as its copy.
        gamma: discount in [0, 1) of the feasibility value.
        lr: Adam's learning rate.
        tau: Polyak rate of the target.
    """

    def __init__(self, network: FeasibilityNetwork, gamma: float = 0.99, lr: float = 3e-4, tau: float = 0.005):
        if not isinstance(network, FeasibilityNetwork):
            raise RedsdfError(f"FeasibilityCritic needs a FeasibilityNetwork, got {type(network).__name__}")
        super().__init__(network, gamma, lr, tau)

    @property
    def rows(self) -> int:
        """N, the constraint rows."""
        return self.online.rows

    def forward(self, s: torch.Tensor, a: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The online network's ``(μ, Σ)`` ``(B, N)`` at ``s`` (and ``a``)."""
        return self.online(s, a)

    def loss(self, batch: FeasibilityBatch) -> torch.Tensor:
        """Mean squared errors of the mean and of the variance against their targets, summed."""
        if batch.k.shape[-1] != self.rows:
            raise RedsdfError(f"the batch has {batch.k.shape[-1]} constraint rows but the critic predicts "
                              f"{self.rows}: build the critic with rows={batch.k.shape[-1]}")
        mu, var = self.online(batch.state, batch.action)
        with torch.no_grad():
            mu_next, var_next = self.target(batch.next_state, batch.next_action)
            mu_target, var_target = feasibility_targets(batch.k, mu.detach(), mu_next, var_next, self.gamma,
                                                        batch.done)
        return F.mse_loss(mu, mu_target) + F.mse_loss(var, var_target)
