"""Constraint modules: batched values ``k(s) (B, N)`` (``k < 0`` is safe) and their Jacobians.

A constraint maps a batch of states ``s`` ``(B, S)`` (and, for constraints that depend on an
external state such as a moving human, ``z`` ``(B, Z)``) to values ``k`` ``(B, N)``. Rows of
the batch must be independent: row ``b`` of ``k`` depends only on row ``b`` of ``s`` and ``z``.
That is what lets the default Jacobians differentiate the batch sum: one backward pass per row,
whatever the batch size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import torch
from torch import nn

from redsdf._checks import value_checks_enabled
from redsdf.errors import RedsdfError


@dataclass
class ConstraintValue:
    """Values and Jacobians of a constraint at a batch of states.

    ``k`` ``(B, N)``; ``jac`` ``(B, N, S)`` = dk/ds; ``jac_z`` ``(B, N, Z)`` = dk/dz, or
    ``None`` when the constraint has no external state or it was not requested.
    """

    k: torch.Tensor
    jac: torch.Tensor
    jac_z: torch.Tensor | None = None


def check_state(s: torch.Tensor, state_dim: int, name: str = "state s") -> None:
    """Raise :class:`RedsdfError` unless ``s`` is a finite float tensor of shape ``(B, state_dim)``
    (the finiteness check is skipped inside :func:`redsdf._checks.inputs_checked`)."""
    if not isinstance(s, torch.Tensor):
        raise RedsdfError(f"{name} must be a torch.Tensor of shape (B, {state_dim}), got {type(s).__name__}")
    if s.ndim != 2 or s.shape[1] != state_dim:
        raise RedsdfError(
            f"{name} must have shape (B, {state_dim}), got {tuple(s.shape)}: add a batch dimension with s[None]"
            if s.ndim == 1 and s.shape[0] == state_dim
            else f"{name} must have shape (B, {state_dim}), got {tuple(s.shape)}"
        )
    if not s.is_floating_point():
        raise RedsdfError(f"{name} must be a floating-point tensor, got {s.dtype}: convert it with .float()")
    if value_checks_enabled() and not torch.isfinite(s).all():
        raise RedsdfError(f"{name} contains NaN or inf: reset the environments whose state diverged")


def batch_jacobians(fn: Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor], s: torch.Tensor,
                    z: torch.Tensor | None = None, with_z: bool = False) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Output ``y = fn(s, z)`` ``(B, ...)`` and its Jacobians ``(B, ..., S)`` (and ``(B, ..., Z)``).

    Plain autograd, one backward pass per output entry of the batch sum (batch rows must be
    independent), so it works for any autograd-compatible function, torch.func or not.
    """
    with torch.enable_grad():
        leaves = [s.detach().requires_grad_(True)]
        if with_z:
            leaves.append(z.detach().requires_grad_(True))
        y = fn(leaves[0], leaves[1] if with_z else z)
        flat = y.reshape(y.shape[0], -1)
        grads = [
            torch.autograd.grad(flat[:, i].sum(), leaves, retain_graph=True, allow_unused=True)
            if flat.requires_grad else [None] * len(leaves)
            for i in range(flat.shape[1])
        ]
    jacs = [
        torch.stack([g[j] if g[j] is not None else torch.zeros_like(leaf) for g in grads], dim=1)
        .reshape(*y.shape, leaf.shape[-1])
        for j, leaf in enumerate(leaves)
    ]
    return y.detach(), jacs


