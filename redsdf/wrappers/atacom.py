"""Gymnasium wrapper: the agent acts in ATACOM's safe action space (e.g. for SB3 agents).

The wrapped task implements :class:`~redsdf.wrappers.SafeTask` (its state, dynamics, named
constraints and external state). The agent's action space is ``Box(-1, 1, (U,))``; its action
times ``action_scale`` is the tangent action ``a``. Symmetric finite bounds of the
environment's action space become ATACOM's control limits, so only the tangent part is scaled
to meet them. A :class:`~redsdf.wrappers.BackupShield` may check each control against the
coming motion of a moving obstacle and replace it by a backup.

Given a vector environment (:class:`gymnasium.vector.VectorEnv` with the batched
:class:`~redsdf.wrappers.SafeTask` members, e.g. ``gym.make_vec("redsdf/Table-v0", num_envs=N)``),
``ATACOMWrapper(...)`` returns a :class:`~redsdf.wrappers.vector.VectorATACOMWrapper` instead:
the same settings, one batched ATACOM call per step for all N environments. Both wrappers compute
their controls and diagnostics with :func:`safe_controls` (the single one with a batch of 1).
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np
import torch

from redsdf.constraints import ATACOM, Constraint, ConstraintSet
from redsdf.errors import RedsdfError
from redsdf.wrappers.shield import BackupShield
from redsdf.wrappers.task import safe_task


def _with_extra(constraints: ConstraintSet, extra: Mapping[str, Constraint] | None) -> ConstraintSet:
    """The task's constraints followed by ``extra`` (names must differ)."""
    if not extra:
        return constraints
    clash = sorted(set(extra) & set(constraints.names))
    if clash:
        raise RedsdfError(f"extra constraints {clash} have names of the task's own: choose other names")
    return ConstraintSet({**dict(constraints.items()), **extra})


def build_atacom(task, space: gym.spaces.Space, atacom: ATACOM | None,
                 extra_constraints: Mapping[str, Constraint] | None, atacom_kwargs: dict[str, Any]) -> ATACOM:
    """``atacom``, or one built from the task's constraints (and ``extra_constraints``) and dynamics
    with ``atacom_kwargs``; symmetric finite bounds of the (one environment's) action ``space``
    become its control limits unless ``atacom_kwargs`` has ``control_limits``.

    Raises:
        RedsdfError: ``space`` is not a Box of the dynamics' control, its bounds are not
            symmetric, or ``extra_constraints`` come with a ready ``atacom``.
    """
    if not isinstance(space, gym.spaces.Box) or space.shape != (task.dynamics.control_dim,):
        raise RedsdfError(
            f"the environment's action space must be a Box of shape ({task.dynamics.control_dim},) "
            "holding the dynamics' control"
        )
    if atacom is not None:
        if extra_constraints:
            raise RedsdfError("extra_constraints go into the ATACOM built here: add them to your own ATACOM instead")
        return atacom
    if "control_limits" not in atacom_kwargs and np.isfinite(space.high).all():
        if not np.allclose(space.low, -space.high):
            raise RedsdfError("ATACOMWrapper needs symmetric control bounds: pass control_limits yourself")
        atacom_kwargs["control_limits"] = torch.as_tensor(space.high, dtype=torch.float64)
    return ATACOM(_with_extra(task.constraints, extra_constraints), task.dynamics, **atacom_kwargs)


def _batch(value: Any, batch: int, dtype: torch.dtype) -> torch.Tensor | None:
    """``value`` as a ``(batch, -1)`` tensor of ``dtype`` (``None`` stays ``None``)."""
    return None if value is None else torch.as_tensor(np.asarray(value, dtype=np.float64)).to(dtype).reshape(batch, -1)


