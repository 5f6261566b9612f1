"""A backup shield over ATACOM: look ahead at a moving obstacle and step aside before it is too late.

ATACOM keeps ``k < 0`` one step at a time; its drift term sees the obstacle's present velocity,
not where it is going, and where an arm is pinched between a static obstacle and a moving one
no control that meets both may be left once the room is short. The shield adds the simplest
anticipation, a backup (gatekeeper-style) filter on ATACOM's control:

1. The obstacle's external state is predicted ``horizon`` seconds ahead (default
   :class:`ConstantVelocity`: the velocity of its last two observed states, as a tracker gives).
2. ATACOM's control, held constant, is rolled out with the dynamics (every ``stride`` steps
   checked) against that prediction, by the ``trigger`` constraints'
   :meth:`~redsdf.constraints.Constraint.screened_value`. If every row stays below 0 (outside
   its margin) it is sent.
3. Otherwise ``candidates`` random constant controls within the control limits (a third at the
   limits' corners, a third anywhere, a third near ATACOM's control), ATACOM's, half of it,
   the previous backup and zero are rolled out the same way against the ``watch`` constraints.
   ``choice="nearest"`` sends the one nearest to ATACOM's control (in units of the limits)
   among those whose worst row over the horizon stays below 0; ``choice="safest"``, or when
   none does, the one whose worst row is smallest.

Trigger on the moving obstacle's constraints alone: a control held for the whole horizon
towards a static obstacle enters its margin by design (ATACOM slows it down in time), so
triggering on static rows sends backups where none is needed. Constraints are named as in the
task's :class:`~redsdf.constraints.ConstraintSet`; every decision is reported
(:class:`ShieldDecision`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch

from redsdf.constraints import ConstraintSet
from redsdf.errors import RedsdfError
from redsdf.wrappers.task import SafeTask

#: ``(z (Z,), z_prev (Z,), dt (s), times (H,) s) -> predicted z (H, Z)``
Predictor = Callable[[torch.Tensor, torch.Tensor, float, torch.Tensor], torch.Tensor]


class ConstantVelocity:
    """Predict an external state at constant velocity from its last two observations, within bounds.

    Args:
        lower, upper: ``(Z,)`` bounds the prediction is clipped to (e.g. a human's joint
            limits), or ``None``.
    """

    def __init__(self, lower: Sequence[float] | None = None, upper: Sequence[float] | None = None):
        self.lower = None if lower is None else torch.as_tensor(lower, dtype=torch.float64)
        self.upper = None if upper is None else torch.as_tensor(upper, dtype=torch.float64)

    def __call__(self, z: torch.Tensor, z_prev: torch.Tensor, dt: float, times: torch.Tensor) -> torch.Tensor:
        """``z + t (z - z_prev) / dt`` for each ``t`` of ``times`` ``(H,)`` (s): ``(H, Z)``."""
        predicted = z + times[:, None] * ((z - z_prev) / dt)
        if self.lower is not None or self.upper is not None:
            predicted = predicted.clamp(None if self.lower is None else self.lower.to(z),
                                        None if self.upper is None else self.upper.to(z))
        return predicted

    def __repr__(self) -> str:
        return f"ConstantVelocity(bounded={self.lower is not None or self.upper is not None})"


@dataclass
class ShieldDecision:
    """What the shield did at one step.

    Attributes:
        backup: whether it sent a backup instead of ATACOM's control.
        trigger: when it did, the name of the trigger constraint with the largest predicted row
            (the one that called for the backup); ``""`` otherwise.
        predicted: the largest predicted row of ATACOM's control over the horizon among the
            trigger constraints (> 0: inside a margin), in the constraints' units (m).
    """

    backup: bool
    trigger: str
    predicted: float

    def as_info(self) -> dict[str, bool | str | float]:
        """The decision as ``info`` entries: ``shield_backup``, ``shield_trigger``, ``shield_predicted``."""
        return {"shield_backup": self.backup, "shield_trigger": self.trigger, "shield_predicted": self.predicted}


class BackupShield:
    """Replace ATACOM's control by a backup when, held on, it would enter a margin; see the module docstring.

    It reads the task through :class:`~redsdf.wrappers.SafeTask`: its state, ``dt``, dynamics and
    named constraints, its ``state_bounds`` (the rolled-out states are clipped to them, as the
    joint stops clip the simulation) and ``external_bounds`` (for the default predictor).

    Args:
        watch: names of the task's constraints a backup is chosen by; ``None``: all of them.
            Leave out the ones ATACOM alone keeps, e.g. joint limits, which a control held for
            the whole horizon would cross by design.
        trigger: names of the constraints whose predicted entry into a margin calls for a
            backup (e.g. the moving obstacle's), among ``watch``'s; ``None``: those of ``watch``.
        horizon: seconds looked ahead.
        stride: control steps between checked times.
        candidates: random backup controls sampled per plan.
        cutoff: the screening distance (m) of the watched field constraints
            (:meth:`~redsdf.constraints.Constraint.screened_value`); it must exceed a row's
            margin plus its largest sphere radius, so that screened points never decide a row.
        predictor: the external state's prediction (:data:`Predictor`); ``None``:
            :class:`ConstantVelocity` within ``external_bounds``.
        seed: seed of the backup controls' sampling.
        choice: ``"nearest"``: the safe backup nearest to ATACOM's control, which keeps what it
            can of the agent's action; ``"safest"``: the one farthest from every margin.
    """

    CHOICES = ("nearest", "safest")

    def __init__(self, watch: Sequence[str] | None = None, trigger: Sequence[str] | None = None,
                 horizon: float = 0.6, stride: int = 2,
                 candidates: int = 32, cutoff: float = 0.2, predictor: Predictor | None = None, seed: int = 0,
                 choice: str = "safest"):
        if not horizon > 0 or not isinstance(stride, int) or stride < 1 or not isinstance(candidates, int) \
                or candidates < 1 or not cutoff > 0:
            raise RedsdfError(f"BackupShield needs horizon > 0 s, integer stride >= 1, integer candidates >= 1 and "
                              f"cutoff > 0 m; got {horizon}, {stride}, {candidates}, {cutoff}")
        if choice not in self.CHOICES:
            raise RedsdfError(f"BackupShield choice {choice!r} is unknown: use one of {', '.join(self.CHOICES)}")
        self.choice = choice
        self.watch = _names(watch, "watch")
        self.trigger = self.watch if trigger is None else _names(trigger, "trigger")
        if self.watch is not None and (self.trigger is None or not set(self.trigger) <= set(self.watch)):
            raise RedsdfError(f"BackupShield trigger {trigger} must be among watch {watch}: a backup is chosen by "
                              f"the watched constraints, so they must include the ones that call for it")
        self.horizon, self.stride, self.candidates, self.cutoff = float(horizon), stride, candidates, float(cutoff)
        self.predictor = predictor
        self.seed = int(seed)
        self._generator = torch.Generator().manual_seed(self.seed)
        self.reset()

    def reset(self, observed: np.ndarray | None = None) -> None:
        """Forget the last backup and observed external state (at each episode's start); or take
        ``observed`` ``(Z,)`` as the state observed one step before the coming one."""
        self._previous_z = None if observed is None else torch.as_tensor(np.asarray(observed, dtype=np.float64))
        self._backup: torch.Tensor | None = None

    def __repr__(self) -> str:
        return (f"BackupShield(watch={self.watch}, trigger={self.trigger}, horizon={self.horizon}, "
                f"stride={self.stride}, "
                f"candidates={self.candidates}, cutoff={self.cutoff}, predictor={self.predictor!r}, seed={self.seed}, "
                f"choice={self.choice!r})")

    def check(self, constraints: ConstraintSet) -> None:
        """Raise :class:`RedsdfError` unless ``constraints`` has every name in ``watch`` and ``trigger``."""
        unknown = sorted({n for n in (self.watch or []) + (self.trigger or []) if n not in constraints})
        if unknown:
            raise RedsdfError(f"BackupShield names constraints {unknown} the task does not have: "
                              f"choose among {', '.join(constraints.names)}")

    @staticmethod
    def _members(constraints: ConstraintSet, names: list[str] | None) -> ConstraintSet:
        return constraints if names is None else constraints.select(names)

    def predict(self, base: SafeTask, z: torch.Tensor | None,
                previous: torch.Tensor | None) -> tuple[torch.Tensor | None, torch.Tensor]:
        """The external state predicted at the checked times ``(H, Z)`` from its present ``z``
        ``(Z,)`` and the one observed a step before, ``previous`` (``None``: at rest), or
        ``None`` without an external state; and those times' step counts ``(H,)``."""
        frames = torch.arange(self.stride, max(round(self.horizon / base.dt), self.stride) + 1, self.stride)
        if z is None:
            return None, frames
        predictor = self.predictor
        if predictor is None:
            predictor = ConstantVelocity(*(base.external_bounds or (None, None)))
        previous = z if previous is None else previous.to(z)
        return predictor(z, previous, base.dt, frames.to(z.dtype) * base.dt), frames

    def _observe(self, base: SafeTask, dtype: torch.dtype) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """The present external state ``(Z,)`` (``None`` without one) and the last observed one,
        which it replaces."""
        z = base.external_state
        z = None if z is None else torch.as_tensor(np.asarray(z, dtype=np.float64)).to(dtype)
        previous, self._previous_z = self._previous_z, z
        return z, previous

    def worst_rows(self, base: SafeTask, s: torch.Tensor, u: torch.Tensor, z: torch.Tensor | None,
                   frames: torch.Tensor, names: list[str] | None) -> torch.Tensor:
        """Hold each control of ``u`` ``(C, U)`` from state ``s`` ``(S,)``; the largest row of the
        constraints ``names`` (``None``: all) over the checked ``frames`` ``(H,)`` (steps ahead),
        the external state at ``z`` ``(H, Z)`` then, per control ``(C,)`` (> 0: inside a margin)."""
        return self.worst_by_constraint(base, s, u, z, frames, names).amax(0)

    def worst_by_constraint(self, base: SafeTask, s: torch.Tensor, u: torch.Tensor, z: torch.Tensor | None,
                            frames: torch.Tensor, names: list[str] | None) -> torch.Tensor:
        """:meth:`worst_rows` for each of the ``K`` constraints ``names`` apart: ``(K, C)``."""
        bounds = base.state_bounds
        lower, upper = (None, None) if bounds is None else (torch.as_tensor(b).to(s) for b in bounds)
        states, current = [], s.expand(len(u), -1)
        for step in range(1, int(frames[-1]) + 1):
            current = base.dynamics.step(current, u, base.dt)
            if bounds is not None:
                current = torch.maximum(torch.minimum(current, upper), lower)
            if step % self.stride == 0:
                states.append(current)
        flat = torch.cat(states)  # (H * C, S), time-major
        zs = None if z is None else z.repeat_interleave(len(u), dim=0)
        rows = [c.screened_value(flat, zs if c.external_dim else None, self.cutoff).amax(-1)
                for c in self._members(base.constraints, names).members]
        return torch.stack(rows).reshape(len(rows), len(states), len(u)).amax(1)

    def __call__(self, base: SafeTask, proposal: torch.Tensor,
                 limits: torch.Tensor) -> tuple[torch.Tensor, ShieldDecision]:
        """The control to send ``(U,)`` for ATACOM's ``proposal`` ``(U,)`` at the task's present state,
        within ``limits`` ``(U,)``, and the decision."""
        s = torch.as_tensor(np.asarray(base.state, dtype=np.float64)).to(proposal)
        z, frames = self.predict(base, *self._observe(base, proposal.dtype))
        with torch.no_grad():
            by_trigger = self.worst_by_constraint(base, s, proposal[None], z, frames, self.trigger)[:, 0]
            predicted = float(by_trigger.max())
            if predicted < 0:
                return proposal, ShieldDecision(False, "", predicted)
            limits = limits.to(proposal)
            u = self._candidates(proposal, limits)
            worst = self.worst_rows(base, s, u, z, frames, self.watch)
            self._backup = u[self._chosen(u, worst, proposal, limits)]
        names = self._members(base.constraints, self.trigger).names
        return self._backup, ShieldDecision(True, names[int(by_trigger.argmax())], predicted)

    def _candidates(self, proposal: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
        """The backup controls to roll out ``(C, U)`` for ATACOM's ``proposal`` ``(U,)``, within ``limits`` ``(U,)``."""
        third = self.candidates // 3
        u = (2 * torch.rand(self.candidates, len(limits), generator=self._generator, dtype=proposal.dtype) - 1) * limits
        u[:third] = torch.sign(u[:third]) * limits
        u[2 * third:] = torch.maximum(torch.minimum(proposal + 0.5 * u[2 * third:], limits), -limits)
        previous = [] if self._backup is None else [self._backup]
        kept = [proposal, 0.5 * proposal] + previous + [torch.zeros_like(proposal)]
        return torch.cat([u, torch.stack(kept)])

    def _chosen(self, u: torch.Tensor, worst: torch.Tensor, proposal: torch.Tensor, limits: torch.Tensor) -> int:
        """The index of the control sent among ``u`` ``(C, U)`` with worst rows ``worst`` ``(C,)``."""
        safe = worst < 0
        if self.choice == "safest" or not bool(safe.any()):
            return int(torch.argmin(worst))
        distance = torch.linalg.vector_norm((u - proposal) / limits, dim=-1)
        return int(torch.argmin(torch.where(safe, distance, torch.inf)))


def _names(names: Sequence[str] | None, what: str) -> list[str] | None:
    """``names`` as a list of constraint names, checked to be strings (``None`` stays ``None``)."""
    if names is None:
        return None
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise RedsdfError(f'BackupShield {what} takes a list of constraint names, e.g. ["human"], got {names!r}')
    return list(names)
