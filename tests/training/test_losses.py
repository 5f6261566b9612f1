import numpy as np
import pytest
import torch
from scipy.linalg import null_space

from redsdf.training.losses import LossWeights, normal_alignment_terms, redsdf_loss


def svd_terms(grad: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """The seed's terms with explicit null-space bases (SVD), one point at a time."""
    a = np.linalg.norm(null_space(grad[None, :]).T @ normal) ** 2
    b = np.linalg.norm(grad @ null_space(normal[None, :])) ** 2
    return a, b


def test_closed_form_equals_svd_null_space_terms():
    rng = np.random.default_rng(0)
    grad = rng.normal(size=(200, 3)) * rng.uniform(0.2, 3, (200, 1))
    normal = rng.normal(size=(200, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    a, b = normal_alignment_terms(torch.tensor(grad), torch.tensor(normal))
    expected = np.array([svd_terms(g, n) for g, n in zip(grad, normal)])
    np.testing.assert_allclose(a.numpy(), expected[:, 0], atol=1e-10)
    np.testing.assert_allclose(b.numpy(), expected[:, 1], atol=1e-10)


def test_alignment_terms_vanish_for_aligned_unit_gradients_and_have_gradients_otherwise():
    normal = torch.nn.functional.normalize(torch.randn(50, 3, dtype=torch.float64), dim=-1)
    a, b = normal_alignment_terms(-normal, normal)  # sign does not matter for the null spaces
    assert a.abs().max() < 1e-12 and b.abs().max() < 1e-12
    grad = torch.randn(50, 3, dtype=torch.float64, requires_grad=True)
    a, b = normal_alignment_terms(grad, normal)
    (da,) = torch.autograd.grad(a.sum() + b.sum(), grad)
    assert da.abs().sum() > 1e-3


def test_full_loss_against_hand_computed_values():
    pred = torch.tensor([0.1, -0.2])
    target = torch.tensor([0.0, -0.1])
    grad = torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    normal = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # the second point has no normal
    rho = torch.tensor([0.5, 0.5])
    weights = LossWeights(distance_weight=2.0, normal_weight=0.5, rho_weight=0.1)
    out = redsdf_loss(pred, grad, rho, target, normal, torch.ones(2), radius=0.5, weights=weights)
    distance = ((0.1 / 0.5) ** 2 + (0.1 / 0.5) ** 2) / 2
    assert out["distance"].item() == pytest.approx(distance, rel=1e-6)
    assert out["align_normal"].item() == 0 and out["align_gradient"].item() == 0
    assert abs(out["rho"].item() - 1.0) < 1e-7
    assert abs(out["loss"].item() - (2 * distance + 0.1 * 1.0)) < 1e-6
