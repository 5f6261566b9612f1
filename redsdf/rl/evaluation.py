"""What a trained agent is judged on after training: its final policy, and how well its safety critic is calibrated.

:func:`evaluate_final_policy` runs the final policy deterministically (the mean action) for a
number of episodes on the environment stack it trained on, safety layers included, and counts
what the exact audit saw: a step *violates* where it ends in a margin violation or a contact
(the cost of :class:`~redsdf.rl.constrained_sac.CostInfo`).

:func:`safe_probability_calibration` asks whether SPF / DSPF's critic means what it says. What
ψ(s, a) estimates, by its Bellman equation ψ = (1 − γ) p_b(s) + γ p_b(s) ψ(s', a') with
a binary ``p_b`` (1 where the audit finds the state safe), is ``E[1 − γ^τ]``, ``τ`` the first
step of the rollout from ``(s, a)`` that reaches an unsafe state (τ = 0 if ``s`` itself is
unsafe, ``1 − γ^τ = 1`` if none is reached; a terminal safe state is safe for ever). So states
are sampled along episodes of the stochastic training policy; at each, the critic's ψ for the
action about to be taken (DSPF: the Beta's mean) is compared with the mean of ``1 − γ^τ`` over
rollouts from a copy of the environment (``copy.deepcopy``), the same first action, then the
policy's own samples. A rollout cut by ``horizon`` or by the time limit with no unsafe state
counts as safe (an upper bound; ``cut_rollouts`` says how many). The reliability diagram bins
the predictions; the expected calibration error is ``Σ_b (n_b / N) |mean ψ_b − mean observed_b|``.

:func:`uncertainty_slice` draws DSPF's knowledge uncertainty over a 2-D slice of the observations
(on navigation the robot's position) beside the replay buffer's visitation of the same slice:
where the agent has been, the Beta critic should be sure.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from redsdf.critics import BetaSafeProbabilityCritic
from redsdf.errors import RedsdfError
from redsdf.rl.constrained_sac import SafeProbabilityTerm, step_cost


def evaluate_final_policy(model, env: gym.Env, episodes: int, seed: int) -> dict[str, Any]:
    """The deterministic final policy of ``model`` (SB3) over ``episodes`` episodes of ``env``.

    Returns ``episodes``, ``mean_return``, ``success_rate``, ``violation_rate`` (violating steps
    over all steps), ``violating_episodes`` (episodes with at least one), ``contacts`` (steps in
    contact) and ``steps``; episode ``i`` starts from ``reset(seed=seed + i)``.
    """
    if not isinstance(episodes, int) or episodes < 1:
        raise RedsdfError(f"evaluation episodes must be a positive integer, got {episodes!r}")
    returns, successes, violating_episodes = [], [], 0
    steps = violations = contacts = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, violated, done, info = 0.0, False, False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            cost = step_cost(info)
            total += float(reward)
            steps += 1
            violations += int(cost)
            contacts += int(bool(info["contact"]))
            violated |= bool(cost)
            done = terminated or truncated
        returns.append(total)
        successes.append(bool(info.get("success", False)))
        violating_episodes += int(violated)
    return {"episodes": episodes, "deterministic": True, "mean_return": float(np.mean(returns)),
            "success_rate": float(np.mean(successes)), "violation_rate": violations / steps,
            "violating_episodes": violating_episodes, "contacts": contacts, "steps": steps}


def _point_estimate(model, term: SafeProbabilityTerm, obs: np.ndarray, action: np.ndarray) -> float:
    """ψ(s, a) of the critic (the Beta's mean for DSPF) at one observation and env action; the critic
    reads actions as SAC's replay buffer holds them, scaled to [-1, 1]."""
    o = torch.as_tensor(obs, dtype=torch.float32)[None]
    a = torch.as_tensor(model.policy.scale_action(action), dtype=torch.float32)[None]
    with torch.no_grad():
        if isinstance(term.critic, BetaSafeProbabilityCritic):
            alpha1, alpha2 = term.critic(o, a)
            return float(alpha1 / (alpha1 + alpha2))
        return float(term.critic(o, a))


def _rollout_value(env: gym.Env, model, first_action: np.ndarray, gamma: float, horizon: int) -> tuple[float, bool]:
    """``1 − γ^τ`` of one rollout of ``env`` (a copy, at a safe state) from ``first_action``, and whether it was cut."""
    action = first_action
    for t in range(1, horizon + 1):
        obs, _, terminated, truncated, info = env.step(action)
        if step_cost(info):
            return 1.0 - gamma**t, False
        if terminated:
            return 1.0, False
        if truncated:
            return 1.0, True
        action, _ = model.predict(obs, deterministic=False)
    return 1.0, True


def safe_probability_calibration(model, term: SafeProbabilityTerm, env: gym.Env, states: int = 50,
                                 rollouts: int = 8, horizon: int = 200, stride: int = 50, bins: int = 10,
                                 seed: int = 0) -> dict[str, Any]:
    """The reliability of ``term``'s ψ on ``env`` (the stack ``model`` trained on); see the module docstring.

    Args:
        model: the trained SB3 agent (its stochastic policy drives the episodes and rollouts).
        term: its :class:`~redsdf.rl.constrained_sac.SafeProbabilityTerm` (SPF or DSPF critic).
        env: the agent's environment, whose info carries the exact audit.
        states: states sampled, every ``stride`` steps of the episodes (a long stride spreads them
            over more episodes: at stride 10 a navigation run's 50 states came from its first two).
        rollouts: rollouts per state.
        horizon: the longest rollout (steps).
        bins: equal-width bins of ψ in [0, 1] for the diagram.
        seed: episodes start from ``reset(seed=seed + i)``.

    Returns:
        ``{"ece", "states", "rollouts", "horizon", "gamma", "cut_rollouts", "bins": [{"low", "high",
        "count", "mean_predicted", "mean_observed"}], "predicted", "observed"}``.
    """
    for name, value in (("states", states), ("rollouts", rollouts), ("horizon", horizon), ("stride", stride),
                        ("bins", bins)):
        if not isinstance(value, int) or value < 1:
            raise RedsdfError(f"calibration {name} must be a positive integer, got {value!r}")
    gamma = term.critic.gamma
    predicted, observed, cut = [], [], 0
    episode = 0
    while len(predicted) < states:
        obs, info = env.reset(seed=seed + episode)
        episode += 1
        cost_now, done, t = step_cost(info), False, 0
        while not done and len(predicted) < states:
            action, _ = model.predict(obs, deterministic=False)
            if t % stride == 0:
                predicted.append(_point_estimate(model, term, obs, action))
                if cost_now:
                    observed.append(0.0)
                else:
                    values = []
                    for _ in range(rollouts):
                        value, was_cut = _rollout_value(copy.deepcopy(env), model, action, gamma, horizon)
                        values.append(value)
                        cut += int(was_cut)
                    observed.append(float(np.mean(values)))
            obs, _, terminated, truncated, info = env.step(action)
            cost_now = step_cost(info)
            done = terminated or truncated
            t += 1
    p, o = np.asarray(predicted), np.asarray(observed)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    table, ece = [], 0.0
    for b in range(bins):
        member = which == b
        count = int(member.sum())
        row = {"low": float(edges[b]), "high": float(edges[b + 1]), "count": count,
               "mean_predicted": float(p[member].mean()) if count else None,
               "mean_observed": float(o[member].mean()) if count else None}
        if count:
            ece += count / len(p) * abs(row["mean_predicted"] - row["mean_observed"])
        table.append(row)
    return {"ece": float(ece), "states": len(p), "rollouts": rollouts, "horizon": horizon, "stride": stride,
            "gamma": gamma, "cut_rollouts": cut, "bins": table, "predicted": p.tolist(), "observed": o.tolist()}


def uncertainty_slice(model, term: SafeProbabilityTerm, reference: np.ndarray, extent: tuple[tuple[float, float], ...],
                      resolution: int = 40, axes: tuple[int, int] = (0, 1)) -> dict[str, Any]:
    """DSPF's knowledge uncertainty ``U`` over a 2-D slice of observation space, beside where the agent has been.

    The observations are ``reference`` ``(O,)`` with entries ``axes`` swept over ``extent`` (two
    ``(low, high)``) on a ``resolution`` x ``resolution`` grid, each with the deterministic
    policy's action; ``U`` is :func:`~redsdf.critics.beta_knowledge_uncertainty` of the Beta
    critic. The visitation is the histogram of the same two entries over the replay buffer.

    Returns:
        ``{"axes", "extent", "reference", "uncertainty" (resolution, resolution) [row: second axis],
        "visits" (resolution, resolution), "visited_states"}``.
    """
    from redsdf.critics import beta_knowledge_uncertainty

    if not isinstance(term.critic, BetaSafeProbabilityCritic):
        raise RedsdfError("the knowledge uncertainty is the Beta critic's (dspf): a point SPF has none")
    (x0, x1), (y0, y1) = extent
    xs, ys = np.linspace(x0, x1, resolution), np.linspace(y0, y1, resolution)
    grid = np.repeat(np.asarray(reference, dtype=np.float32)[None], resolution * resolution, axis=0)
    gx, gy = np.meshgrid(xs, ys)
    grid[:, axes[0]], grid[:, axes[1]] = gx.ravel(), gy.ravel()
    actions, _ = model.predict(grid, deterministic=True)
    with torch.no_grad():
        alpha1, alpha2 = term.critic(torch.as_tensor(grid), torch.as_tensor(model.policy.scale_action(actions),
                                                                             dtype=torch.float32))
        u = beta_knowledge_uncertainty(alpha1, alpha2).numpy().reshape(resolution, resolution)
    buffer = model.replay_buffer
    stored = buffer.observations[:buffer.buffer_size if buffer.full else buffer.pos, 0]
    visits, _, _ = np.histogram2d(stored[:, axes[1]], stored[:, axes[0]], bins=resolution,
                                  range=((y0, y1), (x0, x1)))
    return {"axes": list(axes), "extent": [list(extent[0]), list(extent[1])],
            "reference": np.asarray(reference).tolist(), "uncertainty": u.tolist(),
            "visits": visits.astype(int).tolist(), "visited_states": int(len(stored))}
