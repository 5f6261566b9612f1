"""The learned long-term safety constraint of D-ATACOM: ``k(s) = CVaR_α(V_F(s)) − δ < 0``.

A state whose feasibility value (discounted violations ahead, :mod:`redsdf.critics.targets`)
is likely to stay small is safe in the long run; :class:`CVaRConstraint` puts that in the
:class:`~redsdf.constraints.Constraint` protocol, so ATACOM keeps it on its manifold beside
the known constraints (joint limits, distance fields), its Jacobian in closed form through
the critic's layers.

The threshold ``δ`` (units of k) is how much discounted violation a state may be expected to
lead to. :class:`AdaptiveThreshold` tunes it to a cost budget ``b`` once per episode: with
``G_t`` the episode's observed discounted cost-to-go from step ``t`` and ``r_t = (CVaR_α(s_t) −
δ) − (G_t − b)`` the constraint's miscalibration against it, ``δ`` takes one gradient step of
the Huber loss ``mean_t huber(r_t)``: ``δ ← max(δ + rate · mean_t clip(r_t, −1, 1), minimum)``.
Where the critic predicts more cost than the episodes show, ``δ`` grows and the constraint
relaxes; where it predicts less (or the budget is exceeded), ``δ`` shrinks. During the
``warmup`` transitions, before the critic means anything, ``δ`` stays at its initial value.
"""

from __future__ import annotations

import torch

from redsdf.constraints import Constraint, ConstraintValue
from redsdf.critics.feasibility import FeasibilityCritic
from redsdf.critics.risk import VARIANCE_FLOOR, check_level, cvar_factor, gaussian_cvar
from redsdf.critics.targets import check_discount
from redsdf.errors import RedsdfError


class CVaRConstraint(Constraint):
    """``k = CVaR_α(N(μ_F(x), Σ_F(x))) − δ`` ``(B, N)`` of a feasibility critic of ``x = [s, z]``; see the module.

    It reads the critic's target network, which moves slowly (Polyak averaging), so the
    constraint manifold changes smoothly along a trajectory. The critic runs in its own dtype;
    values and Jacobians come back in the state's.

    Args:
        critic: a :class:`~redsdf.critics.FeasibilityCritic` of the state alone (no action),
            whose input is the state ``s`` ``(S,)`` followed by the external state ``z`` ``(Z,)``.
        alpha: the CVaR level in (0, 1).
        threshold: ``δ`` (units of k), one for every row or ``(N,)``; ``≥ 0``.
        external_dim: ``Z``, the trailing entries of the critic's input that are the external state.
    """

    def __init__(self, critic: FeasibilityCritic, alpha: float, threshold: float | torch.Tensor,
                 external_dim: int = 0):
        if not isinstance(critic, FeasibilityCritic):
            raise RedsdfError(f"CVaRConstraint needs a FeasibilityCritic, got {type(critic).__name__}")
        if critic.online.action_dim:
            raise RedsdfError("a constraint is a function of the state: build the critic with action_dim=0")
        if not isinstance(external_dim, int) or not 0 <= external_dim < critic.online.state_dim:
            raise RedsdfError(f"external_dim must be an integer in [0, {critic.online.state_dim}) (the critic's "
                              f"input holds the state first), got {external_dim!r}")
        super().__init__(critic.rows, critic.online.state_dim - external_dim, external_dim)
        self.critic = critic
        self.alpha = check_level(alpha)
        self._factor = cvar_factor(self.alpha)
        self.register_buffer("threshold", torch.zeros(critic.rows, dtype=next(critic.parameters()).dtype))
        self.set_threshold(threshold)

    def set_threshold(self, threshold: float | torch.Tensor) -> None:
        """Set ``δ`` (a number or ``(N,)``, ``≥ 0``, finite) in place."""
        value = torch.as_tensor(threshold, dtype=self.threshold.dtype).expand(self.dim)
        if not bool(torch.isfinite(value).all()) or bool((value < 0).any()):
            raise RedsdfError(f"the CVaR threshold must be finite and >= 0, got {threshold!r}")
        with torch.no_grad():
            self.threshold.copy_(value)

    def cvar(self, x: torch.Tensor) -> torch.Tensor:
        """``CVaR_α(V_F(x))`` ``(B, N)`` by the target network at critic inputs ``x`` ``(B, S + Z)`` (``x``'s dtype)."""
        mu, var = self.critic.target(x.to(self.threshold.dtype))
        return gaussian_cvar(mu, var, self.alpha).to(x.dtype)

    def value(self, s, z=None):
        x = s if self.external_dim == 0 else torch.cat([s, z.to(s)], dim=-1)
        return self.cvar(x) - self.threshold.to(s)

    def evaluate(self, s: torch.Tensor, z: torch.Tensor | None = None, with_z: bool = False) -> ConstraintValue:
        """Value and Jacobians in closed form (:meth:`FeasibilityNetwork.with_input_jacobian`):
        ``dk = dμ + c / (2 σ) dΣ`` with ``c`` the CVaR factor (no ``Σ`` term where ``Σ`` is below
        the floor of :func:`~redsdf.critics.gaussian_cvar`); no autograd graph."""
        x = s if self.external_dim == 0 else torch.cat([s, z.to(s)], dim=-1)
        mu, var, d_mu, d_var = self.critic.target.with_input_jacobian(x.to(self.threshold.dtype))
        sigma = torch.sqrt(var.clamp_min(VARIANCE_FLOOR))
        factor = self._factor
        k = (mu + factor * sigma - self.threshold).to(s.dtype)
        slope = torch.where(var > VARIANCE_FLOOR, 0.5 * factor / sigma, torch.zeros_like(sigma))
        jac = (d_mu + slope[..., None] * d_var).to(s.dtype)
        state_dim = self.state_dim
        return ConstraintValue(k, jac[..., :state_dim], jac[..., state_dim:] if with_z and self.external_dim else None)