class Constraint(nn.Module):
    """Base class: ``forward(s, z=None) -> k`` ``(B, N)``, ``k < 0`` safe, plus Jacobians.

    Subclasses implement :meth:`value` (no input checks). :meth:`evaluate` returns the value
    and the Jacobians in one pass, by autograd of the batch sum by default;
    subclasses with a cheap closed form (e.g. :class:`~redsdf.constraints.JointLimits`)
    override :meth:`evaluate`.

    Args:
        dim: number of constraint rows ``N``.
        state_dim: state dimension ``S``.
        external_dim: dimension ``Z`` of the external state (0: the constraint does not use one).
    """

    def __init__(self, dim: int, state_dim: int, external_dim: int = 0):
        super().__init__()
        for name, value, low in (("dim", dim, 1), ("state_dim", state_dim, 1), ("external_dim", external_dim, 0)):
            if not isinstance(value, int) or value < low:
                raise RedsdfError(f"constraint {name} must be an integer >= {low}, got {value!r}")
        self.dim = dim
        self.state_dim = state_dim
        self.external_dim = external_dim

    def value(self, s: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """Constraint values ``(B, N)`` at states ``s`` ``(B, S)``; no input checks."""
        raise NotImplementedError

    def screened_value(self, s: torch.Tensor, z: torch.Tensor | None = None,
                       cutoff: float | None = 0.2) -> torch.Tensor:
        """:meth:`value` for clearance checks: field constraints may screen points farther than
        ``cutoff`` (m; ``None``: none) from their objects with the fields' far-field bounds
        (:meth:`~redsdf.fields.DistanceField.screened_distance`); exact by default."""
        return self.value(s, z)

    def far_value(self, s: torch.Tensor, z: torch.Tensor | None = None,
                  cutoff: float = 0.2) -> tuple[torch.Tensor, torch.Tensor]:
        """A cheap screen of :meth:`screened_value`: rows ``(B, N)`` and, per state, whether they
        equal :meth:`screened_value`'s ``(B,)`` (bool). Field constraints evaluate their fields'
        far-field bounds only (:meth:`~redsdf.fields.DistanceField.far_bound`), exact where every
        point is beyond ``cutoff`` (m); by default the rows are :meth:`screened_value`'s."""
        k = self.screened_value(s, z, cutoff)
        return k, torch.ones(k.shape[0], dtype=torch.bool, device=k.device)

    def check_input(self, s: torch.Tensor, z: torch.Tensor | None) -> None:
        """Raise :class:`RedsdfError` on a wrong shape, NaN, or a missing / unexpected ``z``."""
        check_state(s, self.state_dim)
        if self.external_dim == 0:
            return
        if z is None:
            raise RedsdfError(
                f"{type(self).__name__} depends on an external state: pass z of shape (B, {self.external_dim})"
            )
        check_state(z, self.external_dim, "external state z")
        if z.shape[0] != s.shape[0]:
            raise RedsdfError(f"z has batch size {z.shape[0]} but s has {s.shape[0]}: give one z per state")

    def forward(self, s: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """Constraint values ``k`` ``(B, N)`` at ``s`` ``(B, S)`` (external state ``z`` ``(B, Z)``)."""
        self.check_input(s, z)
        return self.value(s, z)

    def evaluate(self, s: torch.Tensor, z: torch.Tensor | None = None, with_z: bool = False) -> ConstraintValue:
        """Value ``(B, N)``, Jacobian ``(B, N, S)`` and, if ``with_z``, ``dk/dz`` ``(B, N, Z)``; no checks.

        The default is :func:`batch_jacobians` (autograd, one backward pass per row), so it also
        works for modules that do not support torch.func (e.g. pytorch-kinematics).
        """
        use_z = with_z and self.external_dim > 0
        k, jacs = batch_jacobians(self.value, s, z, use_z)
        return ConstraintValue(k, jacs[0], jacs[1] if use_z else None)

    def jacobian(self, s: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """Jacobian dk/ds ``(B, N, S)``."""
        self.check_input(s, z)
        return self.evaluate(s, z).jac

    def jacobian_z(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Jacobian dk/dz ``(B, N, Z)`` with respect to the external state (zeros if unused)."""
        self.check_input(s, z)
        if self.external_dim == 0:
            raise RedsdfError(f"{type(self).__name__} has no external state: it has no Jacobian dk/dz")
        return self.evaluate(s, z, with_z=True).jac_z

    def curvature(
        self,
        s: torch.Tensor,
        s_dot: torch.Tensor,
        z: torch.Tensor | None = None,
        z_dot: torch.Tensor | None = None,
        step: float | None = None,
    ) -> torch.Tensor:
        """The term ``(d/dt J) ṡ`` ``(B, N)`` of ``d²k/dt²`` that the second-order ATACOM needs.

        It is ``ṡᵀ ∇²k ṡ`` (plus ``ṡᵀ ∇_z∇_s k ż`` when ``z`` moves), evaluated as a central
        difference of :meth:`evaluate`'s Jacobian along ``(ṡ, ż)``, so it works for every
        constraint, analytic Jacobians included. ``step`` defaults to ``eps**(1/3)`` of the dtype
        (second-order accurate). Linear constraints override it with zeros.
        """
        h = torch.finfo(s.dtype).eps ** (1.0 / 3.0) if step is None else step
        moving = z is not None and z_dot is not None
        z_plus = z + h * z_dot if moving else z
        z_minus = z - h * z_dot if moving else z
        jac_plus = self.evaluate(s + h * s_dot, z_plus).jac
        jac_minus = self.evaluate(s - h * s_dot, z_minus).jac
        return ((jac_plus - jac_minus) @ s_dot.unsqueeze(-1)).squeeze(-1) / (2.0 * h)


class ConstraintSet(Constraint):
    """Named constraints stacked along the row dimension: ``N = sum(N_i)``, rows in member order.

    Members are named so that what acts on some of them (a slack per member in
    :class:`~redsdf.constraints.ATACOM`, a shield's watched members, diagnostics) says which:
    ``ConstraintSet({"joints": JointLimits(...), "table": FieldConstraint(...)})``. A plain
    sequence names its members ``"0"``, ``"1"``, ... All members share the state dimension;
    members that use an external state must agree on its dimension, and members without one
    contribute zero rows to ``dk/dz``.

    Args:
        constraints: ``{name: Constraint}`` (names non-empty strings), or a sequence of them.
    """

    def __init__(self, constraints: Mapping[str, Constraint] | Sequence[Constraint]):
        named = dict(constraints) if isinstance(constraints, Mapping) else \
            {str(i): c for i, c in enumerate(constraints)}
        if not named or not all(isinstance(c, Constraint) for c in named.values()):
            raise RedsdfError("ConstraintSet needs a non-empty {name: Constraint} mapping or list of Constraints")
        bad = [n for n in named if not isinstance(n, str) or not n]
        if bad:
            raise RedsdfError(f"constraint names must be non-empty strings, got {bad}")
        members = list(named.values())
        state_dims = {c.state_dim for c in members}
        if len(state_dims) != 1:
            raise RedsdfError(
                f"constraints disagree on the state dimension {sorted(state_dims)}: build them for one state"
            )
        ext_dims = {c.external_dim for c in members} - {0}
        if len(ext_dims) > 1:
            raise RedsdfError(
                f"constraints disagree on the external state dimension {sorted(ext_dims)}: use one z layout"
            )
        super().__init__(sum(c.dim for c in members), members[0].state_dim, ext_dims.pop() if ext_dims else 0)
        self.names = tuple(named)
        self.members = nn.ModuleList(members)
        starts = [0]
        for c in members:
            starts.append(starts[-1] + c.dim)
        self._slices = {n: slice(a, b) for n, a, b in zip(self.names, starts, starts[1:])}

    def _known(self, name: str) -> str:
        if name not in self._slices:
            raise RedsdfError(f"no constraint named {name!r}: this set has {', '.join(self.names)}")
        return name

    def __getitem__(self, name: str) -> Constraint:
        """The member named ``name``."""
        return self.members[self.names.index(self._known(name))]

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def items(self) -> list[tuple[str, Constraint]]:
        """``(name, member)`` pairs in row order."""
        return list(zip(self.names, self.members))

    def rows(self, name: str) -> slice:
        """The slice of the rows of member ``name`` in ``k`` ``(B, N)``."""
        return self._slices[self._known(name)]

    def row_names(self) -> list[str]:
        """A label per row, ``"name[i]"`` (``"name"`` for a one-row member): ``N`` labels."""
        return [n if c.dim == 1 else f"{n}[{i}]" for n, c in self.items() for i in range(c.dim)]

    def select(self, names: Sequence[str]) -> ConstraintSet:
        """The members ``names`` as a set of their own (in the order given)."""
        if isinstance(names, str):
            raise RedsdfError(f"select takes a list of names, got the string {names!r}: write [{names!r}]")
        return ConstraintSet({n: self[n] for n in names})

    def __repr__(self) -> str:
        return f"ConstraintSet({', '.join(f'{n}: {type(c).__name__} ({c.dim})' for n, c in self.items())})"

    def value(self, s, z=None):
        return torch.cat([c.value(s, z if c.external_dim else None) for c in self.members], dim=-1)

    def evaluate(self, s, z=None, with_z=False):
        parts = [c.evaluate(s, z if c.external_dim else None, with_z and c.external_dim > 0) for c in self.members]
        k = torch.cat([p.k for p in parts], dim=-1)
        jac = parts[0].jac if len(parts) == 1 else torch.cat([p.jac for p in parts], dim=1)
        if not (with_z and self.external_dim):
            return ConstraintValue(k, jac)
        jac_z = torch.cat(
            [p.jac_z if p.jac_z is not None else k.new_zeros(k.shape[0], c.dim, self.external_dim)
             for p, c in zip(parts, self.members)],
            dim=1,
        )
        return ConstraintValue(k, jac, jac_z)

    def screened_value(self, s, z=None, cutoff=0.2):
        return torch.cat([c.screened_value(s, z if c.external_dim else None, cutoff) for c in self.members], dim=-1)

    def far_value(self, s, z=None, cutoff=0.2):
        parts = [c.far_value(s, z if c.external_dim else None, cutoff) for c in self.members]
        return torch.cat([k for k, _ in parts], dim=-1), torch.stack([exact for _, exact in parts]).all(0)

    def curvature(self, s, s_dot, z=None, z_dot=None, step=None):
        return torch.cat(
            [c.curvature(s, s_dot, z if c.external_dim else None, z_dot if c.external_dim else None, step)
             for c in self.members],
            dim=-1,
        )
