"""Losses of the baseline fields, on tensors: DeepSDF's clamped L1 and ECoMaNN's terms.

Distances are measured in units of the object's bounding radius r (the normalised frame both
baselines work in), so the loss scale does not depend on the object's size.

DeepSDF (Park et al. 2019): |clamp(d_θ / r, -δ, δ) - clamp(d / r, -δ, δ)| with δ = 0.1. Points
whose prediction and label are both beyond δ on the same side cost nothing: the network is
only fitted in a band about the surface.

ECoMaNN (Sutanto et al. 2020), for codimension 1 (h a scalar, ||h|| = |h|):
    distance     (||h|| - |d|)² / r², the reference's level-set term;
    side         relu(-sign(d) h)² / r², ours: orients h so that h > 0 outside (the original's
                 sign is arbitrary), which makes sign(h) ||h|| = h a signed distance;
    alignment    1 - (ĝ·n)² with ĝ = ∇h / ||∇h||: the reference aligns the Jacobian's null
                 space with the local tangent space and its row space with the normal space,
                 four projection errors that for codimension 1 all equal this closed form
                 (counted once); points without a label normal are skipped;
    reflection   (h(x) + h(x'))² / r² with x' = x - 2 d n, the point mirrored across the
                 surface: the reference's siamese reflection pair (h(x') = -h(x), so the same
                 ||h|| on the other side). Only for points with a normal and |d| below
                 reflection_band, where the mirror image of a point is at the same distance.
The reference's two other siamese terms need on-manifold neighbourhoods (same level vector
for neighbours) or are constant for codimension 1 (the direction of h along the offset is its
sign); they are left out.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from redsdf.training.losses import normal_alignment_terms


@dataclass(frozen=True)
class DeepSDFLoss:
    """DeepSDF's clamp δ, in units of the bounding radius (the original: 0.1)."""

    clamp: float = 0.1

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ECoMaNNWeights:
    """Weights of the ECoMaNN terms (see the module docstring); reflection_band in metres."""

    distance_weight: float = 1.0
    side_weight: float = 1.0
    alignment_weight: float = 1.0
    reflection_weight: float = 1.0
    reflection_band: float = 0.05

    def as_dict(self) -> dict:
        return asdict(self)


def _weighted_mean(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    return (weight * values).sum() / weight.sum().clamp(min=1e-12)


def deepsdf_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, radius: float,
                 settings: DeepSDFLoss = DeepSDFLoss()) -> dict[str, torch.Tensor]:
    """Clamped L1 over B points: predicted and exact distances ``pred``, ``target`` (B,) in
    metres, per-point weights (B,), bounding radius ``radius`` (m).

    Returns ``{"loss", "clamped_l1"}`` (the same value: the loss has one term).
    """
    delta = settings.clamp
    clamped = ((pred / radius).clamp(-delta, delta) - (target / radius).clamp(-delta, delta)).abs()
    l1 = _weighted_mean(clamped, weight)
    return {"loss": l1, "clamped_l1": l1}


def reflection_mask(target: torch.Tensor, normal: torch.Tensor, band: float) -> torch.Tensor:
    """Points (B,) that get a mirror partner: a label normal (B, 3) and |d| < ``band`` (m)."""
    return ((normal * normal).sum(-1) > 0.5) & (target.abs() < band)


def reflect(points: torch.Tensor, target: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
    """x' = x - 2 d n (..., 3): points mirrored across the surface along their label normal."""
    return points - 2.0 * target[..., None] * normal


def ecomann_loss(h: torch.Tensor, grad: torch.Tensor, h_reflected: torch.Tensor, target: torch.Tensor,
                 normal: torch.Tensor, weight: torch.Tensor, reflected: torch.Tensor, radius: float,
                 weights: ECoMaNNWeights = ECoMaNNWeights()) -> dict[str, torch.Tensor]:
    """The ECoMaNN loss over B points (codimension 1).

    Args:
        h: the network's output (B,) in metres; grad: ∇x h (B, 3).
        h_reflected: h at the mirrored points (R,), for the R points where ``reflected`` (B,)
            is true, in order.
        target: exact signed distances (B,) in metres; normal: unit label normals (B, 3), zero
            rows have none; weight: per-point weights (B,); radius: bounding radius r (m).
            A term with no points (no normals, nothing to mirror) is 0.

    Returns:
        dict with "loss" (the weighted total) and each unweighted term's batch mean.
    """
    distance_term = _weighted_mean(((h.abs() - target.abs()) / radius).square(), weight)
    side_term = _weighted_mean((torch.relu(-torch.sign(target) * h) / radius).square(), weight)
    has_normal = ((normal * normal).sum(-1) > 0.5).to(h.dtype) * weight
    alignment, _ = normal_alignment_terms(grad, normal)
    alignment_term = _weighted_mean(alignment, has_normal)
    reflection_term = _weighted_mean(((h[reflected] + h_reflected) / radius).square(), weight[reflected])
    loss = (weights.distance_weight * distance_term + weights.side_weight * side_term
            + weights.alignment_weight * alignment_term + weights.reflection_weight * reflection_term)
    return {"loss": loss, "distance": distance_term, "side": side_term, "alignment": alignment_term,
            "reflection": reflection_term}
