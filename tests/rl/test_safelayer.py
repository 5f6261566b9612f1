"""SafeLayer: the closed-form and QP corrections on hand-made linear cost models, and the cost-model fit."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy.optimize import minimize

import redsdf.envs  # noqa: F401  (registers the tasks)
from redsdf.errors import RedsdfError
from redsdf.rl.pretrain import collect_transitions, fit_cost_model
from redsdf.rl.safelayer import CostModel, SafeLayer, closed_form_correction, qp_correction

D = torch.float64


def test_closed_form_corrects_the_most_violated_constraint():
    a = torch.tensor([[1.0, 0.0], [0.5, 0.5]], dtype=D)
    g = torch.tensor([[[1.0, 0.0], [0.0, 2.0]], [[1.0, 1.0], [0.0, 2.0]]], dtype=D)  # (B=2, N=2, U=2)
    c = torch.tensor([[-0.2, -0.5], [0.1, -2.0]], dtype=D)
    out = closed_form_correction(a, g, c, bound=0.0)
    # row 0: λ = relu((1 - 0.2) / 1) = 0.8 and relu((0 - 0.5) / 4) = 0 -> a - 0.8 g_0
    # row 1: λ = relu((1 + 0.1) / 2) = 0.55 and relu((1 - 2) / 4) = 0 -> a - 0.55 g_0
    expected = torch.tensor([[1.0 - 0.8, 0.0], [0.5 - 0.55, 0.5 - 0.55]], dtype=D)
    torch.testing.assert_close(out, expected)
    safe = torch.tensor([[-1.0, 0.0]], dtype=D)
    torch.testing.assert_close(closed_form_correction(safe, g[:1], c[:1]), safe)  # nothing violated: unchanged


def test_closed_form_respects_the_bound():
    a, g, c = torch.tensor([[1.0]], dtype=D), torch.tensor([[[2.0]]], dtype=D), torch.tensor([[0.0]], dtype=D)
    out = closed_form_correction(a, g, c, bound=-0.5)
    assert float(g[0, 0, 0] * out[0, 0] + c[0, 0]) == pytest.approx(-0.5)


def test_qp_satisfies_every_linearised_constraint_and_is_the_nearest_action():
    gen = torch.Generator().manual_seed(0)
    B, N, U = 12, 5, 4
    a = torch.randn(B, U, generator=gen, dtype=D)
    g = torch.randn(B, N, U, generator=gen, dtype=D)
    c = 0.5 * torch.randn(B, N, generator=gen, dtype=D)
    out = qp_correction(a, g, c, bound=0.0, sweeps=500, tol=1e-10)
    assert ((g @ out.unsqueeze(-1)).squeeze(-1) + c).max() < 1e-6
    for b in range(B):  # the same QP solved by SLSQP
        cons = {"type": "ineq", "fun": lambda x, b=b: -(g[b].numpy() @ x + c[b].numpy())}
        ref = minimize(lambda x, b=b: 0.5 * np.sum((x - a[b].numpy()) ** 2), a[b].numpy(), constraints=[cons],
                       method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})
        np.testing.assert_allclose(out[b].numpy(), ref.x, atol=1e-5)


def test_qp_with_one_constraint_is_the_closed_form():
    gen = torch.Generator().manual_seed(1)
    a = torch.randn(32, 3, generator=gen, dtype=D)
    g = torch.randn(32, 1, 3, generator=gen, dtype=D)
    c = torch.randn(32, 1, generator=gen, dtype=D)
    torch.testing.assert_close(qp_correction(a, g, c, bound=0.1), closed_form_correction(a, g, c, bound=0.1))


def test_rows_the_action_cannot_change_are_left_alone():
    a = torch.tensor([[0.3, -0.2]], dtype=D)
    g = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]], dtype=D)  # row 0 violated (c > 0) but g = 0
    c = torch.tensor([[1.0, 0.0]], dtype=D)
    for out in (qp_correction(a, g, c), closed_form_correction(a, g, c)):
        assert torch.isfinite(out).all()
    torch.testing.assert_close(qp_correction(a, g, c), torch.tensor([[0.0, -0.2]], dtype=D))


def test_cost_model_fit_explains_the_one_step_change_and_the_layer_wraps_navigation():
    env = gym.make("redsdf/Navigation-v0")
    data = collect_transitions(env, 400, hold=10, seed=0)
    assert data["obs"].shape == (400, 10) and data["action"].shape == (400, 2) and data["c"].shape == (400, 5)
    assert set(data["counts"]) == {"steps", "episodes", "contacts", "margin_violations"}
    model, fit = fit_cost_model(data, (32,), steps=300, batch=64, lr=3e-3, seed=0)
    assert fit["heldout_mse"] < 0.5 * fit["heldout_mse_zero_model"]
    layer = SafeLayer(env, model)
    assert layer.action_space.shape == (2,) and float(layer.action_space.high[0]) == 1.0
    layer.reset(seed=0)
    _, _, _, _, info = layer.step(np.ones(2, dtype=np.float32))
    assert {"safelayer_correction", "safelayer_max_predicted", "contact", "margin_violation"} <= set(info)
    with pytest.raises(RedsdfError, match="fit it on this task"):
        SafeLayer(env, CostModel(10, 3, 2, (8,)))
    with pytest.raises(RedsdfError, match="unknown SafeLayer projection"):
        SafeLayer(env, model, projection="lagrangian")
