"""Gymnasium wrapper: the agent acts in ATACOM's safe action space (e.g. for SB3 agents).

The wrapped environment (its ``unwrapped``) exposes:

* ``state``: the current state ``(S,)`` (NumPy array or tensor) that the constraints and the
  dynamics use;
* ``constraints``: a :class:`~redsdf.constraints.Constraint` (or list), ``k < 0`` safe;
* ``dynamics``: a :class:`~redsdf.constraints.ControlAffine` whose control is the
  environment's action;
* optionally ``equality_constraints``, and ``external_state`` / ``external_velocity``
  ``(Z,)`` for constraints that depend on a moving object.

The agent's action space is ``Box(-1, 1, (U,))``; its action times ``action_scale`` is the
tangent action ``a``. Symmetric finite bounds of the environment's action space become
ATACOM's control limits, so only the tangent part is scaled to meet them. A
:class:`~redsdf.constraints.shield.BackupShield` may check each control against the coming
motion of a moving obstacle and replace it by a backup.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from redsdf.constraints.atacom import ATACOM
from redsdf.constraints.shield import BackupShield
from redsdf.errors import RedsdfError


class ATACOMWrapper(gym.ActionWrapper):
    """Map agent actions in ``[-1, 1]^U`` to safe controls with ATACOM.

    ``step``'s info gains ``"atacom_bounds_violated"`` (bool: the safety terms alone exceed the
    control limits), ``"atacom_scale"`` (the factor on the tangent part) and
    ``"atacom_max_violation"`` (largest ``k + μ``, 0 on the manifold), and with a shield
    ``"shield_backup"`` (bool: the shield sent its backup instead of ATACOM's control).

    Args:
        env: the environment, exposing the attributes listed in the module docstring.
        atacom: a ready :class:`ATACOM`; if ``None`` one is built from the environment's
            constraints and dynamics with ``atacom_kwargs``.
        action_scale: tangent speed for an agent action of norm 1 (control units).
        dtype: torch dtype of the computation.
        shield: a :class:`~redsdf.constraints.shield.BackupShield` over ATACOM's control (it
            needs finite control limits), or ``None``.
    """

    def __init__(self, env: gym.Env, atacom: ATACOM | None = None, action_scale: float = 1.0,
                 dtype: torch.dtype = torch.float64, shield: BackupShield | None = None, **atacom_kwargs: Any):
        super().__init__(env)
        base = env.unwrapped
        for name in ("state", "constraints", "dynamics"):
            if not hasattr(base, name):
                raise RedsdfError(
                    f"ATACOMWrapper needs env.unwrapped.{name}: expose the state, constraints and dynamics"
                )
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or space.shape != (base.dynamics.control_dim,):
            raise RedsdfError(
                f"the environment's action space must be a Box of shape ({base.dynamics.control_dim},) "
                "holding the dynamics' control"
            )
        if atacom is None:
            atacom_kwargs.setdefault("equality", getattr(base, "equality_constraints", None))
            if "control_limits" not in atacom_kwargs and np.isfinite(space.high).all():
                if not np.allclose(space.low, -space.high):
                    raise RedsdfError("ATACOMWrapper needs symmetric control bounds: pass control_limits yourself")
                atacom_kwargs["control_limits"] = torch.as_tensor(space.high, dtype=torch.float64)
            atacom = ATACOM(base.constraints, base.dynamics, **atacom_kwargs)
        if shield is not None and not np.isfinite(space.high).all():
            raise RedsdfError("a BackupShield samples its backups within the control limits: give the "
                              "environment a finite action space")
        self.atacom = atacom
        self.shield = shield
        self.action_scale = float(action_scale)
        self.dtype = dtype
        self.action_space = gym.spaces.Box(-1.0, 1.0, (atacom.action_dim,), dtype=np.float32)
        self._last: dict[str, Any] = {}

    def _tensor(self, value: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(value, dtype=np.float64)).to(self.dtype).reshape(1, -1)

    def action(self, action: np.ndarray) -> np.ndarray:
        """Safe control for the agent's action ``(U,)`` at the environment's current state."""
        base = self.env.unwrapped
        a = self._tensor(np.clip(action, -1.0, 1.0)) * self.action_scale
        z = getattr(base, "external_state", None)
        z_dot = getattr(base, "external_velocity", None)
        with torch.no_grad():
            u, info = self.atacom.control(
                self._tensor(base.state), a,
                None if z is None else self._tensor(z), None if z_dot is None else self._tensor(z_dot),
            )
        self._last = {
            "atacom_bounds_violated": bool(info.bounds_violated[0]),
            "atacom_scale": float(info.scale[0]),
            "atacom_max_violation": float(info.violation.max()),
        }
        control = u[0]
        if self.shield is not None:
            control, self._last["shield_backup"] = self.shield(
                self.env, control, torch.as_tensor(self.env.action_space.high, dtype=torch.float64))
        return control.numpy().astype(self.env.action_space.dtype)

    def reset(self, **kwargs):
        """Reset the environment (and the shield's memory of the last external state)."""
        if self.shield is not None:
            self.shield.reset()
        return self.env.reset(**kwargs)

    @property
    def diagnostics(self) -> dict[str, Any]:
        """ATACOM's (and the shield's) diagnostics of the last :meth:`action`, as ``step`` adds them to ``info``."""
        return dict(self._last)

    def step(self, action: np.ndarray):
        """Step the environment with the safe control; ATACOM's diagnostics go into ``info``."""
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        return obs, reward, terminated, truncated, {**info, **self._last}
