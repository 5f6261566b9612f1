"""Shared control templates: phases, their finite state machine, and the rewards derived from them.

A :class:`SharedControlTemplate` is data: an ordered tuple of :class:`Phase`, each with an
:class:`~redsdf.sct.mappings.InputMapping`, its active constraints and a :class:`Transition`.
One step of a phase ``q`` is (paper eq. 1-3)

    H_{t+1} = project_q(displace(H_t, map_q(a_t)))

and after the robot has moved, the FSM goes to the transition's ``to`` phase when the
transition distance ``d_t`` drops below its threshold. The rewards (eq. 5-7) are

    sparse: r_t = r_T - aᵀa
    shaped: r_t = r_T + k (d_{t-1} - d_t) - aᵀ R_a a - fᵀ R_f f

with ``R_a = diag(action_cost)``, ``R_f = diag(force_cost)``. **Continuity across a phase
change**: both distances of the shaping term are those of the phase that was active during the
step, at the poses before and after it, so on the first step of a new phase ``d_{t-1}`` is the
*new* phase's distance at the pose where the change happened. The term is then always the
change of one continuous function over one step (bounded by ``k`` times its Lipschitz constant
times the step's motion) and never a jump between two phases' distances (e.g. 0.04 m to 1 rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Mapping, Sequence

import numpy as np

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.sct.constraints import ActiveConstraint
from redsdf.sct.mappings import InputMapping
from redsdf.sct.se3 import displace, tilt_angle


def _tip(pose: np.ndarray) -> float:
    return math.hypot(*pose[:3, 3].tolist())


def _z(pose: np.ndarray) -> float:
    return float(pose[2, 3])


def _xy(pose: np.ndarray) -> float:
    return float(np.hypot(pose[0, 3], pose[1, 3]))


#: the named measures ``m(H)`` of a transition distance ``d = |m(H) - target|``: ``"tip"`` the distance
#: (m) of the tool origin from the task origin, ``"z"`` its height (m), ``"xy"`` its horizontal distance
#: (m) from the task z axis, ``"tilt"`` the tilt angle α (rad)
DISTANCES: dict[str, Callable[[np.ndarray], float]] = {"tip": _tip, "z": _z, "xy": _xy, "tilt": tilt_angle}


@dataclass(frozen=True)
class Transition:
    """A phase's transition distance ``d = |m(H) - target|`` and its threshold.

    Args:
        distance: a name of :data:`DISTANCES` (``"tip"``, ``"z"``, ``"xy"``, ``"tilt"``), or a function
            ``m(H (4, 4)) -> float`` (Python templates only).
        threshold: the FSM leaves the phase once ``d`` drops below it (m or rad, as ``distance``).
        to: the next phase's name; ``None`` for the final phase, where ``d < threshold`` marks the
            template as complete.
        target: the value of the measure the phase moves towards (m or rad).
    """

    distance: str | Callable[[np.ndarray], float]
    threshold: float | None = None
    to: str | None = None
    target: float = 0.0

    def __post_init__(self):
        if isinstance(self.distance, str) and self.distance not in DISTANCES:
            raise RedsdfError(f"transition.distance: unknown {self.distance!r}: choose one of {sorted(DISTANCES)}")
        if not isinstance(self.distance, str) and not callable(self.distance):
            raise RedsdfError("transition.distance must be a name of redsdf.sct.DISTANCES or a function of the pose")
        if self.threshold is None:
            raise RedsdfError("transition.threshold is missing: give the distance below which the phase ends")
        if not math.isfinite(float(self.threshold)):
            raise RedsdfError(f"transition.threshold must be a finite number, got {self.threshold!r}")
        if not math.isfinite(float(self.target)):
            raise RedsdfError(f"transition.target must be a finite number, got {self.target!r}")
        object.__setattr__(self, "threshold", float(self.threshold))
        object.__setattr__(self, "target", float(self.target))

    def measure(self, pose: np.ndarray) -> float:
        """The transition distance ``d`` at ``pose`` ``(4, 4)`` (m or rad)."""
        m = DISTANCES[self.distance] if isinstance(self.distance, str) else self.distance
        return abs(float(m(pose)) - self.target)


@dataclass(frozen=True)
class Phase:
    """One state of the FSM: its input mapping, active constraints (applied in order) and transition."""

    name: str
    mapping: InputMapping
    constraints: tuple[ActiveConstraint, ...]
    transition: Transition

    def __post_init__(self):
        object.__setattr__(self, "constraints", tuple(self.constraints))

    def project(self, pose: np.ndarray) -> np.ndarray:
        """``pose`` ``(4, 4)`` projected by the phase's constraints in order (``project_q``)."""
        out = np.array(pose, dtype=np.float64)
        for c in self.constraints:
            out = c.project(out)
        return out