def safe_controls(atacom: ATACOM, task, actions: np.ndarray, action_scale: float, dtype: torch.dtype,
                  row_names: list[str]) -> tuple[torch.Tensor, dict[str, np.ndarray]]:
    """Safe controls ``(B, U)`` for agent actions ``(B, U)`` (clipped to ``[-1, 1]``) at the task's
    current state(s), in one :meth:`ATACOM.control` call, and the per-row diagnostics.

    ``task`` has the :class:`~redsdf.wrappers.SafeTask` members for ``B`` environments: ``state``
    ``(S,)`` for ``B = 1`` or ``(B, S)``. Diagnostics, ``(B,)`` arrays: ``atacom_bounds_violated``,
    ``atacom_scale``, ``atacom_max_violation`` (largest ``k + μ`` of the row) and ``atacom_worst``
    (the name of the constraint with that row, ``""`` on the manifold; ``row_names`` names each
    row of the violation).
    """
    batch = len(actions)
    a = _batch(np.clip(actions, -1.0, 1.0), batch, dtype) * action_scale
    with torch.no_grad():
        u, info = atacom.control(_batch(task.state, batch, dtype), a, _batch(task.external_state, batch, dtype),
                                 _batch(task.external_velocity, batch, dtype))
    largest, row = (t.numpy() for t in info.violation.max(dim=1))
    worst = np.where(largest > 0, np.asarray(row_names, dtype=object)[row], "")
    return u, {"atacom_bounds_violated": info.bounds_violated.numpy(), "atacom_scale": info.scale.numpy(),
               "atacom_max_violation": largest, "atacom_worst": worst}


def _with_flag(space: gym.Space, shield: BackupShield | None) -> gym.spaces.Box:
    """``space`` (a flat Box) with one more entry in [0, 1]: the shield's intervention flag."""
    if shield is None:
        raise RedsdfError("shield_observation adds the shield's intervention to the observation: give a shield too")
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise RedsdfError(f"shield_observation appends to a flat Box observation, got {space}: flatten it first")
    return gym.spaces.Box(np.append(space.low, 0.0).astype(space.dtype), np.append(space.high, 1.0).astype(space.dtype),
                          dtype=space.dtype)


def _row_members(atacom: ATACOM) -> list[str]:
    """The constraint name of each row of ATACOM's violation: the inequality members', then ``"equality"``."""
    c = atacom.constraints
    names = [n for n, m in c.items() for _ in range(m.dim)] if isinstance(c, ConstraintSet) else ["constraints"] * c.dim
    return names + ["equality"] * (0 if atacom.equality is None else atacom.equality.dim)


