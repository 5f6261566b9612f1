"""Safe probability critics: how likely the agent stays safe from here, as a point value or a Beta.

The safe probability function (SPF) of a state and action under the current policy,

    ψ(s, a) = (1 − γ) p_b(s) + γ p_b(s) E[ψ(s', a')],   a' ~ π(s'),

is dimensionless: 1 where safety is sure, 0 where the state is unsafe (``p_b(s)`` the
probability that ``s`` itself is safe). It is the (1 − γ)-weighted chance of staying safe
over a geometric horizon. :class:`SafeProbabilityCritic` fits ``ψ_θ ∈ (0, 1)`` by binary cross
entropy against the soft targets :func:`safe_probability_targets`.

The distributional form (DSPF) keeps what the critic does not know: ``Ψ(s, a) ~ Beta(α₁, α₂)``
and ``Ψ(s, a) =ᴰ (1 − γ) p_b(s) + γ p_b(s) Ψ(s', a')``. The target of one transition is the law
of that affine map of the target network's Beta: mean ``m = (1 − γ) p_b + γ p_b m'`` and variance
``v = (γ p_b)² v'``. :class:`BetaSafeProbabilityCritic` fits its Beta to the Beta of the same
mean and variance (moment matching) by ``KL(target ‖ prediction)``: the forward KL is the
maximum-likelihood projection, which covers the target's mass instead of collapsing onto one
mode, so the predicted spread is never narrower than the evidence allows. Where the target is
a point (``p_b = 0``, or a terminal ``s'``: ``v = 0``) the matched Beta's concentration
``α₁ + α₂`` is capped at ``max_concentration``. As a prior network, it is also pulled towards
the flat ``Beta(1, 1)`` (no knowledge) on ``prior_states`` drawn over the whole state space,
with weight ``prior_weight``: where data are dense their targets win, elsewhere the prior does.

Knowledge uncertainty (:func:`beta_knowledge_uncertainty`) is the mutual information between
the safety outcome ``c ~ Bernoulli(ψ)`` and ``ψ ~ Beta(α₁, α₂)``; the safe upper knowledge
bound (:func:`sukb`) adds ``ζ`` of it to the mean.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.distributions import Beta, kl_divergence
from torch.nn import functional as F

from redsdf._checks import value_checks_enabled
from redsdf.critics.base import TargetCritic, check_dims, mlp
from redsdf.critics.targets import check_discount
from redsdf.errors import RedsdfError

#: smallest α₁, α₂ a network predicts (softplus + this)
MIN_CONCENTRATION = 1e-3


def _check_probability(name: str, p: torch.Tensor) -> None:
    if value_checks_enabled() and not bool(((p >= 0) & (p <= 1)).all()):
        raise RedsdfError(f"{name} must be probabilities in [0, 1], got values in "
                          f"[{float(p.min()):.3g}, {float(p.max()):.3g}]")


def safe_probability_targets(p_b: torch.Tensor, psi_next: torch.Tensor, gamma: float,
                             done: torch.Tensor | None = None, p_b_next: torch.Tensor | None = None) -> torch.Tensor:
    """``(1 − γ) p_b + γ p_b ψ'`` ``(B,)``; beyond a terminal ``s'`` nothing happens any more, so there
    ``ψ' = p_b(s')``: safe for ever if the episode ended safely, 0 if it ended in a violation.

    Args:
        p_b: ``(B,)`` probabilities that the states ``s`` are safe.
        psi_next: ``(B,)`` the target critic's ψ at ``(s', a')``, ``a'`` from the current policy.
        gamma: discount in [0, 1).
        done: ``(B,)`` true where ``s'`` is terminal; ``None``: none is.
        p_b_next: ``(B,)`` the probabilities that the next states are safe; needed with ``done``.
    """
    g = check_discount(gamma)
    shapes = [t.shape for t in (psi_next, done, p_b_next) if t is not None]
    if p_b.ndim != 1 or any(shape != p_b.shape for shape in shapes):
        raise RedsdfError(f"p_b, psi_next, done and p_b_next must share one (B,) shape, got {tuple(p_b.shape)} "
                          f"and {[tuple(shape) for shape in shapes]}")
    if (done is None) != (p_b_next is None):
        raise RedsdfError("done and p_b_next go together: a terminal next state's own safety ends the recursion")
    _check_probability("p_b", p_b)
    _check_probability("psi_next", psi_next)
    if done is not None:
        _check_probability("p_b_next", p_b_next)
        psi_next = torch.where(done.bool(), p_b_next.to(psi_next), psi_next)
    return (1.0 - g) * p_b + g * p_b * psi_next


def safe_probability_from_k(k: torch.Tensor, scale: float) -> torch.Tensor:
    """A soft ``p_b`` ``(B,)`` from constraint rows ``k`` ``(B, N)`` (``k < 0`` safe):
    ``Π_i sigmoid(−k_i / scale)``, each row's margin in units of ``scale`` (units of k), the rows
    taken as independent; ``scale → 0`` gives the hard check (1 if every row is safe)."""
    if not scale > 0:
        raise RedsdfError(f"scale must be positive (units of k), got {scale!r}")
    return torch.sigmoid(-k / scale).prod(dim=-1)


class SafeProbabilityNetwork(nn.Module):
    """``(s (B, S), a (B, A)) -> out (B, outputs)``: an MLP over the state and action.

    Args:
        state_dim, action_dim: ``S`` and ``A`` (``A = 0``: the state alone).
        outputs: 1 for ψ's logit, 2 for the Beta's raw ``α₁, α₂``.
        hidden: widths of the hidden layers.
    """

    def __init__(self, state_dim: int, action_dim: int, outputs: int, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        check_dims("SafeProbabilityNetwork", state_dim=(state_dim, 1), action_dim=(action_dim, 0),
                   outputs=(outputs, 1))
        self.state_dim, self.action_dim = state_dim, action_dim
        self.body = mlp([state_dim + action_dim, *hidden, outputs])

    def forward(self, s: torch.Tensor, a: torch.Tensor | None = None) -> torch.Tensor:
        if (a is None) != (self.action_dim == 0):
            raise RedsdfError("this critic takes " + ("an action too: pass a (B, A)" if self.action_dim
                                                      else "the state alone: drop the action"))
        if s.shape[-1] != self.state_dim:
            raise RedsdfError(f"states must have {self.state_dim} entries in the last dimension, got {tuple(s.shape)}")
        return self.body(s if a is None else torch.cat([s, a], dim=-1))


@dataclass
class SafetyBatch:
    """Sampled transitions for the safe probability critics.

    Attributes:
        state, action: ``s`` ``(B, S)``, ``a`` ``(B, A)`` (``None`` for a critic of the state alone).
        p_b: ``(B,)`` the probability that ``s`` is safe.
        next_state, next_action: ``s'`` and ``a' ~ π(s')``.
        done: ``(B,)`` true where ``s'`` is terminal.
        p_b_next: ``(B,)`` the probability that ``s'`` is safe (what a terminal ``s'`` leaves).
        prior_states, prior_actions: states (and actions) drawn over the whole space, for the
            Beta critic's prior term; ``None``: no prior term.
    """

    state: torch.Tensor
    action: torch.Tensor | None
    p_b: torch.Tensor
    next_state: torch.Tensor
    next_action: torch.Tensor | None
    done: torch.Tensor
    p_b_next: torch.Tensor
    prior_states: torch.Tensor | None = None
    prior_actions: torch.Tensor | None = None


class SafeProbabilityCritic(TargetCritic):
    """SPF: ``ψ_θ(s, a) = sigmoid(network(s, a))`` ``(B,)``, BCE against the soft targets.

    Args:
        state_dim, action_dim: ``S`` and ``A``.
        hidden: widths of the hidden layers.
        gamma, lr, tau: see :class:`~redsdf.critics.base.TargetCritic`.
    """

    def __init__(self, state_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256), gamma: float = 0.99,
                 lr: float = 3e-4, tau: float = 0.005):
        super().__init__(SafeProbabilityNetwork(state_dim, action_dim, 1, hidden), gamma, lr, tau)

    def forward(self, s: torch.Tensor, a: torch.Tensor | None = None) -> torch.Tensor:
        """ψ ``(B,)`` of the online network."""
        return torch.sigmoid(self.online(s, a)[:, 0])

    def loss(self, batch: SafetyBatch) -> torch.Tensor:
        logit = self.online(batch.state, batch.action)[:, 0]
        with torch.no_grad():
            psi_next = torch.sigmoid(self.target(batch.next_state, batch.next_action)[:, 0])
            target = safe_probability_targets(batch.p_b, psi_next, self.gamma, batch.done, batch.p_b_next)
        return F.binary_cross_entropy_with_logits(logit, target)


def _moment_matched(mean: torch.Tensor, var: torch.Tensor, max_concentration: float) -> tuple[torch.Tensor, ...]:
    """``(α₁, α₂)`` of the Beta with ``mean`` and ``var`` (clipped into a Beta's range), the
    concentration ``α₁ + α₂`` at most ``max_concentration``."""
    eps = 1e-6
    mean = mean.clamp(eps, 1 - eps)
    spread = mean * (1 - mean)
    concentration = (spread / var.clamp(min=spread / (max_concentration + 1), max=spread * (1 - eps)) - 1)
    return mean * concentration, (1 - mean) * concentration


class BetaSafeProbabilityCritic(TargetCritic):
    """DSPF: ``Ψ(s, a) ~ Beta(α₁, α₂)`` with ``α = softplus(network) + MIN_CONCENTRATION``; see the module docstring.

    Args:
        state_dim, action_dim: ``S`` and ``A``.
        hidden: widths of the hidden layers.
        gamma, lr, tau: see :class:`~redsdf.critics.base.TargetCritic`.
        max_concentration: the cap of a point target's ``α₁ + α₂``.
        prior_weight: weight of ``KL(prediction ‖ Beta(1, 1))`` on the batch's prior states.
    """

    def __init__(self, state_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256), gamma: float = 0.99,
                 lr: float = 3e-4, tau: float = 0.005, max_concentration: float = 1e3, prior_weight: float = 0.1):
        if not max_concentration > 2:
            raise RedsdfError(f"max_concentration must exceed 2, got {max_concentration!r}")
        if not prior_weight >= 0:
            raise RedsdfError(f"prior_weight must be >= 0, got {prior_weight!r}")
        super().__init__(SafeProbabilityNetwork(state_dim, action_dim, 2, hidden), gamma, lr, tau)
        self.max_concentration, self.prior_weight = float(max_concentration), float(prior_weight)

    @staticmethod
    def _alphas(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        alpha = F.softplus(raw) + MIN_CONCENTRATION
        return alpha[:, 0], alpha[:, 1]

    def forward(self, s: torch.Tensor, a: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(α₁, α₂)`` ``(B,)`` of the online network."""
        return self._alphas(self.online(s, a))

    def loss(self, batch: SafetyBatch) -> torch.Tensor:
        alpha1, alpha2 = self._alphas(self.online(batch.state, batch.action))
        with torch.no_grad():
            next1, next2 = self._alphas(self.target(batch.next_state, batch.next_action))
            total = next1 + next2
            mean_next = next1 / total
            var_next = next1 * next2 / (total**2 * (total + 1))
            mean = safe_probability_targets(batch.p_b, mean_next, self.gamma, batch.done, batch.p_b_next)
            scale = self.gamma * batch.p_b * (~batch.done.bool()).to(batch.p_b.dtype)
            target1, target2 = _moment_matched(mean, scale**2 * var_next, self.max_concentration)
        loss = kl_divergence(Beta(target1, target2), Beta(alpha1, alpha2)).mean()
        if batch.prior_states is not None and self.prior_weight > 0:
            prior1, prior2 = self._alphas(self.online(batch.prior_states, batch.prior_actions))
            flat = torch.ones_like(prior1)
            loss = loss + self.prior_weight * kl_divergence(Beta(prior1, prior2), Beta(flat, flat)).mean()
        return loss


def beta_knowledge_uncertainty(alpha1: torch.Tensor, alpha2: torch.Tensor) -> torch.Tensor:
    """``U = MI(c, ψ) = H[E ψ] − E[H(Bernoulli(ψ))]`` (nats) for ``ψ ~ Beta(α₁, α₂)``, elementwise.

    In closed form with ``α₀ = α₁ + α₂``, ``m = α₁ / α₀`` and the digamma ``ϝ``:
    ``U = H(m) + m (ϝ(α₁ + 1) − ϝ(α₀ + 1)) + (1 − m) (ϝ(α₂ + 1) − ϝ(α₀ + 1))``, from
    ``E[ψ log ψ] = m (ϝ(α₁ + 1) − ϝ(α₀ + 1))``. It is 0 for a known ψ (``α₀ → ∞``) and largest
    for a flat Beta. Differentiable in both.

    Raises:
        RedsdfError: ``α₁`` or ``α₂`` not positive, or shapes that do not broadcast.
    """
    try:
        alpha1, alpha2 = torch.broadcast_tensors(alpha1, alpha2)
    except RuntimeError:
        raise RedsdfError(f"alpha1 {tuple(alpha1.shape)} and alpha2 {tuple(alpha2.shape)} do not broadcast") from None
    if value_checks_enabled() and not bool(((alpha1 > 0) & (alpha2 > 0)).all()):
        raise RedsdfError("Beta parameters alpha1 and alpha2 must be > 0: predict them through softplus")
    total = alpha1 + alpha2
    m = alpha1 / total
    entropy = -(torch.special.xlogy(m, m) + torch.special.xlogy(1 - m, 1 - m))
    digamma_total = torch.digamma(total + 1)
    return (entropy + m * (torch.digamma(alpha1 + 1) - digamma_total)
            + (1 - m) * (torch.digamma(alpha2 + 1) - digamma_total))


def sukb(p: torch.Tensor, u: torch.Tensor, zeta: float) -> torch.Tensor:
    """The safe upper knowledge bound ``K_ζ = p + ζ U`` ``(...)`` of a safe probability ``p`` and its
    knowledge uncertainty ``U`` (nats); ``ζ ≥ 0`` (0: the point estimate)."""
    if not (isinstance(zeta, (int, float)) and zeta >= 0):
        raise RedsdfError(f"zeta must be a number >= 0, got {zeta!r}")
    try:
        return p + zeta * u
    except RuntimeError:
        raise RedsdfError(f"p {tuple(p.shape)} and u {tuple(u.shape)} do not broadcast") from None
