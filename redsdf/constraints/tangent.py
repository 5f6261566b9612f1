"""Batched linear algebra of ATACOM: the damped pseudo-inverse and the smooth tangent basis.

The augmented control Jacobian has inequality rows ``[H, diag(a)]`` (``H = J_k G`` ``(B, N, U)``,
slack gains ``a`` ``(B, N)``) and equality rows ``[E, 0]`` (``E = J_l G`` ``(B, L, U)``).
Equality rows are treated as rows with a fixed, tiny virtual slack gain ``eps``; then every
row has its own slack column, the Jacobian always has full row rank, and redundant rows
(two constraints with the same gradient, an over-determined equality set) cannot break it.

With ``Hf = [H; E]`` and row weights ``D = [a², eps²]``, every quantity reduces to
``U x U`` SPD matrices (Woodbury identity), never ``M x M`` ones:

* tangent basis: the null vectors ``[u; -H u / a]`` are parametrised by their control part
  ``u``, i.e. the fixed reference complement ``[I; 0]`` projected onto the null space along
  the slack coordinates. Orthonormalising ``N0 = [I; -D^-1/2 Hf]`` by Cholesky
  (Gram-Schmidt in the fixed order of the controls) gives ``B_u = N0 L⁻ᵀ`` with
  ``L Lᵀ = K = I + Hfᵀ D⁻¹ Hf``. ``K ⪰ I`` always, ``L`` has a positive diagonal, so the
  basis is smooth in the state, with no sign or order flips and no rank decisions. ``K`` is
  formed explicitly, so ``B_uᵀ B_u = I`` holds to about ``eps_machine · max(|h|² / a²)``: to
  1e-9 inside the safe set, and to about 1e-4 for rows whose gain sits at the slack's lower
  clip (violated constraints). ``J_u B_u = 0`` holds to rounding on inequality rows and to
  ``O(eps)`` on equality rows.
* damped pseudo-inverse: ``v = J_uᵀ (J_u J_uᵀ + δ² I)⁻¹ r``, whose control part is
  ``K_δ⁻¹ Hfᵀ (r / (D + δ²))`` with ``K_δ = I + Hfᵀ (D + δ²)⁻¹ Hf``. ``|v| ≤ |r| / (2 δ)``
  near singular ``J_u``; far from singular the damping changes ``J_u v`` by a relative
  ``δ² / σ²``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class TangentSystem:
    """Factorised ATACOM system for a batch.

    ``rows`` ``(B, M, U)`` is ``Hf``; ``damped_weights`` ``(B, M)`` is ``D + δ²``; ``chol``
    ``(B, U, U)`` is the lower Cholesky factor of ``K`` (basis) and ``chol_damped`` that of ``K_δ``.
    """

    rows: torch.Tensor
    damped_weights: torch.Tensor
    chol: torch.Tensor
    chol_damped: torch.Tensor

    @classmethod
    def build(cls, rows: torch.Tensor, weights: torch.Tensor, damping: float) -> "TangentSystem":
        """Factorise ``K`` and (if ``damping > 0``) ``K_δ`` with one batched Cholesky call."""
        damped = weights + damping * damping
        grams = [_gram(rows, weights)] + ([_gram(rows, damped)] if damping > 0 else [])
        chol = torch.linalg.cholesky_ex(torch.stack(grams, 1))[0]  # (B, 1 or 2, U, U)
        return cls(rows, damped, chol[:, 0], chol[:, -1])

    def particular(self, rhs: torch.Tensor) -> torch.Tensor:
        """Control part ``(B, U)`` of ``J_u⁺ rhs`` (damped) for ``rhs`` ``(B, M)``."""
        proj = self.rows.mT @ (rhs / self.damped_weights).unsqueeze(-1)
        return torch.cholesky_solve(proj, self.chol_damped).squeeze(-1)

    def tangent(self, action: torch.Tensor) -> torch.Tensor:
        """Control part ``(B, U)`` of ``B_u a`` for actions ``a`` ``(B, U)``: ``L⁻ᵀ a``."""
        return torch.linalg.solve_triangular(self.chol.mT, action.unsqueeze(-1), upper=True).squeeze(-1)

    def basis_controls(self) -> torch.Tensor:
        """Control block ``L⁻ᵀ`` ``(B, U, U)`` of the tangent basis."""
        eye = torch.eye(self.chol.shape[-1], dtype=self.chol.dtype, device=self.chol.device)
        return torch.linalg.solve_triangular(self.chol.mT, eye.expand_as(self.chol), upper=True)


def bounded_particular(rows: torch.Tensor, damped_weights: torch.Tensor, rhs: torch.Tensor,
                       limits: torch.Tensor, rate_bounds: torch.Tensor | None = None,
                       rate_weights: torch.Tensor | None = None) -> torch.Tensor:
    """A control within ``|u_i| ≤ limits_i`` for the few batch rows whose unbounded safety terms
    (:meth:`TangentSystem.particular`) exceed the limits. Returns ``(B, U)``.

    ``rows`` ``(B, M, U)`` and ``damped_weights`` ``(B, M)`` are a :class:`TangentSystem`'s,
    ``rhs`` ``(B, M)``, ``limits`` ``(U,)`` in control units. Without ``rate_bounds`` it minimises
    over the box the objective the damped pseudo-inverse minimises,
    ``|u|² + Σ_m (Hf_m u - r_m)² / (D_m + δ²)``, so rows close to their boundary (small ``D``)
    come first.

    ``rate_bounds`` ``b`` ``(B, N)`` and ``rate_weights`` ``w`` ``(B, N)`` (``N ≤ M``: the first
    ``N`` rows, the inequality rows) turn those rows' terms into one-sided ones,
    ``(w_m max(0, Hf_m u - b_m))²``: a barrier condition ``Hf_m u ≤ b_m`` kept as far as the box
    allows, with the excess shared by least squares where not every row can be served (the
    remaining rows, equality ones, keep their terms). ATACOM passes ``b = -ψ - λ k`` (the
    condition ``k̇ ≤ -λ k``) and, for every row, the batch row's largest weight
    ``max_m (D_m + δ²)^-1/2``. The pseudo-inverse's objective instead weighs a row that is safe
    but close to its boundary by ``1 / D``, far less than a violated row's ``1 / δ²``, so its
    bounded control carries such rows across their boundary while it serves the violated rows,
    and it also spends the box on holding safe rows at ``k̇ = 0``. From the 931 over-limit
    states of a reaching policy on HRI it took 70 safe rows across their boundary in one step,
    this 18 (``benchmarks/over_limit_control.py --collect-with pseudo-inverse``).
    Solved by active sets: the rows whose hinge is active at the last iterate join the
    least-squares problem, until an active set repeats; the best iterate by the whole objective
    is returned.

    Solved on the CPU by bounded-variable least squares (SciPy), one batch row at a time."""
    from scipy.optimize import lsq_linear

    batch, _, controls = rows.shape
    n = 0 if rate_bounds is None else rate_bounds.shape[1]
    scale = damped_weights[:, n:].rsqrt()
    eye = torch.eye(controls, dtype=rows.dtype, device=rows.device).expand(batch, -1, -1)
    lhs = torch.cat([eye, rows[:, n:] * scale.unsqueeze(-1)], dim=1).detach().double().cpu().numpy()
    target = torch.cat([rhs.new_zeros(batch, controls), rhs[:, n:] * scale], dim=1).detach().double().cpu().numpy()
    bound = limits.detach().double().cpu().numpy()

    def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return lsq_linear(a, b, bounds=(-bound, bound), method="bvls").x

    if rate_bounds is None:
        return torch.as_tensor(np.stack([solve(a, b) for a, b in zip(lhs, target)])).to(rhs)
    hinge_rows = rows[:, :n].detach().double().cpu().numpy()
    hinge_bounds = rate_bounds.detach().double().cpu().numpy()
    hinge_weights = rate_weights.detach().double().cpu().numpy()
    solved = [_hinge_solve(solve, a, b, h, c, w)
              for a, b, h, c, w in zip(lhs, target, hinge_rows, hinge_bounds, hinge_weights)]
    return torch.as_tensor(np.stack(solved)).to(rhs)


def _hinge_solve(solve, lhs: np.ndarray, target: np.ndarray, hinge_rows: np.ndarray, bounds: np.ndarray,
                 weights: np.ndarray, max_iter: int = 20) -> np.ndarray:
    """Minimise ``|lhs u - target|² + Σ (weights max(0, hinge_rows u - bounds))²`` over the box of
    ``solve`` by active sets: each iteration solves with the hinge rows active at the last
    iterate as equalities, until an active set repeats; returns the best iterate."""
    def objective(u: np.ndarray) -> float:
        excess = np.maximum(hinge_rows @ u - bounds, 0.0)
        return float(np.sum((lhs @ u - target) ** 2) + np.sum((weights * excess) ** 2))

    u = solve(lhs, target)
    best, best_value, seen = u, objective(u), set()
    for _ in range(max_iter):
        active = hinge_rows @ u > bounds
        key = active.tobytes()
        if not active.any() or key in seen:
            break
        seen.add(key)
        w = weights[active, None]
        u = solve(np.vstack([lhs, w * hinge_rows[active]]), np.concatenate([target, w[:, 0] * bounds[active]]))
        value = objective(u)
        if value < best_value:
            best, best_value = u, value
    return best


def _gram(rows: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``I + rowsᵀ diag(1 / weights) rows`` ``(B, U, U)`` (SPD, ``⪰ I``)."""
    gram = (rows * weights.reciprocal().unsqueeze(-1)).mT @ rows
    gram.diagonal(dim1=-2, dim2=-1).add_(1.0)
    return gram
