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

What makes it cheap, with the decisions above unchanged: the proposal's check first evaluates
the trigger constraints' far-field bounds alone (:meth:`~redsdf.constraints.Constraint.far_value`:
for a learned human field, the distance from each arm sphere to the human links' bounding balls
at the predicted configurations); where every rolled-out point lies beyond ``cutoff`` of every
ball, those bounds *are* the screened rows the full check would compute, so the check ends there
(``ShieldDecision.screened``); otherwise only the rolled-out states it leaves open (a point
within ``cutoff``) are evaluated in full, the others keep their bounds. With ``compile=True``
that screen is one ``torch.compile``-d call (rollout, forward kinematics of the arm and the
human, balls, rows). Plans are evaluated in full: near the human, where backups are planned,
the screen leaves most of a plan's states open and costs more than it saves. (Bounds from the
arm's speed limits alone, without rolling out the proposal, would screen nothing: a control
held 0.6 s at the Panda's joint speeds sweeps over a metre.)

With ``reuse=True``, while the proposal keeps triggering, the backup sent at the previous step
is checked again on the ``watch`` rows against the newest prediction and sent again
(``ShieldDecision.reused``) if its worst row is still below 0 and no larger than when it was
chosen (it has lost none of its room); otherwise a new plan is made. A reused backup passes the
same check as a new plan's candidates (same rows, horizon and prediction), but it is not the
control a new plan would have picked.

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

