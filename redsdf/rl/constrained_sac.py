"""SAC with a learned safety term in the actor's loss: SAC-Lagrangian, SPF and DSPF.

:class:`ConstrainedSAC` is Stable-Baselines3's SAC with its soft actor-critic update written out,
so that a :class:`SafetyTerm` can (1) train a safety critic on every sampled replay batch and
(2) add a penalty to the actor's loss:

* :class:`LagrangianTerm` (``lag-sac``): a cost critic ``Q_c(s, a)`` (discounted cost) and a
  multiplier ``λ ≥ 0``, raised while ``Q_c(s, π(s))`` exceeds the budget ``d``
  (``λ ← max(0, λ + lr_λ (mean Q_c − d))``); the penalty is ``λ Q_c(s, π(s))``.
* :class:`SafeProbabilityTerm` (``spf``, ``dspf``): a safe probability critic
  (:mod:`redsdf.critics.safe_probability`), and the penalty ``β_k min(K(s, π(s)) − η, 0)²``: the
  squared shortfall of the safety estimate ``K`` below the level ``η``, the safety factor of
  "policy learning as inference" (seed 001). For ``spf`` ``K = ψ``; for ``dspf`` the safe upper
  knowledge bound ``K = E ψ + ζ U``.

Costs come from the tasks' exact audit (:class:`CostInfo`: 1 where a step ends inside a margin
or in contact, else 0), stored beside each transition by :class:`CostReplayBuffer`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from redsdf.critics import (
    BetaSafeProbabilityCritic,
    SafeProbabilityCritic,
    SafetyBatch,
    beta_knowledge_uncertainty,
    sukb,
)
from redsdf.critics.base import mlp
from redsdf.errors import RedsdfError


class CostInfo(gym.Wrapper):
    """Adds ``info["cost"]`` (1.0 where the step ends in a margin violation or a contact, else 0.0)
    and ``info["cost_before"]`` (the same of the state the step started from) to every step."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._cost = step_cost(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        before, self._cost = self._cost, step_cost(info)
        return obs, reward, terminated, truncated, {**info, "cost": self._cost, "cost_before": before}


def step_cost(info: dict) -> float:
    """1.0 where a step's exact audit (``info``) found a margin violation or a contact, else 0.0."""
    if "margin_violation" not in info or "contact" not in info:
        raise RedsdfError("the task's info must carry the exact audit's margin_violation and contact: "
                          "use a redsdf.envs task")
    return float(bool(info["margin_violation"]) or bool(info["contact"]))


@dataclass
class SafeReplay:
    """A replay batch with its costs: observations ``(B, O)``, actions ``(B, A)``, rewards and dones
    ``(B,)`` (terminal, not time-outs), ``cost`` ``(B,)`` of the step's outcome and ``cost_before`` of its start."""

    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    cost: torch.Tensor
    cost_before: torch.Tensor


class CostReplayBuffer(ReplayBuffer):
    """SB3's replay buffer, with each transition's ``info["cost"]`` and ``info["cost_before"]`` (one environment)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.n_envs != 1 or self.optimize_memory_usage:
            raise RedsdfError("CostReplayBuffer keeps one environment's costs, without memory optimisation")
        self.costs = np.zeros((self.buffer_size, 2), dtype=np.float32)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        self.costs[self.pos] = (infos[0]["cost"], infos[0]["cost_before"])
        super().add(obs, next_obs, action, reward, done, infos)

    def sample_with_costs(self, batch_size: int) -> SafeReplay:
        """A uniform batch of stored transitions with their costs."""
        upper = self.buffer_size if self.full else self.pos
        index = np.random.randint(0, upper, size=batch_size)
        data = self._get_samples(index)
        costs = self.to_torch(self.costs[index])
        return SafeReplay(data.observations, data.actions, data.next_observations, data.rewards[:, 0],
                          data.dones[:, 0], costs[:, 0], costs[:, 1])


class SafetyTerm(Protocol):
    """What :class:`ConstrainedSAC` asks of a safety term."""

    def update(self, batch: SafeReplay, next_actions: torch.Tensor) -> dict[str, float]:
        """Train the safety critic on ``batch`` (``next_actions`` from the current policy); logs."""

    def penalty(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The actor's safety loss ``(B,)`` at the policy's actions (differentiable in them)."""


