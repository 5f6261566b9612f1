"""ATACOM: acting on the tangent space of the constraint manifold, batched over environments.

For inequality constraints ``k(s) < 0`` with slack ``μ`` (``k + μ = 0``, ``μ̇ = A(μ) u_μ``),
optional equality constraints ``l(s) = 0``, and dynamics ``ṡ = f(s) + G(s) u``:

    J_u = [[J_k G, A(μ)], [J_l G, 0]],   ψ = [J_k f + J_kz ż; J_l f + J_lz ż],
    [u; u_μ] = -J_u⁺ ψ - λ J_u⁺ c + B_u a,   c = [k + μ; l],

with ``J_u⁺`` the damped pseudo-inverse and ``B_u`` the smooth orthonormal null-space basis of
:mod:`redsdf.constraints.tangent`. The action ``a`` ``(B, U)`` lives in the tangent space and
has the dimension of the control.

Second order (``dynamics.order == 2``, ``s = [q, q̇]``, ``q̈ = f + G u``; seed 001's table):
the constraint becomes ``ζ(k(q)) + J_k q̇ + μ = 0`` with ``ζ(k) = γ k``, so
``ψ = J_k f + γ (J_k q̇ + J_kz ż) + (d/dt J_k) q̇`` and ``J_u`` keeps the form above. It
enforces ``k̇ ≤ -γ k``, which keeps ``k < 0``. With a moving external state, the
acceleration ``z̈`` and the rate of change of ``J_kz`` are not known and are left out of ``ψ``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import torch
from torch import nn

from redsdf._checks import inputs_checked
from redsdf.constraints.base import Constraint, ConstraintSet, check_state
from redsdf.constraints.dynamics import ControlAffine
from redsdf.constraints.slack import Slack, SlackRows
from redsdf.constraints.tangent import TangentSystem, bounded_particular
from redsdf.errors import RedsdfError

#: the controls ATACOM can return where the safety terms alone exceed the control limits
OVER_LIMIT_CONTROLS = ("barrier", "pseudo-inverse")


@dataclass
class ATACOMInfo:
    """Diagnostics of one batched ATACOM step (all in the input dtype).

    ``k`` ``(B, N)``: inequality constraint values (for second order the augmented
    ``γ k + J_k q̇``); ``violation`` ``(B, N + L)``: ``c = [k + μ; l]``, zero on the manifold;
    ``u_safe`` ``(B, U)``: drift compensation plus contraction; ``u_tangent`` ``(B, U)``: the
    tangent part after scaling; ``scale`` ``(B,)``: the factor applied to the tangent part
    (1 without limits); ``bounds_violated`` ``(B,)``: the safety terms alone exceed the
    control limits, so the limits cannot be met without giving up some safety. ``u`` then has
    no tangent part and is (``over_limit="barrier"``), within the limits, the smallest control
    that keeps the barrier condition ``k̇ ≤ -λ k`` on every inequality row as far as the limits
    allow, the excess shared by least squares, each row weighted as the most critical one
    (equality rows keep the pseudo-inverse's terms;
    :func:`~redsdf.constraints.tangent.bounded_particular`); ``u_safe`` keeps the unbounded
    safety terms.
    """

    k: torch.Tensor
    violation: torch.Tensor
    u_safe: torch.Tensor
    u_tangent: torch.Tensor
    scale: torch.Tensor
    bounds_violated: torch.Tensor


def _as_set(constraints: Constraint | Mapping[str, Constraint] | Sequence[Constraint] | None) -> Constraint | None:
    if constraints is None or isinstance(constraints, Constraint):
        return constraints
    return ConstraintSet(constraints)


def _slack(slack: Slack | str | Mapping[str, Slack], constraints: Constraint) -> Slack | SlackRows:
    """One slack for every row, or ``{member name: Slack}`` for each member of a :class:`ConstraintSet`."""
    if isinstance(slack, str):
        return Slack(slack)
    if isinstance(slack, Slack):
        return slack
    if not isinstance(slack, Mapping):
        raise RedsdfError("slack must be a Slack, a slack kind or {constraint name: Slack}, "
                          f"got {type(slack).__name__}")
    if not isinstance(constraints, ConstraintSet):
        raise RedsdfError("a slack per constraint needs named constraints: pass a ConstraintSet or {name: Constraint}")
    missing, unknown = set(constraints.names) - set(slack), set(slack) - set(constraints.names)
    if missing or unknown:
        raise RedsdfError(f"slack names {sorted(slack)} must be the constraints' {list(constraints.names)}"
                          + (f": add {sorted(missing)}" if missing else f": drop {sorted(unknown)}"))
    return SlackRows([slack[n] for n in constraints.names], [c.dim for c in constraints.members])


class ATACOM(nn.Module):
    """Safe controller ``forward(s, a, z=None, z_dot=None) -> u`` ``(B, U)``.

    Args:
        constraints: inequality constraints (a :class:`Constraint`, a :class:`ConstraintSet`, or
            ``{name: Constraint}``), functions of the state (first order) or of ``q`` (second order).
        dynamics: the control-affine system.
        equality: optional equality constraints ``l(s) = 0``.
        contraction: ``λ`` (1/s), the rate that pulls ``c`` back to zero.
        slack: a :class:`Slack` or its kind (``"exp"``, ``"linear"``, ``"softcorner"``) for every
            row, or ``{name: Slack}`` naming every member of the constraint set (each member's
            rows get their own slack dynamics).
        damping: ``δ`` of the damped pseudo-inverse (units of ``J_u``).
        equality_eps: virtual slack gain of equality rows; equality constraints hold up to
            ``J_l G B_u = O(eps)`` per unit action (the contraction removes the rest).
        control_limits: ``(U,)`` or a float; ``|u_i| ≤ limit_i`` is met by scaling only the
            tangent part; where the safety terms alone exceed the limits, by the ``over_limit``
            control instead (see :class:`ATACOMInfo`).
        zeta_gain: ``γ`` (1/s) of ``ζ(k) = γ k`` for second-order systems.
        over_limit: the control where the safety terms alone exceed ``control_limits``:
            ``"barrier"`` (default) keeps ``k̇ ≤ -λ k`` on every inequality row as far as the
            limits allow; ``"pseudo-inverse"`` minimises the damped pseudo-inverse's own
            objective over the limits (kept to compare; see
            :func:`~redsdf.constraints.tangent.bounded_particular`).
        solve_dtype: dtype of the linear algebra (the output keeps the input dtype); float64
            by default because ``A(μ)`` spans many decades near the boundary. ``None``: input dtype.
        compile: run the step through ``torch.compile`` (inductor, static shapes). The first call
            for each batch size, dtype and device compiles (5-40 s on 2 CPU cores); later calls
            run the whole step, constraints and their autograd Jacobians included, as one graph
            of fused kernels: at batch 1 on a CPU about 4x faster on analytic constraints
            (``benchmarks/atacom.py``) and 2.3-2.7x on the tasks' learned fields
            (``benchmarks/atacom_overhead.py``). Needs a C++ compiler on CPU. Constraints must
            then be written in traceable torch (the built-in ones are). The constraints'
            parameters and buffers (e.g. a field's weights) are folded into the compiled step as
            constants (inductor's freezing); changing one afterwards is refused with an error:
            build a new ATACOM for new values.
    """

    def __init__(self, constraints: Constraint | Mapping[str, Constraint] | Sequence[Constraint],
                 dynamics: ControlAffine, *, equality: Constraint | Sequence[Constraint] | None = None,
                 contraction: float = 1.0, slack: Slack | str | Mapping[str, Slack] = "exp", damping: float = 1e-3,
                 equality_eps: float = 1e-6,
                 control_limits: float | Sequence[float] | torch.Tensor | None = None,
                 zeta_gain: float = 1.0, over_limit: str = "barrier", solve_dtype: torch.dtype | None = torch.float64,
                 compile: bool = False):
        super().__init__()
        if not isinstance(dynamics, ControlAffine):
            raise RedsdfError("dynamics must be a ControlAffine: build it with ControlAffine(f, G, ...) or a helper")
        self.constraints = _as_set(constraints)
        self.equality = _as_set(equality)
        if self.constraints is None:
            raise RedsdfError("ATACOM needs inequality constraints; for equalities only, use a loose inequality too")
        self.dynamics = dynamics
        q_dim = dynamics.config_dim
        for name, c in (("constraints", self.constraints), ("equality constraints", self.equality)):
            if c is not None and c.state_dim != q_dim:
                what = "configuration q" if dynamics.order == 2 else "state"
                raise RedsdfError(
                    f"{name} take a state of dimension {c.state_dim} but the dynamics' {what} has {q_dim}: "
                    "build constraints and dynamics for the same state"
                )
        ext = {c.external_dim for c in (self.constraints, self.equality) if c is not None} - {0}
        if len(ext) > 1:
            raise RedsdfError(f"inequality and equality constraints use external states of sizes {sorted(ext)}")
        self.external_dim = ext.pop() if ext else 0
        for name, value in (("contraction", contraction), ("equality_eps", equality_eps), ("zeta_gain", zeta_gain)):
            if not value > 0:
                raise RedsdfError(f"{name} must be positive, got {value}")
        if not damping >= 0:
            raise RedsdfError(f"damping must be >= 0, got {damping}")
        if over_limit not in OVER_LIMIT_CONTROLS:
            raise RedsdfError(f"over_limit must be one of {', '.join(OVER_LIMIT_CONTROLS)}, got {over_limit!r}")
        self.over_limit = over_limit
        self.slack = _slack(slack, self.constraints)
        self.contraction = float(contraction)
        self.damping = float(damping)
        self.equality_eps = float(equality_eps)
        self.zeta_gain = float(zeta_gain)
        self.solve_dtype = solve_dtype
        self._core = _compiled(self._core_eager) if compile else self._core_eager
        self._compiled = bool(compile)
        self._folded: list[tuple[torch.Tensor, int]] | None = None
        if control_limits is None:
            self.control_limits = None
        else:
            lim = torch.as_tensor(control_limits, dtype=torch.get_default_dtype()).reshape(-1)
            lim = lim.expand(dynamics.control_dim) if lim.numel() == 1 else lim
            if lim.numel() != dynamics.control_dim or not (lim > 0).all():
                raise RedsdfError(f"control_limits must be positive, one per control ({dynamics.control_dim})")
            self.register_buffer("control_limits", lim.clone())

    @property
    def action_dim(self) -> int:
        """Dimension of the action ``a`` (the control dimension ``U``)."""
        return self.dynamics.control_dim

    # -- checks ---------------------------------------------------------------------------
    def _check(self, s, a, z, z_dot):
        check_state(s, self.dynamics.state_dim)
        batch = s.shape[0]
        if a is not None:
            check_state(a, self.action_dim, "action a")
            if a.shape[0] != batch or a.dtype != s.dtype or a.device != s.device:
                raise RedsdfError(
                    f"action a {tuple(a.shape)} {a.dtype} must match the state's batch, dtype and device "
                    f"({batch}, {s.dtype}, {s.device})"
                )
        if self.external_dim == 0:
            if z is not None or z_dot is not None:
                raise RedsdfError("these constraints use no external state: call without z and z_dot")
            return
        if z is None:
            raise RedsdfError(
                f"the constraints depend on an external state: pass z of shape ({batch}, {self.external_dim})"
            )
        for name, t in (("external state z", z), ("z_dot", z_dot)):
            if t is not None:
                check_state(t, self.external_dim, name)
                if t.shape[0] != batch:
                    raise RedsdfError(f"{name} has batch size {t.shape[0]} but s has {batch}")

    # -- the pieces of J_u, psi and c ------------------------------------------------------
    def _rows(self, constraint: Constraint, s, z, z_dot):
        """Raw constraint value ``(B, n)``, control Jacobian ``(B, n, U)`` and drift ``ψ`` ``(B, n)``
        (``None`` when there is no drift term)."""
        dyn = self.dynamics
        q = s[:, : dyn.config_dim] if dyn.order == 2 else s
        ev = constraint.evaluate(q, z, with_z=z_dot is not None)
        g, f = dyn.input_matrix(s), dyn.drift(s)
        h = ev.jac if g is None else ev.jac @ g
        psi = None if f is None else (ev.jac @ f.unsqueeze(-1)).squeeze(-1)
        rate_z = None if ev.jac_z is None else (ev.jac_z @ z_dot.unsqueeze(-1)).squeeze(-1)
        if dyn.order == 1:
            value = ev.k
            extra = rate_z
        else:
            q_dot = s[:, dyn.config_dim:]
            k_dot = (ev.jac @ q_dot.unsqueeze(-1)).squeeze(-1)
            if rate_z is not None:
                k_dot = k_dot + rate_z
            value = self.zeta_gain * ev.k + k_dot
            extra = self.zeta_gain * k_dot + constraint.curvature(q, q_dot, z, z_dot)
        if extra is not None:
            psi = extra if psi is None else psi + extra
        return value, h, psi

    def _system(self, s, z, z_dot):
        dtype = self.solve_dtype or s.dtype
        k, h, psi = (None if t is None else t.to(dtype) for t in self._rows(self.constraints, s, z, z_dot))
        mu = self.slack.mu(k)
        gain = self.slack.gain(mu)
        violation = k + mu
        rows, weights = h, gain * gain
        if self.equality is not None:
            l_val, e, psi_l = (None if t is None else t.to(dtype) for t in self._rows(self.equality, s, z, z_dot))
            rows = torch.cat([h, e], dim=1)
            weights = torch.cat([weights, weights.new_full(l_val.shape, self.equality_eps ** 2)], dim=1)
            violation = torch.cat([violation, l_val], dim=1)
            if psi is not None or psi_l is not None:
                psi = torch.cat([torch.zeros_like(k) if psi is None else psi,
                                 torch.zeros_like(l_val) if psi_l is None else psi_l], dim=1)
        system = TangentSystem.build(rows, weights, self.damping)
        rhs = -self.contraction * violation
        if psi is not None:
            rhs = rhs - psi
        return system, rhs, k, gain, violation

    # -- public API -------------------------------------------------------------------------
    def _solve(self, s, a, z, z_dot, with_info: bool) -> tuple[torch.Tensor, ATACOMInfo | None]:
        """Check the inputs, run the (possibly compiled) core with the inner value checks off,
        bound the batch rows whose safety terms exceed the limits (from the core's own system, not
        a second evaluation of the constraints), then check the control."""
        self._check(s, a, z, z_dot)
        if self._compiled:
            self._check_folded()
        with inputs_checked():
            u, fields, (rows, damped_weights, rhs) = self._core(s, a, z, z_dot)
        over = fields[-1]
        if self.control_limits is not None and bool(over.any()):
            u = u.clone()
            barrier = (None, None)
            if self.over_limit == "barrier":
                k, violation = (t[over].to(rhs) for t in fields[:2])
                barrier = _barrier(k, violation, rhs[over], damped_weights[over], self.contraction)
            u[over] = bounded_particular(rows[over], damped_weights[over], rhs[over], self.control_limits,
                                         *barrier).to(u)
        if not torch.isfinite(u).all():
            raise RedsdfError("ATACOM computed a non-finite control from a finite state: a constraint, its points_fn "
                              "or the dynamics returned NaN or inf; evaluate them at this state to find which")
        return u, (ATACOMInfo(*fields) if with_info else None)

    def _check_folded(self) -> None:
        """Refuse to run a compiled step whose folded-in parameters or buffers were changed since the
        first call (in-place changes bump a tensor's version counter, as optimisers and
        ``load_state_dict`` do)."""
        if self._folded is None:
            self._folded = [(t, t._version) for t in (*self.parameters(), *self.buffers())]
        elif any(t._version != version for t, version in self._folded):
            raise RedsdfError("a constraint's parameters or buffers changed after the compiled ATACOM folded them in "
                              "as constants: build a new ATACOM(..., compile=True) for the new values")

    def _core_eager(self, s, a, z, z_dot) -> tuple[torch.Tensor, tuple[torch.Tensor, ...], tuple[torch.Tensor, ...]]:
        """The control ``u``, the :class:`ATACOMInfo` fields, and the system's rows, damped weights
        and right-hand side (for :func:`bounded_particular` where the safety terms exceed the
        limits), as tensors (no Python-side data checks, so ``torch.compile`` traces it as one graph)."""
        system, rhs, k, _, violation = self._system(s, z, z_dot)
        u_safe = system.particular(rhs)
        tangent = system.tangent(a.to(u_safe.dtype))
        if self.control_limits is None:
            scale = torch.ones_like(u_safe[:, 0])
            flag = torch.zeros_like(scale, dtype=torch.bool)
        else:
            scale, flag = _tangent_scale(u_safe, tangent, self.control_limits.to(u_safe))
            tangent = tangent * scale.unsqueeze(-1)
        u = (u_safe + tangent).to(s.dtype)
        fields = tuple(t.to(s.dtype) for t in (k, violation, u_safe, tangent, scale)) + (flag,)
        return u, fields, (system.rows, system.damped_weights, rhs)

    def control(self, s: torch.Tensor, a: torch.Tensor, z: torch.Tensor | None = None,
                z_dot: torch.Tensor | None = None) -> tuple[torch.Tensor, ATACOMInfo]:
        """Safe control ``u`` ``(B, U)`` and :class:`ATACOMInfo` for states ``s`` ``(B, S)`` and
        actions ``a`` ``(B, U)`` (external state ``z`` ``(B, Z)`` and its velocity ``z_dot``)."""
        return self._solve(s, a, z, z_dot, with_info=True)

    def forward(self, s: torch.Tensor, a: torch.Tensor, z: torch.Tensor | None = None,
                z_dot: torch.Tensor | None = None) -> torch.Tensor:
        """Safe control ``u`` ``(B, U)``; :meth:`control` also returns the diagnostics."""
        return self._solve(s, a, z, z_dot, with_info=False)[0]

    def jacobian_u(self, s: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """The augmented Jacobian ``J_u`` ``(B, N + L, U + N)`` (columns: controls, then slacks)."""
        self._check(s, None, z, None)
        system, _, k, gain, _ = self._system(s, z, None)
        n = k.shape[1]
        slack_cols = torch.diag_embed(gain)
        if system.rows.shape[1] > n:
            slack_cols = torch.cat([slack_cols, gain.new_zeros(gain.shape[0], system.rows.shape[1] - n, n)], dim=1)
        return torch.cat([system.rows, slack_cols], dim=-1).to(s.dtype)

    def tangent_basis(self, s: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """Orthonormal, smooth null-space basis ``B_u`` ``(B, U + N, U)`` of :meth:`jacobian_u`."""
        self._check(s, None, z, None)
        system, _, k, gain, _ = self._system(s, z, None)
        controls = system.basis_controls()
        n = k.shape[1]
        slacks = -(system.rows[:, :n] @ controls) / gain.unsqueeze(-1)
        return torch.cat([controls, slacks], dim=1).to(s.dtype)


def _compiled(fn):
    """``fn`` through ``torch.compile`` (static shapes), tracing ``torch.autograd.grad`` into the
    graph: the constraints differentiate fields with it, and by default dynamo breaks the graph there.

    Inductor options: ``freezing`` folds parameters and buffers in as constants, and
    ``cpp_wrapper`` calls the kernels from C++ instead of Python; on the HRI task's step (batch 1,
    1 thread) they took the compiled step from 3.7 to 2.7 ms.
    """
    compiled = torch.compile(fn, dynamic=False, options={"freezing": True, "cpp_wrapper": True})
    if not hasattr(torch._dynamo.config, "trace_autograd_ops"):  # older torch: graph breaks there instead (untested)
        return compiled

    def run(*args):
        with torch._dynamo.config.patch(trace_autograd_ops=True):
            return compiled(*args)

    return run


def _barrier(k: torch.Tensor, violation: torch.Tensor, rhs: torch.Tensor, damped_weights: torch.Tensor,
             contraction: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The inequality rows' barrier bounds ``b = -ψ - λ k`` (``k̇ ≤ -λ k``) ``(B, N)`` from ``k``
    ``(B, N)``, ``c = k + μ`` ``(B, N + L)`` and the right-hand side ``-λ c - ψ`` ``(B, N + L)``,
    and their weights: every row the largest row weight ``(D + δ²)^-1/2`` of its batch row."""
    n = k.shape[1]
    bounds = rhs[:, :n] + contraction * (violation[:, :n] - k)
    return bounds, damped_weights.amin(dim=1, keepdim=True).rsqrt().expand_as(bounds)


def _tangent_scale(u_safe: torch.Tensor, tangent: torch.Tensor, limits: torch.Tensor):
    """Largest ``β ∈ [0, 1]`` per row with ``|u_safe + β t| ≤ limits``, and the rows where even
    ``β = 0`` violates the limits. Shapes ``(B, U)`` in, ``(B,)`` out."""
    inf = torch.full_like(tangent, float("inf"))
    room_up = (limits - u_safe) / tangent
    room_down = (-limits - u_safe) / tangent
    bound = torch.where(tangent > 0, room_up, torch.where(tangent < 0, room_down, inf))
    scale = bound.amin(dim=-1).clamp(0.0, 1.0)
    violated = (u_safe.abs() > limits).any(dim=-1)
    return torch.where(violated, torch.zeros_like(scale), scale), violated
