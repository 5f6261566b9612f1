"""SafeLayer (Dalal et al. 2018, "Safe Exploration in Continuous Action Spaces") for several constraints.

Per constraint ``i`` a linear model of the next step's value,

    c_i(s') ≈ c_i(s) + g_i(o)ᵀ a,

where ``c = k`` is the task's constraint value (``env.unwrapped.constraints``, ``k < 0`` safe,
margins included, evaluated exactly at the current state and external state), ``a`` the
agent's action in ``[-1, 1]^U`` (the environment gets ``a`` times its action bound) and
``g_i(o)`` a small MLP of the observation ``o`` learned from random-action data
(:mod:`redsdf.rl.pretrain`). The layer returns the action closest to the agent's whose
linearised next values stay below the bound ``C`` (0 by default):

* ``"closed-form"``: the paper's solution for a single active constraint, for the most violated
  one: ``λ_i = relu((g_iᵀ a + c_i − C) / g_iᵀ g_i)``, ``a* = a − λ_j g_j`` with ``j = argmax λ_i``;
* ``"qp"``: ``min ||a* − a||²`` subject to every ``g_iᵀ a* + c_i ≤ C``, by Hildreth's method
  (exact coordinate ascent on the dual ``λ ≥ 0``, batched in torch), each sweep followed by an
  exact solve on the current active set. With one constraint it is the closed form.

The corrected action is clipped to ``[-1, 1]^U`` (the QP does not know the box), so neither
mode is a guarantee: the model is linear, learned and blind to the obstacles' own motion.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from redsdf.constraints import ConstraintSet
from redsdf.errors import RedsdfError
from redsdf.wrappers import safe_task

PROJECTIONS = ("qp", "closed-form")
#: rows with g_iᵀ g_i below this cannot be changed by the action and are left alone
_TINY = 1e-12


class CostModel(nn.Module):
    """``g(o)`` ``(B, N, U)``: one MLP per constraint row, evaluated together (batched weights).

    The observation is standardised with ``obs_mean`` / ``obs_std`` and every row's output is
    multiplied by ``scale`` (the typical one-step change of that row, in the constraint's units),
    all set by :func:`redsdf.rl.pretrain.fit_cost_model` from the data.

    Args:
        obs_dim: observation length ``D``.
        n_constraints: constraint rows ``N``.
        action_dim: action length ``U``.
        hidden: hidden layer widths of each row's MLP (ReLU).
    """

    def __init__(self, obs_dim: int, n_constraints: int, action_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        sizes = [obs_dim, *hidden, action_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = fan_in ** -0.5  # nn.Linear's default initialisation, per row
            self.weights.append(nn.Parameter(torch.empty(n_constraints, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n_constraints, fan_out).uniform_(-bound, bound)))
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.register_buffer("scale", torch.ones(n_constraints))
        self.n_constraints, self.action_dim = n_constraints, action_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``g`` ``(B, N, U)`` for observations ``(B, D)``: constraint units per unit of action."""
        h = ((obs - self.obs_mean) / self.obs_std).unsqueeze(1).expand(-1, self.n_constraints, -1)
        for layer, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.einsum("bni,nio->bno", h, w) + b
            if layer < len(self.weights) - 1:
                h = torch.relu(h)
        return h * self.scale[:, None]


def _violation(a: torch.Tensor, g: torch.Tensor, c: torch.Tensor, bound: float) -> torch.Tensor:
    """``g_iᵀ a + c_i − C`` ``(B, N)``: the linearised next values above the bound."""
    return (g @ a.unsqueeze(-1)).squeeze(-1) + c - bound


def closed_form_correction(a: torch.Tensor, g: torch.Tensor, c: torch.Tensor, bound: float = 0.0) -> torch.Tensor:
    """The paper's correction of ``a`` ``(B, U)`` for the most violated constraint.

    Args:
        a: actions ``(B, U)``.
        g: cost model ``(B, N, U)``.
        c: current constraint values ``(B, N)``.
        bound: ``C``, the largest allowed next value.

    Returns:
        ``a − λ_j g_j`` ``(B, U)`` with ``λ_i = relu((g_iᵀ a + c_i − C) / g_iᵀ g_i)``, ``j = argmax_i λ_i``.
    """
    norm = (g * g).sum(-1)
    lam = torch.where(norm > _TINY, torch.relu(_violation(a, g, c, bound)) / norm.clamp_min(_TINY), 0.0)
    best = lam.argmax(-1, keepdim=True)  # (B, 1)
    g_best = g.gather(1, best.unsqueeze(-1).expand(-1, 1, g.shape[-1]))[:, 0]
    return a - lam.gather(1, best) * g_best


def _active_set_solution(r: torch.Tensor, gram: torch.Tensor, lam: torch.Tensor, tol: float) -> torch.Tensor:
    """``λ`` ``(B, N)`` with ``H_AA λ_A = r_A`` solved exactly on the active set ``A = {λ_i > 0}``,
    kept per batch row only where it is a KKT point (``λ ≥ 0``, every residual ``≤ tol``, the
    active ones ``0`` within ``tol``)."""
    active = lam > 0
    system = torch.where(active.unsqueeze(-1) & active.unsqueeze(-2), gram, 0.0) + torch.diag_embed((~active).to(r))
    sol, status = torch.linalg.solve_ex(system, torch.where(active, r, 0.0))
    residual = r - (gram @ sol.unsqueeze(-1)).squeeze(-1)
    kkt = ((status == 0) & torch.isfinite(sol).all(-1) & (sol >= 0).all(-1) & (residual <= tol).all(-1)
           & ((residual.abs() <= tol) | ~active).all(-1))
    return torch.where(kkt[:, None], sol, lam)


def qp_correction(a: torch.Tensor, g: torch.Tensor, c: torch.Tensor, bound: float = 0.0, sweeps: int = 20,
                  tol: float = 1e-7) -> torch.Tensor:
    """``argmin ||a* − a||²`` subject to ``g_iᵀ a* + c_i ≤ C`` for all ``i``, by Hildreth's method.

    Coordinate ascent on the dual: ``a* = a − Σ λ_i g_i`` and, row by row,
    ``λ_i ← relu(λ_i + (r_i − (Hλ)_i) / H_ii)`` with ``r = g a + c − C`` and ``H = g gᵀ``. Each
    sweep visits only the rows that can move (violated, or active with a non-zero residual) and
    ends with the exact solution on its active set where that is optimal; it stops when no row
    can move (every linearised constraint within ``tol``) or after ``sweeps``. Linearised
    constraints that no action satisfies leave the last sweep's compromise.

    Args:
        a: actions ``(B, U)``; g: cost model ``(B, N, U)``; c: constraint values ``(B, N)``;
        bound: ``C``; sweeps: most passes over the moving rows; tol: feasibility tolerance
            (constraint units).

    Returns:
        The corrected actions ``(B, U)``.
    """
    r = _violation(a, g, c, bound)  # (B, N)
    gram = g @ g.transpose(1, 2)  # (B, N, N)
    diag = gram.diagonal(dim1=1, dim2=2)
    usable = diag > _TINY
    lam = torch.zeros_like(r)
    for _ in range(sweeps):
        residual = r - (gram @ lam.unsqueeze(-1)).squeeze(-1)  # violation of the corrected action
        moving = (((residual > tol) | ((lam > 0) & (residual.abs() > tol))) & usable).any(0)
        if not moving.any():
            break
        for i in moving.nonzero()[:, 0].tolist():
            step = (r[:, i] - (gram[:, i] * lam).sum(-1)) / diag[:, i].clamp_min(_TINY)
            lam[:, i] = torch.where(usable[:, i], torch.relu(lam[:, i] + step), 0.0)
        lam = _active_set_solution(r, gram, lam, tol)
    return a - (g.transpose(1, 2) @ lam.unsqueeze(-1)).squeeze(-1)


def constraint_values(constraints: ConstraintSet, base: gym.Env) -> np.ndarray:
    """The task's constraint values ``k`` ``(N,)`` (``k < 0`` safe) at its current state and external state."""
    s = torch.as_tensor(np.asarray(base.state, dtype=np.float64))[None]
    z = base.external_state if constraints.external_dim else None
    with torch.no_grad():
        k = constraints.value(s, None if z is None else torch.as_tensor(np.asarray(z, dtype=np.float64))[None])
    return k[0].numpy()


def task_constraints(env: gym.Env) -> ConstraintSet:
    """The task's named :class:`ConstraintSet` (its ``unwrapped`` implements
    :class:`~redsdf.wrappers.SafeTask`); one-line error otherwise."""
    return safe_task(env).constraints


def action_bound(env: gym.Env) -> np.ndarray:
    """The symmetric bound ``(U,)`` of the environment's Box action space; one-line error otherwise."""
    space = env.action_space
    symmetric = (isinstance(space, gym.spaces.Box) and np.isfinite(space.high).all()
                 and np.allclose(space.low, -space.high))
    if not symmetric:
        raise RedsdfError("SafeLayer needs a Box action space with finite symmetric bounds")
    return space.high.astype(np.float64)


class SafeLayer(gym.ActionWrapper):
    """Correct the agent's actions in ``[-1, 1]^U`` with a fitted :class:`CostModel`.

    ``step``'s info gains ``"safelayer_correction"`` (``||a* − a||`` before clipping) and
    ``"safelayer_max_predicted"`` (the largest predicted next value ``max_i c_i + g_iᵀ a*``).

    Args:
        env: a :mod:`redsdf.envs` task (its ``unwrapped`` exposes ``state`` and ``constraints``).
        model: the fitted cost model of this task.
        projection: ``"qp"`` (all constraints) or ``"closed-form"`` (the most violated one).
        bound: ``C`` (constraint units; 0 = the constraints' own margins).
        sweeps: most Hildreth sweeps of ``"qp"``.
    """

    def __init__(self, env: gym.Env, model: CostModel, projection: str = "qp", bound: float = 0.0, sweeps: int = 20):
        super().__init__(env)
        if projection not in PROJECTIONS:
            raise RedsdfError(f"unknown SafeLayer projection '{projection}': choose from {', '.join(PROJECTIONS)}")
        self.constraints = task_constraints(env)
        self.high = action_bound(env)
        if model.n_constraints != self.constraints.dim or model.action_dim != len(self.high):
            raise RedsdfError(f"the cost model has {model.n_constraints} rows x {model.action_dim} actions, the task "
                              f"{self.constraints.dim} x {len(self.high)}: fit it on this task")
        self.model = model.eval()
        self.projection, self.bound, self.sweeps = projection, float(bound), int(sweeps)
        self.action_space = gym.spaces.Box(-1.0, 1.0, self.high.shape, dtype=np.float32)
        self._obs: np.ndarray | None = None
        self._last: dict[str, Any] = {}

    def correct(self, action: np.ndarray) -> np.ndarray:
        """The corrected action ``(U,)`` in ``[-1, 1]^U`` at the current state and observation."""
        if self._obs is None:
            raise RedsdfError("SafeLayer.step before reset: call reset() first")
        a = torch.as_tensor(np.clip(action, -1.0, 1.0), dtype=torch.float32)[None]
        c = torch.as_tensor(constraint_values(self.constraints, self.env.unwrapped), dtype=torch.float32)[None]
        with torch.no_grad():
            g = self.model(torch.as_tensor(self._obs, dtype=torch.float32)[None])
            if self.projection == "qp":
                safe = qp_correction(a, g, c, self.bound, self.sweeps)
            else:
                safe = closed_form_correction(a, g, c, self.bound)
            predicted = _violation(safe, g, c, 0.0)
        self._last = {"safelayer_correction": float(torch.linalg.vector_norm(safe - a)),
                      "safelayer_max_predicted": float(predicted.max())}
        return np.clip(safe[0].numpy(), -1.0, 1.0)

    def action(self, action: np.ndarray) -> np.ndarray:
        """The environment's control ``(U,)``: the corrected action times the action bound."""
        return (self.correct(action) * self.high).astype(self.env.action_space.dtype)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray):
        """Step the environment with the corrected action; the layer's diagnostics go into ``info``."""
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._obs = obs
        return obs, reward, terminated, truncated, {**info, **self._last}
