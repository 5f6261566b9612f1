"""CVaR of a Gaussian and the learned CVaR constraint: Monte Carlo, stability, Jacobians, ATACOM, δ's rule."""

import pytest
import torch

from redsdf.constraints import ATACOM, Constraint, ConstraintSet, ControlAffine, JointLimits
from redsdf.critics import (
    AdaptiveThreshold,
    CVaRConstraint,
    FeasibilityCritic,
    FeasibilityNetwork,
    discounted_cost_to_go,
    gaussian_cvar,
)
from redsdf.critics.base import mlp, mlp_with_input_jacobian
from redsdf.errors import RedsdfError
from tests.helpers import fd_jacobian

D = torch.float64


@pytest.mark.parametrize("alpha", [0.5, 0.9, 0.99])
def test_gaussian_cvar_matches_monte_carlo(alpha):
    mu, sigma = 1.0, 0.5
    z = mu + sigma * torch.randn(1_000_000, generator=torch.Generator().manual_seed(0), dtype=D)
    tail = z.sort().values[int(alpha * len(z)):]
    exact = gaussian_cvar(torch.tensor(mu, dtype=D), torch.tensor(sigma**2, dtype=D), alpha)
    assert float(exact) == pytest.approx(float(tail.mean()), rel=1e-3)


def test_gaussian_cvar_is_stable_at_the_extremes_and_differentiable():
    mu = torch.tensor([0.0, 1.0, 2.0], dtype=D, requires_grad=True)
    var = torch.tensor([0.0, 1e-30, 4.0], dtype=D, requires_grad=True)
    for alpha in (1e-12, 1 - 1e-12):
        out = gaussian_cvar(mu, var, alpha)
        grads = torch.autograd.grad(out.sum(), (mu, var))
        assert torch.isfinite(out).all() and all(torch.isfinite(g).all() for g in grads)
    # as alpha -> 0 the CVaR is the mean; towards 1 it grows like sigma * sqrt(2 log(1 / (1 - alpha)))
    torch.testing.assert_close(gaussian_cvar(mu.detach(), var.detach(), 1e-12), mu.detach(), atol=1e-9, rtol=0)
    top = gaussian_cvar(torch.zeros(()), torch.ones(()), 1 - 1e-9)
    assert 6.0 < float(top) < 7.0


def test_bad_levels_and_variances_fail_in_one_line():
    for alpha in (0.0, 1.0, -0.1, float("nan"), "high"):
        with pytest.raises(RedsdfError, match="alpha must be"):
            gaussian_cvar(torch.zeros(1), torch.ones(1), alpha)
    with pytest.raises(RedsdfError, match="variances must be >= 0"):
        gaussian_cvar(torch.zeros(2), torch.tensor([1.0, -1e-3]), 0.9)


def _constraint(threshold=0.5):
    torch.manual_seed(0)
    critic = FeasibilityCritic(FeasibilityNetwork(3, 2, hidden=(16, 16))).double()
    return CVaRConstraint(critic, 0.9, threshold)


def test_the_cvar_constraint_is_a_constraint_with_exact_jacobians():
    c = _constraint()
    s = torch.randn(4, 3, dtype=D)
    mu, var = c.critic.target(s)
    torch.testing.assert_close(c(s), gaussian_cvar(mu, var, 0.9) - 0.5)
    torch.testing.assert_close(c.jacobian(s), fd_jacobian(c, s), atol=1e-7, rtol=1e-6)
    atacom = ATACOM(ConstraintSet({"box": JointLimits([-1.0] * 3, [1.0] * 3), "learned": c}),
                    ControlAffine.single_integrator(3), contraction=10.0)
    u = atacom(torch.zeros(2, 3, dtype=D), torch.randn(2, 3, dtype=D))
    assert u.shape == (2, 3) and torch.isfinite(u).all()


def test_the_cvar_constraint_refuses_what_it_cannot_use():
    with pytest.raises(RedsdfError, match="action_dim=0"):
        CVaRConstraint(FeasibilityCritic(FeasibilityNetwork(3, 2, action_dim=1)), 0.9, 0.5)
    with pytest.raises(RedsdfError, match="finite and >= 0"):
        _constraint(-1.0)
    with pytest.raises(RedsdfError, match="alpha must be in"):
        CVaRConstraint(FeasibilityCritic(FeasibilityNetwork(3, 2)), 1.5, 0.5)