from redsdf._checks import inputs_checked
from redsdf.constraints import ConstraintSet
from redsdf.constraints.atacom import _compiled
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
        screened: the proposal's check was decided by the far-field bounds alone (every point
            beyond ``cutoff``), which equal the full check's rows there.
        reused: the backup sent is the previous step's, checked again against the newest prediction.
        backup_worst: the largest predicted ``watch`` row of the backup sent (m; < 0: it keeps
            every margin over the horizon); NaN when ATACOM's control was sent.
    """

    backup: bool
    trigger: str
    predicted: float
    screened: bool = False
    reused: bool = False
    backup_worst: float = float("nan")

    def as_info(self) -> dict[str, bool | str | float]:
        """The decision as ``info`` entries: ``shield_backup``, ``shield_trigger``, ``shield_predicted``,
        ``shield_screened``, ``shield_reused`` and ``shield_backup_worst``."""
        return {"shield_backup": self.backup, "shield_trigger": self.trigger, "shield_predicted": self.predicted,
                "shield_screened": self.screened, "shield_reused": self.reused,
                "shield_backup_worst": self.backup_worst}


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
        reuse: send the previous backup again while it keeps its room (module docstring).
        screen: check the proposal on the far-field bounds first (module docstring); ``False``
            runs every check in full, for audits.
        compile: run the screen through ``torch.compile`` (the first call compiles, about a
            minute on 2 CPU cores); the task's fields' weights are folded in as constants.
    """

    CHOICES = ("nearest", "safest")

    def __init__(self, watch: Sequence[str] | None = None, trigger: Sequence[str] | None = None,
                 horizon: float = 0.6, stride: int = 2,
                 candidates: int = 32, cutoff: float = 0.2, predictor: Predictor | None = None, seed: int = 0,
                 choice: str = "safest", reuse: bool = True, screen: bool = True, compile: bool = False):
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
        self.reuse, self.screen, self.compile = bool(reuse), bool(screen), bool(compile)
        self._generator = torch.Generator().manual_seed(self.seed)
        self._screen_fn: tuple[SafeTask, Callable] | None = None
        self._selected: dict[tuple[int, tuple[str, ...]], tuple[ConstraintSet, ConstraintSet]] = {}
        self.reset()

    def reset(self, observed: np.ndarray | None = None) -> None:
        """Forget the last backup and observed external state (at each episode's start); or take
        ``observed`` ``(Z,)`` as the state observed one step before the coming one."""
        self._previous_z = None if observed is None else torch.as_tensor(np.asarray(observed, dtype=np.float64))
        self._backup: torch.Tensor | None = None
        self._backup_worst = float("nan")  # the last plan's worst watched row when it was chosen
        self._held = False  # whether the previous step sent the backup

    def __repr__(self) -> str:
        return (f"BackupShield(watch={self.watch}, trigger={self.trigger}, horizon={self.horizon}, "
                f"stride={self.stride}, "
                f"candidates={self.candidates}, cutoff={self.cutoff}, predictor={self.predictor!r}, seed={self.seed}, "
                f"choice={self.choice!r}, reuse={self.reuse}, screen={self.screen}, compile={self.compile})")

    def check(self, constraints: ConstraintSet) -> None:
        """Raise :class:`RedsdfError` unless ``constraints`` has every name in ``watch`` and ``trigger``."""
        unknown = sorted({n for n in (self.watch or []) + (self.trigger or []) if n not in constraints})
        if unknown:
            raise RedsdfError(f"BackupShield names constraints {unknown} the task does not have: "
                              f"choose among {', '.join(constraints.names)}")

    def _members(self, constraints: ConstraintSet, names: list[str] | None) -> ConstraintSet:
        """The members ``names`` (``None``: all) of ``constraints``, selected once per set (a
        selection builds a module, which costs more than a screened check's arithmetic)."""
        if names is None:
            return constraints
        key = (id(constraints), tuple(names))
        if key not in self._selected or self._selected[key][0] is not constraints:
            self._selected[key] = (constraints, constraints.select(names))
        return self._selected[key][1]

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
        return self._worst(base, s, u, z, int(frames[-1]), names, None)[0]

    def far_rows(self, base: SafeTask, s: torch.Tensor, u: torch.Tensor, z: torch.Tensor | None,
                 steps: int, names: list[str] | None) -> tuple[torch.Tensor, torch.Tensor]:
        """The constraints' largest far-field rows (:meth:`~redsdf.constraints.Constraint.far_value`)
        at each rolled-out state ``(K, H * C)`` (time-major, as :meth:`_rollout`), and whether each
        equals the full screened row there ``(K, H * C)`` (bool: every point beyond ``cutoff``)."""
        flat, zs = self._rollout(base, s, u, z, steps)
        parts = [c.far_value(flat, zs if c.external_dim else None, self.cutoff)
                 for c in self._members(base.constraints, names).members]
        return torch.stack([k.amax(-1) for k, _ in parts]), torch.stack([exact for _, exact in parts])

    def _worst(self, base: SafeTask, s: torch.Tensor, u: torch.Tensor, z: torch.Tensor | None, steps: int,
               names: list[str] | None, far: tuple[torch.Tensor, torch.Tensor] | None) -> tuple[torch.Tensor, bool]:
        """:meth:`worst_by_constraint` ``(K, C)`` over ``steps`` steps, taken from the far-field screen
        ``far`` (:meth:`far_rows`, or ``None``) at the states where it is exact and evaluated in full
        at the others, and whether it was exact everywhere (nothing more evaluated)."""
        members = self._members(base.constraints, names).members
        if far is not None and bool(far[1].all()):
            return far[0].reshape(len(members), -1, len(u)).amax(1), True
        flat, zs = self._rollout(base, s, u, z, steps)
        rows = []
        for i, c in enumerate(members):
            zc = zs if c.external_dim else None
            if far is None:
                rows.append(c.screened_value(flat, zc, self.cutoff).amax(-1))
                continue
            k, open_ = far[0][i].clone(), ~far[1][i]
            if bool(open_.any()):
                k[open_] = c.screened_value(flat[open_], None if zc is None else zc[open_], self.cutoff).amax(-1)
            rows.append(k)
        return torch.stack(rows).reshape(len(members), -1, len(u)).amax(1), False

    def _rollout(self, base: SafeTask, s: torch.Tensor, u: torch.Tensor, z: torch.Tensor | None,
                 steps: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Each control of ``u`` ``(C, U)`` held from ``s`` ``(S,)`` for ``steps`` steps: the states at
        every ``stride``-th step ``(H * C, S)``, time-major, and the predicted ``z`` ``(H, Z)`` beside them."""
        bounds = base.state_bounds
        lower, upper = (None, None) if bounds is None else (torch.as_tensor(b).to(s) for b in bounds)
        states, current = [], s.expand(len(u), -1)
        for step in range(1, steps + 1):
            current = base.dynamics.step(current, u, base.dt)
            if bounds is not None:
                current = torch.maximum(torch.minimum(current, upper), lower)
            if step % self.stride == 0:
                states.append(current)
        return torch.cat(states), None if z is None else z.repeat_interleave(len(u), dim=0)

    def _check_proposal(self, base: SafeTask, s: torch.Tensor, proposal: torch.Tensor, z: torch.Tensor | None,
                        frames: torch.Tensor) -> tuple[torch.Tensor, bool]:
        """The trigger constraints' worst rows of the proposal ``(K,)`` and whether the far-field
        screen decided them alone; with ``compile`` the screen is one compiled call."""
        steps, far = int(frames[-1]), None
        if self.screen and not self.compile:
            far = self.far_rows(base, s, proposal[None], z, steps, self.trigger)
        elif self.screen:
            if self._screen_fn is None or self._screen_fn[0] is not base:
                def screen(s, u, z):
                    return self.far_rows(base, s, u, z, steps, self.trigger)
                self._screen_fn = (base, _compiled(screen))
            with inputs_checked():  # the state and proposal are ATACOM's, checked there
                far = self._screen_fn[1](s, proposal[None], z)
        worst, screened = self._worst(base, s, proposal[None], z, steps, self.trigger, far)
        return worst[:, 0], screened

    def __call__(self, base: SafeTask, proposal: torch.Tensor,
                 limits: torch.Tensor) -> tuple[torch.Tensor, ShieldDecision]:
        """The control to send ``(U,)`` for ATACOM's ``proposal`` ``(U,)`` at the task's present state,
        within ``limits`` ``(U,)``, and the decision."""
        s = torch.as_tensor(np.asarray(base.state, dtype=np.float64)).to(proposal)
        z, frames = self.predict(base, *self._observe(base, proposal.dtype))
        with torch.no_grad():
            by_trigger, screened = self._check_proposal(base, s, proposal, z, frames)
            predicted = float(by_trigger.max())
            if predicted < 0:
                self._held = False
                return proposal, ShieldDecision(False, "", predicted, screened=screened)
            trigger = self._members(base.constraints, self.trigger).names[int(by_trigger.argmax())]
            if self.reuse and self._held:
                kept = float(self.worst_rows(base, s, self._backup[None], z, frames, self.watch)[0])
                if kept < 0 and kept <= self._backup_worst:
                    return self._backup, ShieldDecision(True, trigger, predicted, screened, True, kept)
            limits = limits.to(proposal)
            u = self._candidates(proposal, limits)
            worst = self.worst_rows(base, s, u, z, frames, self.watch)
            chosen = self._chosen(u, worst, proposal, limits)
            self._backup, self._backup_worst, self._held = u[chosen], float(worst[chosen]), True
        return self._backup, ShieldDecision(True, trigger, predicted, screened, False, self._backup_worst)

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
