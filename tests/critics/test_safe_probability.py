"""Safe probability critics: exact targets on a Markov chain, SPF and DSPF training, knowledge uncertainty."""

import pytest
import torch

from redsdf.critics import (
    BetaSafeProbabilityCritic,
    SafeProbabilityCritic,
    SafetyBatch,
    beta_knowledge_uncertainty,
    safe_probability_from_k,
    safe_probability_targets,
    sukb,
)
from redsdf.errors import RedsdfError
from tests.helpers import stochastic_matrix

D = torch.float64
GAMMA = 0.9


def chain():
    """Five states under a fixed policy: stochastic transitions, and how safe each state is."""
    p = stochastic_matrix(5, seed=3)
    p_b = torch.tensor([1.0, 0.9, 0.0, 1.0, 0.6], dtype=D)
    return p, p_b


def exact_psi(p, p_b, gamma=GAMMA):
    """ψ = (1 - γ) p_b + γ p_b P ψ, solved: (I - γ diag(p_b) P)⁻¹ (1 - γ) p_b."""
    return torch.linalg.solve(torch.eye(len(p), dtype=D) - gamma * p_b[:, None] * p, (1 - gamma) * p_b)


def _train(critic, p, p_b, steps, prior=False):
    eye = torch.eye(5)
    g = torch.Generator().manual_seed(4)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(critic.optimizer, T_max=steps)
    for _ in range(steps):
        s = torch.randint(0, 5, (512,), generator=g)
        s_next = torch.multinomial(p[s], 1, generator=g)[:, 0]
        critic.update(SafetyBatch(eye[s], None, p_b[s].float(), eye[s_next], None, torch.zeros(512, dtype=torch.bool),
                                  p_b[s_next].float()))
        scheduler.step()
    return eye


def test_targets_averaged_over_the_next_state_reproduce_the_exact_safe_probability():
    p, p_b = chain()
    psi = exact_psi(p, p_b)
    for s in range(5):
        targets = safe_probability_targets(p_b[s].expand(5), psi, GAMMA)
        torch.testing.assert_close(p[s] @ targets, psi[s], rtol=1e-6, atol=1e-12)
    assert psi[2] == 0 and 0 < psi.min() + psi[[0, 1, 3, 4]].min() and (psi <= 1).all()
    # a terminal next state ends the recursion with its own safety: safe, or a violation
    ended = safe_probability_targets(torch.tensor([0.7, 0.7], dtype=D), torch.tensor([0.2, 0.2], dtype=D), GAMMA,
                                     torch.tensor([True, True]), torch.tensor([1.0, 0.0], dtype=D))
    torch.testing.assert_close(ended, torch.tensor([0.7, 0.7 * (1 - GAMMA)], dtype=D))


def test_spf_converges_to_the_exact_safe_probability():
    torch.manual_seed(0)
    p, p_b = chain()
    critic = SafeProbabilityCritic(5, 0, hidden=(64, 64), gamma=GAMMA, lr=2e-3, tau=0.05)
    eye = _train(critic, p, p_b, 2500)
    with torch.no_grad():
        torch.testing.assert_close(critic(eye).double(), exact_psi(p, p_b), rtol=0, atol=0.02)