def discounted_cost_to_go(costs: torch.Tensor, gamma: float) -> torch.Tensor:
    """``G_t = Σ_{u ≥ t} γ^(u−t) c_u`` ``(T, N)`` of one episode's costs ``(T, N)``."""
    g = check_discount(gamma)
    out = torch.empty_like(costs)
    running = torch.zeros_like(costs[0])
    for t in range(len(costs) - 1, -1, -1):
        running = costs[t] + g * running
        out[t] = running
    return out


class AdaptiveThreshold:
    """Tune a :class:`CVaRConstraint`'s ``δ`` to a cost budget once per episode; see the module docstring.

    Args:
        budget: ``b``, the discounted violation cost (units of k) accepted from any state on.
        rate: the step size of ``δ`` (units of k).
        warmup: transitions before the first change of ``δ``.
        minimum: the smallest ``δ`` (units of k, ``≥ 0``).
    """

    def __init__(self, budget: float, rate: float = 0.1, warmup: int = 50_000, minimum: float = 0.0):
        for name, value in (("budget", budget), ("rate", rate), ("minimum", minimum)):
            if not (isinstance(value, (int, float)) and value >= 0 and value == value and value != float("inf")):
                raise RedsdfError(f"AdaptiveThreshold {name} must be a finite number >= 0, got {value!r}")
        if not isinstance(warmup, int) or warmup < 0:
            raise RedsdfError(f"AdaptiveThreshold warmup must be a whole number of transitions >= 0, got {warmup!r}")
        self.budget, self.rate, self.warmup, self.minimum = float(budget), float(rate), warmup, float(minimum)

    def update(self, constraint: CVaRConstraint, states: torch.Tensor, k: torch.Tensor, transitions: int) -> None:
        """Adapt ``constraint``'s ``δ`` from one finished episode: its states ``(T, S)`` and constraint
        rows ``k`` ``(T, N)`` (the known rows the critic learns, ``k < 0`` safe), after ``transitions``
        transitions of training in all. ``states`` are the critic's inputs ``[s, z]``."""
        if transitions < self.warmup:
            return
        if k.shape != (len(states), constraint.dim):
            raise RedsdfError(f"k must have shape ({len(states)}, {constraint.dim}), one row per state, "
                              f"got {tuple(k.shape)}")
        with torch.no_grad():
            predicted = constraint.cvar(states) - constraint.threshold
            observed = discounted_cost_to_go(k.clamp_min(0.0).to(predicted), constraint.critic.gamma)
            residual = predicted - (observed - self.budget)
            step = self.rate * residual.clamp(-1.0, 1.0).mean(0)
            constraint.set_threshold((constraint.threshold + step).clamp_min(self.minimum))
