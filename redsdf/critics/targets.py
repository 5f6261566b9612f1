"""Bellman targets of the feasibility value function, a Gaussian per constraint row.

The feasibility value of a state is the discounted sum of constraint violations ahead,

    V_F(s) = E[Σ_t γᵗ k'(s_t)],   k' = max(k, 0)   (per row; 0 while the row is satisfied),

with ``k < 0`` safe. Given a critic's mean ``μ`` and variance ``Σ`` of ``V_F``, one sampled
transition ``s → s'`` gives

    μ_T = k' + γ μ'
    Σ_T = k'² + 2γ k' μ' + γ² (Σ' + μ'²) − μ_pred²

with ``μ_pred`` the critic's own (detached) mean at ``s``: ``E_s'[k'² + 2γ k' V' + γ² V'²]`` is
the second moment of ``V_F(s)``, so the average of ``Σ_T`` over ``s'`` is the variance of
``V_F(s)``, the transitions' own noise included. The cross term is ``2γ k' μ'`` (the expansion
of ``E[(k' + γ V')²]``), not ``2γ k' Σ'``. At a terminal transition there is no ``V'``:
``μ_T = k'``, ``Σ_T = k'² − μ_pred²``. A single target ``Σ_T`` may be negative; regressed by
least squares its expectation is the variance, which is why the critic regresses the variance
itself: regressing ``σ`` to ``√Σ_T`` would fit ``E[√·] < √E[·]``, a ``σ`` biased low and so a
CVaR biased towards the unsafe side.
"""

from __future__ import annotations

import torch

from redsdf.errors import RedsdfError


def check_discount(gamma: float) -> float:
    """``gamma`` as a float, checked to lie in [0, 1)."""
    try:
        value = float(gamma)
    except (TypeError, ValueError):
        raise RedsdfError(f"the discount gamma must be a number in [0, 1), got {gamma!r}") from None
    if not 0.0 <= value < 1.0:
        raise RedsdfError(f"the discount gamma must be in [0, 1), got {gamma!r}: e.g. 0.99")
    return value


def feasibility_targets(k: torch.Tensor, mu_pred: torch.Tensor, mu_next: torch.Tensor, var_next: torch.Tensor,
                        gamma: float, done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Targets ``(μ_T, Σ_T)`` ``(B, N)`` of the feasibility value's mean and variance; see the module docstring.

    Args:
        k: constraint values at the states ``s`` ``(B, N)`` (``k < 0`` safe; units of k).
        mu_pred: the critic's mean at ``s`` ``(B, N)`` (detached).
        mu_next, var_next: the (target) critic's mean and variance at the next states ``(B, N)``.
        gamma: discount in [0, 1).
        done: ``(B,)`` true where ``s'`` is terminal (no value beyond it).

    Returns:
        ``μ_T`` ``(B, N)`` (units of k) and ``Σ_T`` ``(B, N)`` (units of k squared).
    """
    g = check_discount(gamma)
    if not (k.shape == mu_pred.shape == mu_next.shape == var_next.shape) or k.ndim != 2:
        raise RedsdfError(f"k, mu_pred, mu_next and var_next must share one (B, N) shape, got {tuple(k.shape)}, "
                          f"{tuple(mu_pred.shape)}, {tuple(mu_next.shape)}, {tuple(var_next.shape)}")
    if done.shape != k.shape[:1]:
        raise RedsdfError(f"done must have shape ({k.shape[0]},), one flag per transition, got {tuple(done.shape)}")
    cost = k.clamp_min(0.0)
    alive = (~done.bool()).to(k.dtype).unsqueeze(-1)
    mu_next, var_next = alive * mu_next, alive * var_next
    mu_target = cost + g * mu_next
    var_target = cost**2 + 2.0 * g * cost * mu_next + g**2 * (var_next + mu_next**2) - mu_pred**2
    return mu_target, var_target