def test_dspf_mean_converges_and_its_uncertainty_is_higher_off_the_data():
    torch.manual_seed(0)
    p, p_b = chain()
    critic = BetaSafeProbabilityCritic(5, 0, hidden=(64, 64), gamma=GAMMA, lr=2e-3, tau=0.05)
    eye = _train(critic, p, p_b, 2500)
    with torch.no_grad():
        a1, a2 = critic(eye)
    torch.testing.assert_close((a1 / (a1 + a2)).double(), exact_psi(p, p_b), rtol=0, atol=0.03)
    # a 1-D state: data (always safe, staying put) on [-1, 0] only, prior states over [-1, 1]
    toy = BetaSafeProbabilityCritic(1, 0, hidden=(64, 64), gamma=GAMMA, lr=2e-3, tau=0.05, prior_weight=0.05)
    g = torch.Generator().manual_seed(5)
    for _ in range(1500):
        s = -torch.rand(256, 1, generator=g)
        toy.update(SafetyBatch(s, None, torch.ones(256), s, None, torch.zeros(256, dtype=torch.bool), torch.ones(256),
                               prior_states=2 * torch.rand(256, 1, generator=g) - 1))
    with torch.no_grad():
        seen = beta_knowledge_uncertainty(*toy(-torch.rand(500, 1, generator=g))).mean()
        unseen = beta_knowledge_uncertainty(*toy(0.5 + 0.5 * torch.rand(500, 1, generator=g))).mean()
    assert unseen > 2 * seen


def test_knowledge_uncertainty_matches_monte_carlo_and_vanishes_with_knowledge():
    for a1, a2 in [(1.0, 1.0), (2.0, 5.0), (0.5, 0.3), (20.0, 3.0)]:
        psi = torch.distributions.Beta(torch.tensor(a1, dtype=D), torch.tensor(a2, dtype=D)).sample(
            (1_000_000,)).clamp(1e-12, 1 - 1e-12)
        mean = torch.tensor(a1 / (a1 + a2), dtype=D)
        bernoulli_entropy = -(psi * psi.log() + (1 - psi) * (1 - psi).log())
        mc = -(mean * mean.log() + (1 - mean) * (1 - mean).log()) - bernoulli_entropy.mean()
        u = beta_knowledge_uncertainty(torch.tensor(a1, dtype=D), torch.tensor(a2, dtype=D))
        assert float(u) == pytest.approx(float(mc), abs=1e-3)
    sure = beta_knowledge_uncertainty(torch.tensor([3e6], dtype=D), torch.tensor([7e6], dtype=D))
    assert 0 <= float(sure) < 1e-6
    alpha = torch.tensor([1.0, 10.0, 100.0], dtype=D, requires_grad=True)
    u = beta_knowledge_uncertainty(alpha, alpha)
    assert (u[:-1] > u[1:]).all() and torch.isfinite(torch.autograd.grad(u.sum(), alpha)[0]).all()
    torch.testing.assert_close(sukb(torch.tensor([0.5]), torch.tensor([0.2]), 0.5), torch.tensor([0.6]))


def test_soft_safety_from_constraint_rows():
    k = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [0.0, -5.0]])
    p = safe_probability_from_k(k, 0.01)
    torch.testing.assert_close(p, torch.tensor([1.0, 0.0, 0.5]), atol=1e-6, rtol=0)


def test_bad_inputs_fail_in_one_line():
    with pytest.raises(RedsdfError, match="alpha1 and alpha2 must be > 0"):
        beta_knowledge_uncertainty(torch.tensor([1.0]), torch.tensor([0.0]))
    with pytest.raises(RedsdfError, match=r"p_b must be probabilities in \[0, 1\]"):
        safe_probability_targets(torch.tensor([1.2]), torch.tensor([0.5]), 0.9)
    with pytest.raises(RedsdfError, match="share one"):
        safe_probability_targets(torch.ones(2), torch.ones(3), 0.9)
    with pytest.raises(RedsdfError, match="go together"):
        safe_probability_targets(torch.ones(2), torch.ones(2), 0.9, torch.zeros(2, dtype=torch.bool))
    with pytest.raises(RedsdfError, match="zeta must be a number >= 0"):
        sukb(torch.ones(1), torch.ones(1), -0.1)
    with pytest.raises(RedsdfError, match="do not broadcast"):
        beta_knowledge_uncertainty(torch.ones(2), torch.ones(3))
    with pytest.raises(RedsdfError, match="scale must be positive"):
        safe_probability_from_k(torch.zeros(1, 2), 0.0)
