"""ATACOM over a vector environment: one batched ATACOM call per step for all N environments.

``ATACOMWrapper(gym.make_vec("redsdf/Table-v0", num_envs=N), **atacom_settings("table"))``
returns a :class:`VectorATACOMWrapper` (``ATACOMWrapper.__new__`` dispatches on a
:class:`gymnasium.vector.VectorEnv`). It reads the batched :class:`~redsdf.wrappers.SafeTask`
members of the vector environment (``state`` ``(N, S)``, ``external_state`` ``(N, Z)``; see
:func:`~redsdf.wrappers.task.safe_vector_task`), builds ATACOM as the single wrapper does
(:func:`~redsdf.wrappers.atacom.build_atacom`) and maps the agents' actions ``(N, U)`` in
``[-1, 1]`` to safe controls with the single wrapper's own :func:`~redsdf.wrappers.atacom.safe_controls`,
whose ATACOM call is batched already: environment ``i`` gets the control the single wrapper gives
at the same state and action. A separate class rather than a mode of ``ATACOMWrapper``, because
gymnasium's single and vector wrappers have different bases (``Wrapper`` / ``VectorWrapper``)
and spaces (``action_space`` / ``single_action_space``).

The backup shield plans for one environment at a time and is not offered here.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector.utils import batch_space

from redsdf.constraints import ATACOM, Constraint
from redsdf.envs.vector import _masked
from redsdf.errors import RedsdfError
from redsdf.wrappers.atacom import _row_members, build_atacom, safe_controls
from redsdf.wrappers.task import safe_vector_task


class VectorATACOMWrapper(gym.vector.VectorActionWrapper):
    """Map the N agents' actions ``(N, U)`` in ``[-1, 1]`` to safe controls with one batched ATACOM call.

    ``step``'s info gains the single wrapper's ATACOM keys as ``(N,)`` arrays (each with its
    all-True ``_key`` mask): ``atacom_bounds_violated``, ``atacom_scale``,
    ``atacom_max_violation``, ``atacom_worst``; ``info["final_info"]`` gains them for the
    environments whose episode ended in the step (masked as the task's own final keys).

    Args:
        env: a vector environment with the batched :class:`~redsdf.wrappers.SafeTask` members.
        atacom, action_scale, dtype, extra_constraints, atacom_kwargs: as :class:`~redsdf.wrappers.ATACOMWrapper`.
        shield: must be ``None``.

    Raises:
        RedsdfError: a shield, or an environment without the batched members (e.g. a
            ``SyncVectorEnv``: use the native vector task of ``gym.make_vec``).
    """

    def __init__(self, env: gym.vector.VectorEnv, atacom: ATACOM | None = None, action_scale: float = 1.0,
                 dtype: torch.dtype = torch.float64, shield: Any = None,
                 extra_constraints: Mapping[str, Constraint] | None = None, **atacom_kwargs: Any):
        if shield is not None:
            raise RedsdfError("the BackupShield does not run on vector environments: wrap single environments "
                              "(gym.make) to use a shield, or drop it (HRI: atacom_settings('hri', shield=False))")
        super().__init__(env)
        self.task = safe_vector_task(env)
        self.atacom = build_atacom(self.task, env.single_action_space, atacom, extra_constraints, atacom_kwargs)
        self.action_scale = float(action_scale)
        self.dtype = dtype
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.atacom.action_dim,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, env.num_envs)
        self._row_names = _row_members(self.atacom)
        self._last: dict[str, np.ndarray] = {}

    def actions(self, actions: np.ndarray) -> np.ndarray:
        """Safe controls ``(N, U)`` for the agents' actions ``(N, U)`` at the environments' current states."""
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise RedsdfError(f"actions must have shape {self.action_space.shape} (one row per environment), "
                              f"got {actions.shape}")
        u, self._last = safe_controls(self.atacom, self.task, actions, self.action_scale, self.dtype, self._row_names)
        return u.numpy().astype(self.env.single_action_space.dtype)

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """ATACOM's diagnostics ``(N,)`` of the last :meth:`actions`, as ``step`` adds them to ``info``."""
        return dict(self._last)

    def step(self, actions: np.ndarray):
        """Step all environments with their safe controls; ATACOM's diagnostics go into ``info`` and, for the
        environments whose episode ended, into ``info["final_info"]`` too (they describe its last step)."""
        obs, reward, terminated, truncated, info = self.env.step(self.actions(actions))
        for key, value in self._last.items():
            info[key], info[f"_{key}"] = value, np.ones(self.num_envs, dtype=bool)
        if "final_info" in info:
            done = info["_final_info"]
            for key, value in self._last.items():
                info["final_info"][key], info["final_info"][f"_{key}"] = _masked(value, done), done.copy()
        return obs, reward, terminated, truncated, info
