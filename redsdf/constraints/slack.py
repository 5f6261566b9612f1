"""Slack variables ``μ > 0`` with ``k(s) + μ = 0`` and dynamics ``μ̇ = A(μ) u_μ``.

``A`` is diagonal, continuous, strictly increasing with ``A(0) = 0`` (the seeds' condition):
as a constraint approaches its boundary (``μ → 0``) the slack can no longer absorb motion,
so the tangent space turns away from the constraint gradient. Kinds, with gain ``β`` (1/unit
of k) and speed ``v`` (unit of k per s):

* ``"exp"``: ``A(μ) = v (exp(β μ) - 1)``, grows quickly away from the boundary;
* ``"linear"``: ``A(μ) = v β μ``;
* ``"softcorner"``: ``A(μ) = v (1 - exp(-β μ))``, saturates at ``v`` far from the boundary
  (the softplus slack of the CoRL'21 paper).

The slack is not a physical state: each step takes ``μ = max(-k, tol)``, so ``k + μ`` is the
constraint violation (0 inside the safe set). ``A`` is clipped to ``[tol, 1/tol]`` so the
augmented Jacobian keeps full row rank.

``A`` needs only be diagonal, so each member of a constraint set may have its own slack
(:class:`SlackRows`): a smaller ``β`` makes the controller start moving away from that
constraint's boundary farther from it, at a lower speed (e.g. from a fast-moving human, see
:func:`redsdf.envs.atacom_settings`).
"""

from __future__ import annotations

from typing import Sequence

import torch

from redsdf.errors import RedsdfError

SLACK_KINDS = ("exp", "linear", "softcorner")


class Slack:
    """Slack dynamics of one kind; see the module docstring.

    Args:
        kind: ``"exp"``, ``"linear"`` or ``"softcorner"``.
        beta: gain ``β`` > 0.
        speed: scale ``v`` > 0.
        tol: lower clip of ``μ`` and of ``A``; upper clip of ``A`` is ``1/tol``.
    """

    def __init__(self, kind: str = "exp", beta: float = 1.0, speed: float = 1.0, tol: float = 1e-5):
        if kind not in SLACK_KINDS:
            raise RedsdfError(f"slack kind must be one of {SLACK_KINDS}, got {kind!r}")
        for name, value in (("beta", beta), ("speed", speed), ("tol", tol)):
            if not value > 0:
                raise RedsdfError(f"slack {name} must be positive, got {value}")
        self.kind, self.beta, self.speed, self.tol = kind, float(beta), float(speed), float(tol)

    def mu(self, k: torch.Tensor) -> torch.Tensor:
        """Slack ``μ = max(-k, tol)`` ``(B, N)`` from constraint values ``k`` ``(B, N)``."""
        return (-k).clamp(min=self.tol)

    def gain(self, mu: torch.Tensor) -> torch.Tensor:
        """Diagonal of ``A(μ)`` ``(B, N)``, clipped to ``[tol, 1/tol]``."""
        bmu = self.beta * mu
        if self.kind == "exp":
            a = torch.expm1(bmu)
        elif self.kind == "linear":
            a = bmu
        else:
            a = -torch.expm1(-bmu)
        return (self.speed * a).clamp(self.tol, 1.0 / self.tol)

    def __repr__(self) -> str:
        return f"Slack(kind={self.kind!r}, beta={self.beta}, speed={self.speed}, tol={self.tol})"


class SlackRows:
    """One :class:`Slack` per block of constraint rows, e.g. per member of a constraint set.

    Args:
        slacks: the slacks, in row order.
        dims: the number of rows ``N_i`` of each block (``N = sum(N_i)``).
    """

    def __init__(self, slacks: Sequence[Slack], dims: Sequence[int]):
        if not all(isinstance(s, Slack) for s in slacks):
            raise RedsdfError("a slack per constraint must be a Slack object, one per member of the constraint set")
        if len(slacks) != len(dims):
            raise RedsdfError(f"got {len(slacks)} slacks for {len(dims)} blocks of rows: give one per block")
        self.slacks, self.dims = list(slacks), [int(d) for d in dims]

    def _per_block(self, method: str, t: torch.Tensor) -> torch.Tensor:
        blocks = torch.split(t, self.dims, dim=-1)
        return torch.cat([getattr(s, method)(b) for s, b in zip(self.slacks, blocks)], dim=-1)

    def mu(self, k: torch.Tensor) -> torch.Tensor:
        """Slack ``μ`` ``(B, N)`` from ``k`` ``(B, N)``, each block by its own :meth:`Slack.mu`."""
        return self._per_block("mu", k)

    def gain(self, mu: torch.Tensor) -> torch.Tensor:
        """Diagonal of ``A(μ)`` ``(B, N)``, each block by its own :meth:`Slack.gain`."""
        return self._per_block("gain", mu)

    def __repr__(self) -> str:
        return f"SlackRows({self.slacks!r}, dims={self.dims})"
