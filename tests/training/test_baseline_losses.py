"""DeepSDF's and ECoMaNN's loss terms against hand-computed values, and the ECoMaNN step wiring."""

import pytest
import torch

from redsdf.fields.base import DistanceField
from redsdf.training.baseline_losses import (
    DeepSDFLoss,
    ECoMaNNWeights,
    deepsdf_loss,
    ecomann_loss,
    reflect,
    reflection_mask,
)
from redsdf.training.models import ecomann_step_loss


def test_deepsdf_clamped_l1_by_hand():
    pred = torch.tensor([0.01, 0.2, -0.1])
    target = torch.tensor([0.0, 0.3, 0.02])
    # radius 0.5: pred / r = [0.02, 0.4, -0.2] -> clamped [0.02, 0.1, -0.1]; target [0, 0.6, 0.04] -> [0, 0.1, 0.04]
    out = deepsdf_loss(pred, target, torch.tensor([1.0, 1.0, 2.0]), radius=0.5)
    assert out["loss"].item() == pytest.approx((0.02 + 0.0 + 2 * 0.14) / 4, rel=1e-6)
    assert out["clamped_l1"].item() == out["loss"].item()
    wide = deepsdf_loss(pred, target, torch.ones(3), radius=0.5, settings=DeepSDFLoss(clamp=1.0))
    assert wide["loss"].item() == pytest.approx((0.02 + 0.2 + 0.24) / 3, rel=1e-6)


def test_reflection_mirrors_points_across_the_surface_within_the_band():
    x = torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    d = torch.tensor([0.02, -0.01, 0.5])
    n = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(reflect(x, d, n), torch.tensor([[0.96, 0.0, 0.0], [0.0, 2.02, 0.0], [0.0, 0.0, 0.0]]))
    assert reflection_mask(d, n, band=0.05).tolist() == [True, True, False]
    assert reflection_mask(d, torch.zeros(3, 3), band=0.05).tolist() == [False, False, False]  # no normals


def test_ecomann_terms_by_hand():
    h = torch.tensor([0.1, -0.05])
    target = torch.tensor([0.2, 0.05])
    grad = torch.tensor([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    normal = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    reflected = torch.tensor([True, False])
    weights = ECoMaNNWeights(distance_weight=2.0, side_weight=3.0, alignment_weight=0.5, reflection_weight=10.0)
    out = ecomann_loss(h, grad, torch.tensor([-0.08]), target, normal, torch.ones(2), reflected, 0.5, weights)
    distance = (((0.1 - 0.2) / 0.5) ** 2 + 0.0) / 2     # ||h|| against |d|
    side = (0.0 + (0.05 / 0.5) ** 2) / 2                # the second point is on the wrong side
    alignment = (0.0 + (1 - 0.5)) / 2                   # ĝ = (1, 1, 0)/√2 against n = (0, 1, 0)
    reflection = ((0.1 - 0.08) / 0.5) ** 2              # h(x) + h(x') for the one mirrored point
    for key, value in (("distance", distance), ("side", side), ("alignment", alignment), ("reflection", reflection)):
        assert out[key].item() == pytest.approx(value, rel=1e-5), key
    expected = 2 * distance + 3 * side + 0.5 * alignment + 10 * reflection
    assert out["loss"].item() == pytest.approx(expected, rel=1e-5)


class PlaneH(DistanceField):
    """h = sign * z: the exact signed distance to the plane z = 0 (sign 1), or its flip."""

    radius = 1.0

    def __init__(self, sign: float):
        super().__init__()
        self.sign = sign

    def distance(self, x, q=None):
        return self.sign * x[..., 2]


def plane_batch(n: int = 64) -> dict:
    x = torch.randn(n, 3, dtype=torch.float64) * 0.1
    return {"points": x, "distance": x[:, 2].clone(),
            "normal": torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(n, 3),
            "weight": torch.ones(n, dtype=torch.float64), "q": torch.zeros(n, 0, dtype=torch.float64)}


def test_ecomann_step_loss_vanishes_for_the_exact_field_and_its_side_term_catches_the_flip():
    batch = plane_batch()
    exact = ecomann_step_loss(batch, PlaneH(1.0), ECoMaNNWeights(reflection_band=1.0))
    assert exact["loss"].item() < 1e-12
    flipped = ecomann_step_loss(batch, PlaneH(-1.0), ECoMaNNWeights(reflection_band=1.0))
    # |h| = |d|, the gradient is ±n and h(x') = -h(x) still hold: only the side term sees the flip
    assert flipped["distance"].item() < 1e-12 and flipped["alignment"].item() < 1e-12
    assert flipped["reflection"].item() < 1e-12
    assert flipped["side"].item() == pytest.approx(batch["distance"].square().mean().item(), rel=1e-9)
