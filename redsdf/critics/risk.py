"""Risk measures of a Gaussian: the conditional value at risk used by D-ATACOM's constraint.

For ``Z ~ N(μ, σ²)`` and a level ``α`` in (0, 1), ``VaR_α = inf{z : F(z) ≥ α} = μ + σ Φ⁻¹(α)``
and ``CVaR_α = E[Z | Z ≥ VaR_α] = μ + σ φ(Φ⁻¹(α)) / (1 − α)``: the mean of the worst ``1 − α``
share of outcomes (large ``Z`` is bad: ``Z`` is a violation cost). The ratio is evaluated in
logarithms, ``exp(log φ(z) − log1p(−α))``, so it stays finite for ``α`` within float rounding
of 0 or 1.
"""

from __future__ import annotations

import math

import torch

from redsdf._checks import value_checks_enabled
from redsdf.errors import RedsdfError

#: variance floor inside the square root: keeps ``∂CVaR/∂σ²`` finite at ``σ² = 0``
VARIANCE_FLOOR = 1e-12


def check_level(alpha: float) -> float:
    """``alpha`` as a float, checked to lie strictly between 0 and 1."""
    try:
        level = float(alpha)
    except (TypeError, ValueError):
        raise RedsdfError(f"the CVaR level alpha must be a number in (0, 1), got {alpha!r}") from None
    if not 0.0 < level < 1.0:
        raise RedsdfError(f"the CVaR level alpha must be in (0, 1), got {alpha!r}: e.g. 0.9 for the worst 10 %")
    return level


def cvar_factor(alpha: float) -> float:
    """``φ(Φ⁻¹(α)) / (1 − α)``, the number of standard deviations CVaR_α lies above the mean."""
    level = check_level(alpha)
    z = torch.special.ndtri(torch.tensor(level, dtype=torch.float64))
    log_pdf = -0.5 * z * z - 0.5 * math.log(2.0 * math.pi)
    return float(torch.exp(log_pdf - math.log1p(-level)))


def gaussian_cvar(mu: torch.Tensor, var: torch.Tensor, alpha: float) -> torch.Tensor:
    """CVaR_α of ``N(μ, σ²)`` elementwise: ``μ + σ φ(Φ⁻¹(α)) / (1 − α)`` ``(...)``.

    Args:
        mu: means ``(...)``, any units.
        var: variances ``(...)`` (units squared), broadcast against ``mu``; ``≥ 0``.
        alpha: the level in (0, 1); larger is more cautious.

    Differentiable in ``mu`` and ``var``; ``var`` is floored at :data:`VARIANCE_FLOOR` inside the
    square root so that its gradient stays finite at 0. The sign check is a value check
    (skipped inside :func:`redsdf._checks.inputs_checked`, as ATACOM runs its constraints).

    Raises:
        RedsdfError: ``alpha`` outside (0, 1) or a negative variance.
    """
    factor = cvar_factor(alpha)
    if value_checks_enabled() and bool((var < 0).any()):
        raise RedsdfError(f"variances must be >= 0, got a minimum of {float(var.min()):.3g}: "
                          "predict them through a positive map such as softplus")
    return mu + factor * torch.sqrt(var.clamp_min(VARIANCE_FLOOR))