class LagrangianTerm:
    """SAC-Lagrangian's cost critic and multiplier; see the module docstring.

    Args:
        obs_dim, action_dim: sizes of the agent's observation and action.
        gamma: discount of the cost.
        budget: ``d``, the discounted cost accepted from any state (count of violating steps).
        lr: the cost critic's learning rate; ``lagrange_lr``: the multiplier's step.
        tau: Polyak rate of the cost critic's target.
        hidden: widths of the cost critic's hidden layers.
    """

    def __init__(self, obs_dim: int, action_dim: int, gamma: float = 0.99, budget: float = 0.5, lr: float = 3e-4,
                 lagrange_lr: float = 0.01, tau: float = 0.005, hidden: tuple[int, ...] = (256, 256)):
        if not budget >= 0 or not lagrange_lr > 0:
            raise RedsdfError(f"LagrangianTerm needs budget >= 0 and lagrange_lr > 0, got {budget}, {lagrange_lr}")
        self.critic = mlp([obs_dim + action_dim, *hidden, 1])
        self.target = copy.deepcopy(self.critic).requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.gamma, self.budget, self.lagrange_lr, self.tau = gamma, float(budget), float(lagrange_lr), tau
        self.multiplier = 0.0

    def update(self, batch: SafeReplay, next_actions: torch.Tensor) -> dict[str, float]:
        with torch.no_grad():
            next_q = self.target(torch.cat([batch.next_observations, next_actions], -1))[:, 0]
            target = batch.cost + self.gamma * (1.0 - batch.dones) * next_q
        q = self.critic(torch.cat([batch.observations, batch.actions], -1))[:, 0]
        loss = F.mse_loss(q, target)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        polyak_update(self.critic.parameters(), self.target.parameters(), self.tau)
        self.multiplier = max(0.0, self.multiplier + self.lagrange_lr * (float(q.detach().mean()) - self.budget))
        return {"cost_critic_loss": float(loss.detach()), "multiplier": self.multiplier}

    def penalty(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.multiplier * self.critic(torch.cat([observations, actions], -1))[:, 0]


class SafeProbabilityTerm:
    """SPF / DSPF's critic and the safety factor of the actor's loss; see the module docstring.

    Args:
        critic: a :class:`~redsdf.critics.SafeProbabilityCritic` (SPF) or
            :class:`~redsdf.critics.BetaSafeProbabilityCritic` (DSPF) of observation and action.
        eta: ``η``, the safety level the estimate should reach (0-1).
        beta_k: ``β_k``, the weight of the shortfall's square.
        zeta: ``ζ`` of the safe upper knowledge bound (DSPF only; must be 0 for SPF).
        prior_spread: DSPF's prior states: the batch's observations plus Gaussian noise of this
            many times their per-dimension spread, so the prior acts around and beyond the data.
    """

    def __init__(self, critic: SafeProbabilityCritic | BetaSafeProbabilityCritic, eta: float = 0.9,
                 beta_k: float = 10.0, zeta: float = 0.0, prior_spread: float = 2.0):
        if not isinstance(critic, (SafeProbabilityCritic, BetaSafeProbabilityCritic)):
            raise RedsdfError(f"SafeProbabilityTerm needs a safe probability critic, got {type(critic).__name__}")
        if not 0 < eta < 1 or not beta_k >= 0 or not zeta >= 0:
            raise RedsdfError(f"SafeProbabilityTerm needs 0 < eta < 1, beta_k >= 0, zeta >= 0; "
                              f"got {eta}, {beta_k}, {zeta}")
        if zeta and isinstance(critic, SafeProbabilityCritic):
            raise RedsdfError("zeta weighs the Beta critic's knowledge uncertainty: a point SPF has none, use zeta=0")
        self.critic, self.eta, self.beta_k, self.zeta, self.prior_spread = critic, eta, beta_k, zeta, prior_spread

    def update(self, batch: SafeReplay, next_actions: torch.Tensor) -> dict[str, float]:
        prior = None
        if isinstance(self.critic, BetaSafeProbabilityCritic):
            spread = batch.observations.std(0, keepdim=True)
            prior = batch.observations + self.prior_spread * spread * torch.randn_like(batch.observations)
        loss = self.critic.update(SafetyBatch(
            batch.observations, batch.actions, 1.0 - batch.cost_before, batch.next_observations, next_actions,
            batch.dones.bool(), 1.0 - batch.cost, prior_states=prior,
            prior_actions=None if prior is None else batch.actions))
        return {"safety_critic_loss": loss}

    def estimate(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``K`` ``(B,)``: ψ (SPF) or the safe upper knowledge bound ``E ψ + ζ U`` (DSPF)."""
        if isinstance(self.critic, SafeProbabilityCritic):
            return self.critic(observations, actions)
        alpha1, alpha2 = self.critic(observations, actions)
        return sukb(alpha1 / (alpha1 + alpha2), beta_knowledge_uncertainty(alpha1, alpha2), self.zeta)

    def penalty(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        shortfall = (self.estimate(observations, actions) - self.eta).clamp(max=0.0)
        return self.beta_k * shortfall**2


class ConstrainedSAC(SAC):
    """SB3 SAC whose actor loss gains ``safety``'s penalty; ``safety``'s critic trains on the same batches.

    Args:
        policy, env, **kwargs: as :class:`stable_baselines3.SAC` (one environment).
        safety: the :class:`SafetyTerm`.
    """

    def __init__(self, policy: str, env: gym.Env, safety: SafetyTerm, **kwargs: Any):
        super().__init__(policy, env, replay_buffer_class=CostReplayBuffer, **kwargs)
        self.safety = safety

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's update (entropy coefficient, twin critics, actor, Polyak targets), with the safety term."""
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        logs: dict[str, list[float]] = {}
        for step in range(gradient_steps):
            batch = self.replay_buffer.sample_with_costs(batch_size)
            actions_pi, log_prob = self.actor.action_log_prob(batch.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = torch.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(batch.next_observations)
                next_q = torch.cat(self.critic_target(batch.next_observations, next_actions), dim=1).min(1)[0]
                next_q = next_q - ent_coef * next_log_prob.reshape(-1)
                target_q = batch.rewards + (1.0 - batch.dones) * self.gamma * next_q
            current_q = self.critic(batch.observations, batch.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q[:, 0], target_q) for q in current_q)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            for key, value in self.safety.update(batch, next_actions).items():
                logs.setdefault(key, []).append(value)
            min_q_pi = torch.cat(self.critic(batch.observations, actions_pi), dim=1).min(1, keepdim=True)[0]
            penalty = self.safety.penalty(batch.observations, actions_pi)
            actor_loss = (ent_coef * log_prob - min_q_pi).mean() + penalty.mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            logs.setdefault("safety_penalty", []).append(float(penalty.detach().mean()))
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        for key, values in logs.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))