def _diagonal(value: float | Sequence[float], n: int, name: str) -> tuple[float, ...]:
    """A non-negative diagonal of ``n`` entries from a scalar or ``n`` numbers."""
    v = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)) if np.ndim(value) == 0 else np.asarray(
        value, dtype=np.float64)
    if v.shape != (n,) or not np.isfinite(v).all() or (v < 0).any():
        raise RedsdfError(f"{name} must be a number or {n} numbers, all >= 0, got {value!r}")
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class SharedControlTemplate:
    """A shared control template: the phases of the FSM and the weights of its shaped reward.

    Args:
        phases: the phases (unique names); every phase takes the same number of inputs n and is
            reachable from ``initial`` through the transitions.
        initial: the first phase's name; ``None``: the first of ``phases``.
        k: the weight of the progress term ``k (d_{t-1} - d_t)`` (per m or rad).
        action_cost: the diagonal of ``R_a``: a number or n numbers >= 0.
        force_cost: the diagonal of ``R_f`` (per N²): a number or 3 numbers >= 0.

    Example (a two-phase approach-then-descend template)::

        from redsdf.sct import Cuboid, FixedOrientation, Phase, SharedControlTemplate, Transition, Translation
        approach = Phase("approach", Translation(speed=0.1), (FixedOrientation(),),
                         Transition("xy", threshold=0.005, to="descend"))
        descend = Phase("descend", Translation(speed=0.02), (FixedOrientation(), Cuboid((0.01, 0.01, 0.2))),
                        Transition("z", threshold=0.002, target=-0.05))
        template = SharedControlTemplate((approach, descend), k=100.0)

    Raises:
        RedsdfError: naming the template field: no phases, duplicate names, an unknown
            ``initial`` or ``transition.to``, an unreachable phase, mappings of different n.
    """

    phases: tuple[Phase, ...]
    initial: str | None = None
    k: float = 1.0
    action_cost: float | tuple[float, ...] = 1.0
    force_cost: float | tuple[float, ...] = 0.0

    def __post_init__(self):
        phases = tuple(self.phases)
        object.__setattr__(self, "phases", phases)
        if not phases:
            raise RedsdfError("phases: a template needs at least one phase")
        for i, p in enumerate(phases):
            if not isinstance(p, Phase):
                raise RedsdfError(f"phases[{i}] must be a Phase, got {type(p).__name__}")
            if not isinstance(p.name, str) or not p.name:
                raise RedsdfError(f"phases[{i}].name must be a non-empty string, got {p.name!r}")
            if not isinstance(p.transition, Transition):
                raise RedsdfError(f"phases[{i}].transition must be a Transition, got {type(p.transition).__name__}")
            if not isinstance(p.mapping, InputMapping):
                raise RedsdfError(f"phases[{i}].mapping must be an InputMapping, got {type(p.mapping).__name__}")
            for j, c in enumerate(p.constraints):
                if not isinstance(c, ActiveConstraint):
                    raise RedsdfError(f"phases[{i}].constraints[{j}] must be an ActiveConstraint, "
                                      f"got {type(c).__name__}")
        names = [p.name for p in phases]
        for i, name in enumerate(names):
            if names.index(name) != i:
                raise RedsdfError(f"phases[{i}].name: {name!r} is already the name of phases[{names.index(name)}]")
        initial = names[0] if self.initial is None else self.initial
        if initial not in names:
            raise RedsdfError(f"initial: {initial!r} is not a phase: choose one of {names}")
        object.__setattr__(self, "initial", initial)
        for i, p in enumerate(phases):
            if p.transition.to is not None and p.transition.to not in names:
                raise RedsdfError(f"phases[{i}].transition.to: {p.transition.to!r} is not a phase: choose one of "
                                  f"{names} or None for a final phase")
            if p.mapping.dim != phases[0].mapping.dim:
                raise RedsdfError(f"phases[{i}].mapping takes {p.mapping.dim} inputs but phases[0].mapping takes "
                                  f"{phases[0].mapping.dim}: every phase needs the same number of inputs")
        reached, name = [initial], initial
        while (name := self.phase(name).transition.to) is not None and name not in reached:
            reached.append(name)
        for i, p in enumerate(phases):
            if p.name not in reached:
                raise RedsdfError(f"phases[{i}] ({p.name!r}) is unreachable from initial {initial!r}: point a "
                                  "transition.to at it or remove it")
        if not math.isfinite(float(self.k)):
            raise RedsdfError(f"k must be a finite number, got {self.k!r}")
        object.__setattr__(self, "k", float(self.k))
        object.__setattr__(self, "action_cost", _diagonal(self.action_cost, self.dim, "action_cost"))
        object.__setattr__(self, "force_cost", _diagonal(self.force_cost, 3, "force_cost"))

    @property
    def dim(self) -> int:
        """The number of inputs n of every phase."""
        return self.phases[0].mapping.dim

    @property
    def names(self) -> tuple[str, ...]:
        """The phase names in order (the order of the wrapper's one-hot)."""
        return tuple(p.name for p in self.phases)

    def phase(self, name: str) -> Phase:
        """The phase called ``name``."""
        for p in self.phases:
            if p.name == name:
                return p
        raise RedsdfError(f"no phase {name!r} in this template: choose one of {list(self.names)}")

    def resolve(self, fields: Mapping[str, DistanceField]) -> SharedControlTemplate:
        """This template with every keep-out field given by name looked up in ``fields`` (a task's ``sct_fields``)."""
        phases = tuple(replace(p, constraints=tuple(c.resolved(fields) for c in p.constraints)) for p in self.phases)
        return replace(self, phases=phases)

    def step(self, phase: str, pose: np.ndarray, action: np.ndarray, dt: float | None = None) -> np.ndarray:
        """The desired pose ``(4, 4)`` after input ``action`` ``(n,)`` in ``phase`` from ``pose`` ``(4, 4)``.

        ``project_q(displace(H, map_q(a)))``; ``dt`` (s) is the period for mappings whose own ``dt`` is None.
        """
        p = self.phase(phase)
        return p.project(displace(pose, p.mapping.displacement(action, dt)))

    def distance(self, phase: str, pose: np.ndarray) -> float:
        """The transition distance ``d`` of ``phase`` at ``pose`` ``(4, 4)``."""
        return self.phase(phase).transition.measure(pose)

    def next_phase(self, phase: str, pose: np.ndarray) -> str:
        """The phase after reaching ``pose`` in ``phase``: ``transition.to`` if ``d < threshold``, else ``phase``."""
        t = self.phase(phase).transition
        return t.to if t.to is not None and t.measure(pose) < t.threshold else phase

    def complete(self, phase: str, pose: np.ndarray) -> bool:
        """Whether ``phase`` is final (no ``to``) and its distance at ``pose`` is below its threshold."""
        t = self.phase(phase).transition
        return t.to is None and t.measure(pose) < t.threshold

    def sparse_reward(self, terminal_reward: float, action: np.ndarray) -> float:
        """``r_T - aᵀa`` (paper eq. 9) for the agent's input ``action`` ``(n,)``."""
        a = np.asarray(action, dtype=np.float64)
        return float(terminal_reward - a @ a)

    def shaped_reward(self, terminal_reward: float, phase: str, previous_pose: np.ndarray, pose: np.ndarray,
                      action: np.ndarray, force: np.ndarray | None = None) -> float:
        """``r_T + k (d_{t-1} - d_t) - aᵀ R_a a - fᵀ R_f f`` (paper eq. 7) for one step taken in ``phase``.

        Args:
            terminal_reward: the task's primary reward ``r_T`` this step.
            phase: the phase active during the step; both distances are its own (see the module docstring).
            previous_pose, pose: ``H_{t-1}``, ``H_t`` ``(4, 4)``: the measured poses before and after the step.
            action: the agent's input ``(n,)``.
            force: the contact force ``(3,)`` (N) after the step; None: zero.
        """
        a = np.asarray(action, dtype=np.float64)
        f = np.zeros(3) if force is None else np.asarray(force, dtype=np.float64)
        progress = self.distance(phase, previous_pose) - self.distance(phase, pose)
        return float(terminal_reward + self.k * progress - a @ (np.asarray(self.action_cost) * a)
                     - f @ (np.asarray(self.force_cost) * f))
