"""The ReDSDF training loss, with the normal-alignment terms in closed form.

The seed's loss per point is

    ||d - d_θ||² + ||null(∇d_θ)ᵀ n||² + ||∇d_θᵀ null(n)||² + γ ρ²,

where null(v) is an orthonormal basis of the plane orthogonal to v. In 3-D, for the unit
label normal n and ĝ = ∇d_θ / ||∇d_θ||, the two null-space terms have the closed forms

    ||null(ĝ)ᵀ n||²   = 1 - (ĝ·n)²               (normal inside the gradient's null space)
    ||∇d_θᵀ null(n)||² = ||∇d_θ||² - (∇d_θ·n)²    (gradient in the normal's tangent plane)

which are exact, cheap and differentiable; a per-batch SVD gives the same values but its
basis is treated as a constant, so it passes no gradient to ∇d_θ.

Weights (defaults chosen on the builtin table):
    distance_weight  on the squared distance error, measured in units of the bounding radius r
                     so the loss scale does not depend on the object's size;
    normal_weight    on each alignment term (points with no defined normal are skipped);
    rho_weight       γ on (ρ / r)²; it pulls the gate inwards, so it stays small.
    overestimate_weight  multiplies the squared error of points predicted farther than they
                     are, where the true |d| exceeds overestimate_band (m): away from the
                     surface an overestimate is the unsafe error (a constraint would let the
                     robot closer than it is), so it is made costlier than an underestimate.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from redsdf.fields.config import check_settings, setting


@dataclass(frozen=True)
class LossWeights:
    """Weights of the ReDSDF loss terms.

    The module docstring explains each term."""

    distance_weight: float = setting(1.0, "weight of the squared distance error (in units of r)", minimum=0)
    normal_weight: float = setting(0.01, "weight of each normal-alignment term", minimum=0)
    rho_weight: float = setting(1e-4, "γ on (ρ/r)²", minimum=0)
    overestimate_weight: float = setting(10.0, "cost factor of overestimates more than overestimate_band from "
                                         "the surface", minimum=0)
    overestimate_band: float = setting(0.05, "distance from the surface (m) beyond which overestimates cost more",
                                         minimum=0)

    def __post_init__(self):
        check_settings(self)

    def as_dict(self) -> dict:
        return asdict(self)


def normal_alignment_terms(grad: torch.Tensor, normal: torch.Tensor,
                           eps: float = 1e-12) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed-form null-space alignment terms for gradients ``grad`` and unit normals ``normal`` (..., 3).

    Returns ``(1 - (ĝ·n)², ||∇d||² - (∇d·n)²)``, each of shape (...).
    """
    grad_norm_sq = (grad * grad).sum(-1)
    along = (grad * normal).sum(-1)
    normal_in_null_of_grad = 1.0 - along.square() / grad_norm_sq.clamp(min=eps)
    grad_in_null_of_normal = grad_norm_sq - along.square()
    return normal_in_null_of_grad, grad_in_null_of_normal


def redsdf_loss(pred: torch.Tensor, grad: torch.Tensor, rho: torch.Tensor, target: torch.Tensor,
                normal: torch.Tensor, weight: torch.Tensor, radius: float,
                weights: LossWeights = LossWeights()) -> dict[str, torch.Tensor]:
    """The full loss over a batch of B points.

    Args:
        pred, target: predicted and exact signed distances (B,) in metres.
        grad: ∇x of pred (B, 3). normal: unit label normals (B, 3); all-zero rows have none.
        rho: gate radius ρ (B,) in metres. weight: per-point weights (B,).
        radius: the object's bounding radius (m), the unit of the distance and ρ terms.

    Returns:
        dict with "loss" (the weighted total) and each unweighted term's batch mean.
    """
    weight_sum = weight.sum().clamp(min=1e-12)
    error = pred - target
    unsafe = (error > 0) & (target.abs() > weights.overestimate_band)
    safety = torch.where(unsafe, weights.overestimate_weight, 1.0)
    distance_term = (weight * safety * (error / radius).square()).sum() / weight_sum
    has_normal = ((normal * normal).sum(-1) > 0.5).to(pred.dtype) * weight
    normal_count = has_normal.sum().clamp(min=1e-12)
    term_a, term_b = normal_alignment_terms(grad, normal)
    align_a = (has_normal * term_a).sum() / normal_count
    align_b = (has_normal * term_b).sum() / normal_count
    rho_term = (weight * (rho / radius).square()).sum() / weight_sum
    loss = (weights.distance_weight * distance_term + weights.normal_weight * (align_a + align_b)
            + weights.rho_weight * rho_term)
    return {"loss": loss, "distance": distance_term, "align_normal": align_a, "align_gradient": align_b,
            "rho": rho_term}
