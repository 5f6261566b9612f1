"""SAC with a safety term: costs beside each transition, the Lagrangian multiplier, the safety factor's gradient."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import redsdf.envs  # noqa: F401  (registers the tasks)
from redsdf.critics import BetaSafeProbabilityCritic, SafeProbabilityCritic
from redsdf.errors import RedsdfError
from redsdf.rl.constrained_sac import ConstrainedSAC, CostInfo, LagrangianTerm, SafeProbabilityTerm, SafeReplay


def _batch(cost: float, n: int = 64, obs_dim: int = 10, action_dim: int = 2) -> SafeReplay:
    g = torch.Generator().manual_seed(0)
    return SafeReplay(torch.randn(n, obs_dim, generator=g), torch.rand(n, action_dim, generator=g) * 2 - 1,
                      torch.randn(n, obs_dim, generator=g), torch.zeros(n), torch.zeros(n), torch.full((n,), cost),
                      torch.full((n,), cost))


def test_cost_info_reports_the_outcome_and_the_start_of_each_step():
    env = CostInfo(gym.make("redsdf/Navigation-v0"))
    env.reset(seed=0)
    info = env.step(np.zeros(2, dtype=np.float32))[-1]
    assert info["cost"] == float(info["margin_violation"] or info["contact"]) and info["cost_before"] == 0.0


def test_the_replay_keeps_each_transitions_costs():
    model = ConstrainedSAC("MlpPolicy", CostInfo(gym.make("redsdf/Navigation-v0")), safety=LagrangianTerm(10, 2),
                           learning_starts=10_000, buffer_size=100, seed=0)
    buffer = model.replay_buffer
    for i in range(5):
        buffer.add(np.full((1, 10), i, np.float32), np.zeros((1, 10), np.float32), np.zeros((1, 2), np.float32),
                   np.zeros(1), np.zeros(1), [{"cost": float(i % 2), "cost_before": float(i == 3)}])
    batch = buffer.sample_with_costs(50)
    np.testing.assert_array_equal(batch.cost.numpy(), batch.observations[:, 0].numpy() % 2)
    np.testing.assert_array_equal(batch.cost_before.numpy(), (batch.observations[:, 0] == 3).float().numpy())


def test_the_multiplier_rises_while_the_cost_exceeds_the_budget_and_falls_to_zero_otherwise():
    torch.manual_seed(0)
    term = LagrangianTerm(10, 2, budget=0.5, lr=3e-3, lagrange_lr=0.05, tau=0.05, hidden=(16, 16))
    for _ in range(200):
        term.update(_batch(1.0), torch.zeros(64, 2))
    assert term.multiplier > 0.5
    costly = term.penalty(_batch(1.0).observations, torch.zeros(64, 2)).mean()
    assert costly > 0
    for _ in range(400):
        term.update(_batch(0.0), torch.zeros(64, 2))
    assert term.multiplier == 0.0


@pytest.mark.parametrize("critic_class, zeta", [(SafeProbabilityCritic, 0.0), (BetaSafeProbabilityCritic, 1.0)])
def test_the_safety_factor_penalises_a_shortfall_below_eta_and_its_gradient_reaches_the_action(critic_class, zeta):
    torch.manual_seed(0)
    term = SafeProbabilityTerm(critic_class(10, 2, hidden=(16, 16), lr=3e-3), eta=0.9, beta_k=10.0, zeta=zeta)
    for _ in range(150):
        term.update(_batch(1.0), torch.zeros(64, 2))  # everything unsafe: the estimate falls
    actions = torch.zeros(64, 2, requires_grad=True)
    penalty = term.penalty(_batch(1.0).observations, actions)
    assert (penalty > 0).all() and (term.estimate(_batch(1.0).observations, actions) < 0.9).all()
    (grad,) = torch.autograd.grad(penalty.sum(), actions)
    assert grad.abs().sum() > 0


def test_bad_settings_fail_in_one_line():
    with pytest.raises(RedsdfError, match="zeta weighs"):
        SafeProbabilityTerm(SafeProbabilityCritic(10, 2), zeta=1.0)
    with pytest.raises(RedsdfError, match="0 < eta < 1"):
        SafeProbabilityTerm(SafeProbabilityCritic(10, 2), eta=1.5)
    with pytest.raises(RedsdfError, match="budget >= 0"):
        LagrangianTerm(10, 2, budget=-1.0)
    with pytest.raises(RedsdfError, match="exact audit"):
        env = CostInfo(gym.make("CartPole-v1"))
        env.reset(seed=0)