class ATACOMWrapper(gym.ActionWrapper):
    """Map agent actions in ``[-1, 1]^U`` to safe controls with ATACOM.

    ``step``'s info gains ``"atacom_bounds_violated"`` (bool: the safety terms alone exceed the
    control limits), ``"atacom_scale"`` (the factor on the tangent part) and
    ``"atacom_max_violation"`` (largest ``k + μ``, 0 on the manifold), ``"atacom_worst"`` (the
    name of the constraint with that largest row, ``""`` when it is 0), and with a shield ``"shield_backup"`` (bool:
    the shield sent its backup instead of ATACOM's control), ``"shield_trigger"`` (the watched
    constraint that called for it, ``""`` when none did), ``"shield_predicted"`` (m: the
    largest predicted row of ATACOM's control over the horizon), ``"shield_screened"``,
    ``"shield_reused"`` and ``"shield_backup_worst"`` (:class:`~redsdf.wrappers.ShieldDecision`).

    Args:
        env: the environment; its ``unwrapped`` implements :class:`~redsdf.wrappers.SafeTask`.
        atacom: a ready :class:`~redsdf.constraints.ATACOM`; if ``None`` one is built from the
            task's constraints and dynamics with ``atacom_kwargs`` (e.g. ``slack={name: Slack}``,
            ``equality=``).
        action_scale: tangent speed for an agent action of norm 1 (control units).
        dtype: torch dtype of the computation.
        shield: a :class:`~redsdf.wrappers.BackupShield` over ATACOM's control (it needs finite
            control limits and names constraints of the task), or ``None``.
        extra_constraints: ``{name: Constraint}`` kept beside the task's own (e.g. a learned
            :class:`~redsdf.critics.CVaRConstraint`), when ATACOM is built here.
        shield_observation: append the shield's last intervention to the observation (one more
            entry: 1.0 where the step's control was the backup, 0.0 otherwise and after
            ``reset``), so the agent can tell its action was replaced. Needs a shield and a
            flat ``Box`` observation space.
    """

    def __new__(cls, env: gym.Env | gym.vector.VectorEnv | None = None, *args: Any, **kwargs: Any):
        """A :class:`~redsdf.wrappers.vector.VectorATACOMWrapper` for a vector environment, else this wrapper."""
        if cls is ATACOMWrapper and isinstance(env, gym.vector.VectorEnv):
            from redsdf.wrappers.vector import VectorATACOMWrapper

            return VectorATACOMWrapper(env, *args, **kwargs)
        return super().__new__(cls)

    def __init__(self, env: gym.Env, atacom: ATACOM | None = None, action_scale: float = 1.0,
                 dtype: torch.dtype = torch.float64, shield: BackupShield | None = None,
                 extra_constraints: Mapping[str, Constraint] | None = None, shield_observation: bool = False,
                 **atacom_kwargs: Any):
        super().__init__(env)
        base = safe_task(env)
        space = env.action_space
        atacom = build_atacom(base, space, atacom, extra_constraints, atacom_kwargs)
        if shield is not None and not np.isfinite(space.high).all():
            raise RedsdfError("a BackupShield samples its backups within the control limits: give the "
                              "environment a finite action space")
        if shield is not None:
            shield.check(base.constraints)
        self.shield_observation = bool(shield_observation)
        if self.shield_observation:
            self.observation_space = _with_flag(env.observation_space, shield)
        self.task = base
        self.atacom = atacom
        self.shield = shield
        self.action_scale = float(action_scale)
        self.dtype = dtype
        self.action_space = gym.spaces.Box(-1.0, 1.0, (atacom.action_dim,), dtype=np.float32)
        self._last: dict[str, Any] = {}
        self._row_names = _row_members(atacom)

    def action(self, action: np.ndarray) -> np.ndarray:
        """Safe control for the agent's action ``(U,)`` at the environment's current state."""
        base = self.task
        u, diagnostics = safe_controls(self.atacom, base, np.asarray(action)[None], self.action_scale, self.dtype,
                                       self._row_names)
        self._last = {key: value[0].item() if value.dtype != object else value[0] for key, value in diagnostics.items()}
        control = u[0]
        if self.shield is not None:
            control, decision = self.shield(base, control, torch.as_tensor(self.env.action_space.high,
                                                                           dtype=torch.float64))
            self._last.update(decision.as_info())
        return control.numpy().astype(self.env.action_space.dtype)

    def reset(self, **kwargs):
        """Reset the environment (and the shield's memory of the last external state)."""
        if self.shield is not None:
            self.shield.reset()
        obs, info = self.env.reset(**kwargs)
        return self._observed(obs, False), info

    @property
    def diagnostics(self) -> dict[str, Any]:
        """ATACOM's (and the shield's) diagnostics of the last :meth:`action`, as ``step`` adds them to ``info``."""
        return dict(self._last)

    def step(self, action: np.ndarray):
        """Step the environment with the safe control; ATACOM's diagnostics go into ``info``."""
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        return self._observed(obs, self._last.get("shield_backup", False)), reward, terminated, truncated, \
            {**info, **self._last}

    def _observed(self, obs: np.ndarray, backup: bool) -> np.ndarray:
        """``obs``, with ``shield_observation`` followed by the intervention flag ``backup``."""
        if not self.shield_observation:
            return obs
        return np.append(obs, np.float32(backup)).astype(self.observation_space.dtype)
