"""SafeLayer's pretraining: random-action transitions, then the least-squares fit of the cost model.

The data are ``(o, a, c(s), c(s'))`` with ``a`` uniform in ``[-1, 1]^U`` (each held for a few
steps, so the robot travels far enough to meet the obstacles), ``c`` the task's constraint values
(``k``, exact at the simulated state; see :mod:`redsdf.rl.safelayer`). The fit minimises
``Σ_i ((c_i(s') − c_i(s) − g_i(o)ᵀ a) / scale_i)²`` with Adam; 10 % of the transitions are held
out to report how much of the one-step change the model explains.
"""

from __future__ import annotations

import sys
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from redsdf.rl.safelayer import CostModel, action_bound, constraint_values, task_constraints


def collect_transitions(env: gym.Env, steps: int, hold: int, seed: int, progress: bool = False) -> dict[str, Any]:
    """Drive ``env`` with random actions for ``steps`` steps, resetting at the end of each episode.

    Returns ``obs (M, D)``, ``action (M, U)`` (in ``[-1, 1]``, the environment got it times its
    bound), ``c (M, N)``, ``c_next (M, N)`` (float32 arrays) and the audit counts of the phase:
    ``steps``, ``episodes``, ``contacts``, ``margin_violations`` (exact geometry, as in training).
    """
    constraints, high = task_constraints(env), action_bound(env)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    c = constraint_values(constraints, env.unwrapped)
    rows: dict[str, list] = {"obs": [], "action": [], "c": [], "c_next": []}
    counts = {"steps": steps, "episodes": 1, "contacts": 0, "margin_violations": 0}
    for t in tqdm(range(steps), desc="safelayer pretraining", unit="step", file=sys.stderr, disable=not progress,
                  leave=False):
        if t % hold == 0:
            a = rng.uniform(-1.0, 1.0, high.shape)
        next_obs, _, terminated, truncated, info = env.step((a * high).astype(env.action_space.dtype))
        c_next = constraint_values(constraints, env.unwrapped)
        for key, value in zip(rows, (obs, a, c, c_next)):
            rows[key].append(value)
        counts["contacts"] += bool(info["contact"])
        counts["margin_violations"] += bool(info["margin_violation"])
        obs, c = next_obs, c_next
        if (terminated or truncated) and t < steps - 1:
            obs, _ = env.reset()
            c = constraint_values(constraints, env.unwrapped)
            counts["episodes"] += 1
    return {**{key: np.asarray(value, dtype=np.float32) for key, value in rows.items()}, "counts": counts}


def _normalised_mse(model: CostModel, obs, action, delta) -> float:
    with torch.no_grad():
        pred = (model(obs) @ action.unsqueeze(-1)).squeeze(-1)
        return float((((delta - pred) / model.scale) ** 2).mean())


def fit_cost_model(data: dict[str, Any], hidden: tuple[int, ...], steps: int, batch: int, lr: float,
                   seed: int) -> tuple[CostModel, dict[str, float]]:
    """Fit a :class:`CostModel` to :func:`collect_transitions`' data.

    Returns the model (eval mode) and ``{"heldout_mse", "heldout_mse_zero_model", "train_transitions"}``:
    the held-out mean squared error of the one-step change in units of each row's ``scale`` (the
    change's standard deviation), beside that of predicting no change (``c(s') = c(s)``).
    """
    generator = torch.Generator().manual_seed(seed)
    obs, action = torch.as_tensor(data["obs"]), torch.as_tensor(data["action"])
    delta = torch.as_tensor(data["c_next"] - data["c"])
    order = torch.randperm(len(obs), generator=generator)
    n_val = max(1, len(obs) // 10)
    val, train = order[:n_val], order[n_val:]
    torch.manual_seed(seed)
    model = CostModel(obs.shape[1], delta.shape[1], action.shape[1], hidden)
    model.obs_mean.copy_(obs[train].mean(0))
    model.obs_std.copy_(obs[train].std(0).clamp_min(1e-6))
    model.scale.copy_(delta[train].std(0).clamp_min(1e-6))
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        pick = train[torch.randint(len(train), (min(batch, len(train)),), generator=generator)]
        pred = (model(obs[pick]) @ action[pick].unsqueeze(-1)).squeeze(-1)
        loss = (((delta[pick] - pred) / model.scale) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    zero = float(((delta[val] / model.scale) ** 2).mean())
    return model, {"heldout_mse": _normalised_mse(model, obs[val], action[val], delta[val]),
                   "heldout_mse_zero_model": zero, "train_transitions": len(train)}