def test_discounted_cost_to_go():
    costs = torch.tensor([[1.0], [0.0], [2.0]], dtype=D)
    torch.testing.assert_close(discounted_cost_to_go(costs, 0.5), torch.tensor([[1.5], [1.0], [2.0]], dtype=D))


def test_the_threshold_waits_for_the_warm_up_then_follows_the_miscalibration():
    c = _constraint(threshold=0.5)
    states, k = torch.randn(20, 3, dtype=D), torch.full((20, 2), -1.0, dtype=D)  # a safe episode: no cost at all
    rule = AdaptiveThreshold(budget=0.1, rate=0.05, warmup=100)
    rule.update(c, states, k, transitions=50)
    torch.testing.assert_close(c.threshold, torch.full((2,), 0.5, dtype=D))
    predicted = c(states)
    rule.update(c, states, k, transitions=150)
    # residual = (CVaR - δ) - (0 - b): the rule moves δ by rate * mean(clip(residual))
    expected = 0.5 + 0.05 * (predicted + 0.1).clamp(-1, 1).mean(0)
    torch.testing.assert_close(c.threshold, expected.clamp_min(0.0))
    with pytest.raises(RedsdfError, match="one row per state"):
        rule.update(c, states, k[:5], transitions=150)
    with pytest.raises(RedsdfError, match="budget must be a finite number"):
        AdaptiveThreshold(budget=float("nan"))


def test_a_cvar_constraint_of_state_and_external_state_differentiates_both():
    torch.manual_seed(1)
    critic = FeasibilityCritic(FeasibilityNetwork(5, 2, hidden=(16, 16)))  # float32, inputs [s (3), z (2)]
    torch.nn.init.normal_(critic.target.body[-1].weight, std=0.5)
    c = CVaRConstraint(critic, 0.9, 0.1, external_dim=2)
    assert (c.state_dim, c.external_dim) == (3, 2)
    s, z = torch.randn(4, 3, dtype=D), torch.randn(4, 2, dtype=D)
    ev = c.evaluate(s, z, with_z=True)
    assert ev.k.dtype == D
    torch.testing.assert_close(ev.jac, fd_jacobian(lambda v: c(v, z), s, h=1e-3), atol=1e-4, rtol=1e-3)
    torch.testing.assert_close(ev.jac_z, fd_jacobian(lambda v: c(s, v), z, h=1e-3), atol=1e-4, rtol=1e-3)
    with pytest.raises(RedsdfError, match="external_dim must be an integer in"):
        CVaRConstraint(critic, 0.9, 0.1, external_dim=5)


def test_an_untrained_critic_makes_an_inactive_constraint():
    c = CVaRConstraint(FeasibilityCritic(FeasibilityNetwork(3, 2)), 0.9, 0.05)
    assert (c(torch.randn(64, 3)) < 0).all()


def test_the_closed_form_jacobians_match_autograd():
    torch.manual_seed(2)
    body = mlp([4, 8, 8, 3]).double()
    x = torch.randn(5, 4, dtype=D)
    y, jac = mlp_with_input_jacobian(body, x)
    torch.testing.assert_close(y, body(x))
    torch.testing.assert_close(jac, torch.func.vmap(torch.func.jacrev(body))(x))
    critic = FeasibilityCritic(FeasibilityNetwork(5, 2, hidden=(16, 16))).double()
    torch.nn.init.normal_(critic.target.body[-1].weight, std=0.5)
    c = CVaRConstraint(critic, 0.9, 0.1, external_dim=2)
    s, z = torch.randn(6, 3, dtype=D), torch.randn(6, 2, dtype=D)
    closed, autograd = c.evaluate(s, z, with_z=True), Constraint.evaluate(c, s, z, with_z=True)
    for a, b in ((closed.k, autograd.k), (closed.jac, autograd.jac), (closed.jac_z, autograd.jac_z)):
        torch.testing.assert_close(a, b)
    assert c.evaluate(s, z).jac_z is None
