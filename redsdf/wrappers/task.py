"""The protocol a gymnasium task implements for the safety wrappers.

:class:`~redsdf.wrappers.ATACOMWrapper` and :class:`~redsdf.wrappers.BackupShield` read a task
through these members of its ``env.unwrapped``, and nothing else. Every task of
:mod:`redsdf.envs` implements them; a task of your own needs the eight attributes (or
properties) below, ``None`` where it has no such thing. A vector environment
(:class:`gymnasium.vector.VectorEnv`, e.g. :mod:`redsdf.envs.vector`) implements them batched:
``state`` ``(N, S)`` and ``external_state`` / ``external_velocity`` ``(N, Z)`` for its N
environments (:func:`safe_vector_task`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from redsdf.constraints import ConstraintSet, ControlAffine
from redsdf.errors import RedsdfError


@runtime_checkable
class SafeTask(Protocol):
    """What a task exposes for the safety wrappers (on its ``env.unwrapped``).

    Attributes:
        state: the current state ``s`` ``(S,)`` that the constraints and the dynamics take.
        dt: the control period (s).
        dynamics: the control-affine system whose control is the task's action.
        constraints: the task's inequality constraints ``k(s[, z]) < 0``, a named
            :class:`~redsdf.constraints.ConstraintSet`.
        external_state: a moving object's state ``z`` ``(Z,)`` the constraints depend on, or
            ``None``.
        external_velocity: its rate ``ż`` ``(Z,)`` over the coming step, or ``None``.
        state_bounds: ``(lower (S,), upper (S,))`` the simulation clips the state to (e.g. joint
            stops), or ``None``.
        external_bounds: ``(lower (Z,), upper (Z,))`` bounds of the external state for its
            prediction, or ``None``.
    """

    state: np.ndarray
    dt: float
    dynamics: ControlAffine
    constraints: ConstraintSet
    external_state: np.ndarray | None
    external_velocity: np.ndarray | None
    state_bounds: tuple[np.ndarray, np.ndarray] | None
    external_bounds: tuple[np.ndarray, np.ndarray] | None


TASK_MEMBERS = ("state", "dt", "dynamics", "constraints", "external_state", "external_velocity",
                "state_bounds", "external_bounds")


def safe_task(env: gym.Env) -> SafeTask:
    """``env.unwrapped``, checked to implement :class:`SafeTask`.

    Raises:
        RedsdfError: a member is missing, the constraints are not a named set, or the dynamics
            are not a :class:`~redsdf.constraints.ControlAffine`.
    """
    return _checked(env.unwrapped)


def safe_vector_task(env: gym.vector.VectorEnv) -> SafeTask:
    """``env.unwrapped`` of a vector environment, checked to implement :class:`SafeTask` batched:
    ``state`` ``(N, S)`` and, where there is one, ``external_state`` / ``external_velocity``
    ``(N, Z)`` for its ``N = env.num_envs`` environments.

    Raises:
        RedsdfError: as :func:`safe_task`, or the state or external state has no batch axis of N.
    """
    base = _checked(env.unwrapped)
    n, dim = env.num_envs, base.dynamics.state_dim
    shape = np.shape(base.state)
    if shape != (n, dim):
        raise RedsdfError(f"{type(base).__name__}.state must be batched, shape ({n}, {dim}) for its {n} environments, "
                          f"got {shape}: give the vector environment an (N, S) state array")
    for name in ("external_state", "external_velocity"):
        value = getattr(base, name)
        if value is not None and (np.ndim(value) != 2 or len(value) != n):
            raise RedsdfError(f"{type(base).__name__}.{name} must be batched, shape ({n}, Z), got {np.shape(value)}")
    return base


def _checked(base) -> SafeTask:
    missing = [m for m in TASK_MEMBERS if not hasattr(base, m)]
    if missing:
        raise RedsdfError(f"{type(base).__name__} does not implement redsdf.wrappers.SafeTask: it lacks "
                          f"{', '.join(missing)} (set them, None where the task has none)")
    if not isinstance(base.constraints, ConstraintSet):
        raise RedsdfError(f"{type(base).__name__}.constraints must be a named ConstraintSet, got "
                          f"{type(base.constraints).__name__}: wrap them as ConstraintSet({{name: constraint}})")
    if not isinstance(base.dynamics, ControlAffine):
        raise RedsdfError(f"{type(base).__name__}.dynamics must be a ControlAffine, got {type(base.dynamics).__name__}")
    return base
