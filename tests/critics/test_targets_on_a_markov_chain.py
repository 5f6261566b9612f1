"""The feasibility targets on a small Markov chain whose V_F mean and variance are known exactly."""

import pytest
import torch

from redsdf.critics import FeasibilityBatch, FeasibilityCritic, FeasibilityNetwork, feasibility_targets
from redsdf.errors import RedsdfError
from tests.helpers import stochastic_matrix

D = torch.float64
GAMMA = 0.9


def chain():
    """Five states, stochastic transitions, two constraint rows (violated in some states)."""
    p = stochastic_matrix(5, seed=1)
    k = torch.tensor([[-0.2, 0.3], [0.5, -0.1], [-0.4, -0.3], [0.1, 0.2], [-0.1, 0.6]], dtype=D)
    return p, k


def exact_moments(p, k, gamma=GAMMA):
    """Mean and variance (5, 2) of V_F(s) = Σ γᵗ max(k(s_t), 0): μ = (I - γP)⁻¹ c and the second
    moment M = (I - γ²P)⁻¹ (c² + 2γ c ⊙ Pμ)."""
    c = k.clamp_min(0.0)
    eye = torch.eye(len(p), dtype=D)
    mu = torch.linalg.solve(eye - gamma * p, c)
    second = torch.linalg.solve(eye - gamma**2 * p, c**2 + 2 * gamma * c * (p @ mu))
    return mu, second - mu**2


def test_targets_averaged_over_the_next_state_reproduce_the_exact_fixed_point():
    p, k = chain()
    mu, var = exact_moments(p, k)
    for s in range(5):
        n = len(p)
        mu_t, var_t = feasibility_targets(k[s].expand(n, -1), mu[s].expand(n, -1), mu, var, GAMMA,
                                          torch.zeros(n, dtype=torch.bool))
        torch.testing.assert_close(p[s] @ mu_t, mu[s], rtol=1e-4, atol=1e-10)
        torch.testing.assert_close(p[s] @ var_t, var[s], rtol=1e-4, atol=1e-10)
    assert (var > 1e-3).all()  # the transitions' noise makes a real variance


def test_a_terminal_transition_has_no_value_beyond_it():
    k = torch.tensor([[0.3, -0.2]], dtype=D)
    mu_t, var_t = feasibility_targets(k, torch.tensor([[0.3, 0.0]], dtype=D), torch.full((1, 2), 5.0, dtype=D),
                                      torch.full((1, 2), 7.0, dtype=D), GAMMA, torch.tensor([True]))
    torch.testing.assert_close(mu_t, torch.tensor([[0.3, 0.0]], dtype=D))
    torch.testing.assert_close(var_t, torch.zeros(1, 2, dtype=D), atol=1e-12, rtol=0)


def test_a_trained_critic_converges_to_the_exact_moments():
    torch.manual_seed(0)
    p, k = chain()
    mu, var = exact_moments(p, k)
    eye = torch.eye(5)
    critic = FeasibilityCritic(FeasibilityNetwork(5, 2, hidden=(64, 64)), gamma=GAMMA, lr=3e-3, tau=0.1)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(critic.optimizer, T_max=3000)
    g = torch.Generator().manual_seed(2)
    for _ in range(3000):
        s = torch.randint(0, 5, (512,), generator=g)
        s_next = torch.multinomial(p[s], 1, generator=g)[:, 0]
        critic.update(FeasibilityBatch(eye[s], k[s].float(), eye[s_next], torch.zeros(512, dtype=torch.bool)))
        scheduler.step()
    with torch.no_grad():
        mu_hat, var_hat = critic(eye)
    torch.testing.assert_close(mu_hat.double(), mu, rtol=0.02, atol=0.02 * float(mu.max()))
    torch.testing.assert_close(var_hat.double(), var, rtol=0.02, atol=0.02 * float(var.max()))


def test_bad_inputs_fail_in_one_line():
    k = torch.zeros(3, 2)
    with pytest.raises(RedsdfError, match=r"gamma must be in \[0, 1\)"):
        feasibility_targets(k, k, k, k, 1.0, torch.zeros(3, dtype=torch.bool))
    with pytest.raises(RedsdfError, match="share one"):
        feasibility_targets(k, k[:, :1], k, k, 0.9, torch.zeros(3, dtype=torch.bool))
    with pytest.raises(RedsdfError, match="one flag per transition"):
        feasibility_targets(k, k, k, k, 0.9, torch.zeros(2, dtype=torch.bool))
    critic = FeasibilityCritic(FeasibilityNetwork(4, 3))
    with pytest.raises(RedsdfError, match="build the critic with rows=2"):
        critic.update(FeasibilityBatch(torch.zeros(3, 4), k, torch.zeros(3, 4), torch.zeros(3, dtype=torch.bool)))
    with pytest.raises(RedsdfError, match="drop the action"):
        critic(torch.zeros(3, 4), torch.zeros(3, 1))
