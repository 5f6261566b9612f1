"""Stable-Baselines3 over a gymnasium vector environment: SAC with ``n_envs = N`` on a native vector task.

:class:`SB3VectorEnv` presents a :class:`gymnasium.vector.VectorEnv` with same-step autoreset
(:mod:`redsdf.envs.vector`, also under :class:`~redsdf.wrappers.ATACOMWrapper`) as a
``stable_baselines3.common.vec_env.VecEnv``, so the N environments step as one batch under
SB3::

    from stable_baselines3 import SAC
    env = SB3VectorEnv(ATACOMWrapper(gym.make_vec("redsdf/Table-v0", num_envs=16), **atacom_settings("table")))
    SAC("MlpPolicy", env).learn(10_000)

Per step, SB3's list of infos holds each environment's keys of the vector info (where its
``_key`` mask is set); for an environment whose episode ended they are the last step's
(``info["final_info"]``), with SB3's ``"terminal_observation"`` (``info["final_obs"]``),
``"TimeLimit.truncated"`` (truncated and not terminated) and, as SB3's ``Monitor`` writes it,
``"episode"``: ``{"r": return, "l": length, "t": seconds since the adapter was made}``. The
observation returned is the new episode's first, as SB3 expects.

Stable-Baselines3 is imported here only (the ``rl`` extra).
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from redsdf.errors import RedsdfError


def _rows(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """A gymnasium vector info (arrays with ``_key`` masks) as one dict per environment."""
    rows: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = info.get(f"_{key}", np.ones(n, dtype=bool))
        for i in np.flatnonzero(mask):
            rows[i][key] = value[i]
    return rows


class SB3VectorEnv(VecEnv):
    """An SB3 ``VecEnv`` over a gymnasium vector environment with same-step autoreset.

    ``seed`` (SB3's: environment ``i`` gets ``seed + i``) goes to the next ``reset``;
    ``get_attr`` / ``env_method`` read and call the vector environment itself (one answer per
    index, the same object), ``set_attr`` sets it there.

    Args:
        env: a :class:`gymnasium.vector.VectorEnv` whose ``metadata["autoreset_mode"]`` is
            ``AutoresetMode.SAME_STEP`` (the native tasks of ``gym.make_vec``).

    Raises:
        RedsdfError: not a vector environment, or another autoreset mode.
    """

    def __init__(self, env: gym.vector.VectorEnv):
        if not isinstance(env, gym.vector.VectorEnv):
            raise RedsdfError(f"SB3VectorEnv takes a gymnasium VectorEnv, got {type(env).__name__}: "
                              "make one with gym.make_vec(ID, num_envs=N)")
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise RedsdfError(f"SB3VectorEnv needs same-step autoreset, the environment has {mode!r}: make it with "
                              "vector_kwargs={'autoreset_mode': AutoresetMode.SAME_STEP} or use a native vector task")
        self.env = env
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(env.num_envs)
        self._lengths = np.zeros(env.num_envs, dtype=np.int64)
        self._started = time.perf_counter()
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        """Reset every environment (with the seeds given to :meth:`seed`, if any) and return the observations."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.env.reset(seed=seeds)
        self.reset_infos = _rows(info, self.num_envs)
        self._returns[:], self._lengths[:] = 0.0, 0
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        """Step all environments: observations, rewards, dones ``(N,)`` and SB3's list of infos."""
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._returns += reward
        self._lengths += 1
        done = terminated | truncated
        infos = _rows(info, self.num_envs)
        if done.any():
            final = _rows(info["final_info"], self.num_envs)
            for i in np.flatnonzero(done):
                self.reset_infos[i] = infos[i]
                infos[i] = {**final[i], "terminal_observation": info["final_obs"][i],
                            "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                            "episode": {"r": float(self._returns[i]), "l": int(self._lengths[i]),
                                        "t": round(time.perf_counter() - self._started, 6)}}
            self._returns[done], self._lengths[done] = 0.0, 0
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self.env, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> Sequence[bool]:
        return [False for _ in self._get_indices(indices)]
