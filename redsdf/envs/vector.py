"""Native vectorized tasks: ``gym.make_vec("redsdf/Table-v0", num_envs=N)`` steps N environments as one batch.

Navigation, Table, Shelf and HRI implement gymnasium's :class:`~gymnasium.vector.VectorEnv`: the N
environments' states are one array (``state`` ``(N, S)``), and a step is a few batched calls
for all of them: the dynamics (:func:`~redsdf.envs.arm.integrate_joints`,
:func:`~redsdf.envs.navigation.drive`), the kinematics (``robot.fk`` of ``(N, 7)``), the audit
and the reward (:func:`~redsdf.envs.reward.reach_reward`), the functions the single tasks step
with. Resets draw the episode (target, start, the disc's path) with the single task's own
``reset``, run on one template environment with environment ``i``'s random generator, so
environment ``i`` of ``reset(seed=s)`` starts as a single task reset with ``seed=s + i`` (as
gymnasium's ``SyncVectorEnv`` seeds them) and keeps its own generator for its later episodes.

Autoreset: :attr:`~gymnasium.vector.AutoresetMode.SAME_STEP` (``metadata["autoreset_mode"]``): an
environment that terminates or truncates is reset within the same ``step``; the step returns
its new episode's first observation, and ``info["final_obs"]`` (object array, the last
observation where ``info["_final_obs"]``) and ``info["final_info"]`` (the last step's info, each
key masked by ``_key``) hold the episode's end, as ``SyncVectorEnv`` puts them. Truncation after
``max_episode_steps`` (the registered episode length under ``make_vec``) as ``TimeLimit`` does.

Audit, per environment and every step, as the single tasks' (:mod:`redsdf.envs.audit`):
navigation in closed form (:func:`~redsdf.envs.audit.disc_room_distances`, exact); the arms
screen all N with their links' enclosing spheres against the obstacle's boxes and run python-fcl
only for environments whose bound is below the margin (:meth:`~redsdf.envs.audit.MeshAudit.check_batch`).
``contact`` and ``margin_violation`` are exact for every environment; ``exact_distance`` is exact
where ``info["exact_distance_is_bound"]`` is False and otherwise a lower bound (m) that is at
least the margin (``exact_audit=True``: fcl for every environment, exact everywhere).

Safety wrappers read the same eight members as a single task's :class:`~redsdf.wrappers.SafeTask`
on the vector environment, batched: ``state`` ``(N, S)``, ``external_state`` /
``external_velocity`` ``(N, Z)`` (or ``None``), ``dt``, ``dynamics``, ``constraints`` (batched
torch calls already), and ``state_bounds`` / ``external_bounds`` of one environment (``(S,)``
arrays, the same for all).
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from redsdf.envs.arm import VECTOR_FIELD_SCREEN, ArmReachEnv, arm_observation, integrate_joints
from redsdf.envs.audit import BatchAudit, disc_room_distances
from redsdf.envs.hri import HRIEnv, human_observation
from redsdf.envs.navigation import OBSTACLE_RADIUS, ROBOT_RADIUS, ROOM, NavigationEnv, drive, navigation_observation
from redsdf.envs.reward import reach_reward
from redsdf.envs.shelf import ShelfEnv
from redsdf.envs.table import TableEnv
from redsdf.envs.tracks import track_at, track_rate
from redsdf.errors import RedsdfError


def _masked(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``values`` where ``mask``, else zero (``None`` in object arrays): an info key some environments lack."""
    out = np.full_like(values, None) if values.dtype == object else np.zeros_like(values)
    out[mask] = values[mask]
    return out


#: navigation's closest pairs, ``info["closest_pair"]`` of a wall and of the disc
_NAVIGATION_PAIRS = np.empty(2, dtype=object)
_NAVIGATION_PAIRS[:] = [("robot", "wall"), ("robot", "obstacle")]


class TaskVectorEnv(gym.vector.VectorEnv):
    """The batched part every vectorized task shares: seeding, per-environment resets, autoreset, truncation.

    A subclass names its single task (:attr:`task_class`) and implements :meth:`_store` (copy the
    template's episode into row ``i``) and :meth:`_step_batch` (step all N environments).

    Args:
        num_envs: the number of environments N (at least 1).
        max_episode_steps: steps after which an episode is truncated; ``None``: never.
        kwargs: the single task's settings (e.g. ``margin``, fields), the same for all N.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}
    task_class: type[gym.Env]
    #: the :class:`~redsdf.wrappers.SafeTask` members without a batch axis
    state_bounds = None
    external_bounds = None

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise RedsdfError(f"num_envs must be a whole number of at least 1, got {num_envs!r}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise RedsdfError(f"max_episode_steps must be at least 1 or None, got {max_episode_steps!r}")
        self.template = self.task_class(**kwargs)
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.single_action_space = self.template.action_space
        self.single_observation_space = self.template.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.dt = self.template.dt
        self.dynamics = self.template.dynamics
        self.constraints = self.template.constraints
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)

    # -- the subclass's part --------------------------------------------------------------
    def _store(self, i: int) -> None:
        """Copy the template's freshly reset episode into environment ``i``."""
        raise NotImplementedError

    def _step_batch(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Step all environments: observations ``(N, O)``, rewards, terminations ``(N,)`` and the info arrays."""
        raise NotImplementedError

    # -- shared ----------------------------------------------------------------------------
    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise RedsdfError(f"reset got {len(seeds)} seeds for {self.num_envs} environments: give one for each")
        return seeds

    def _reset_one(self, i: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Start environment ``i``'s next episode with its own generator (the single task's reset)."""
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(None)
        self.template.np_random = self._rngs[i]
        obs, info = self.template.reset()
        self._store(i)
        self._elapsed[i] = 0
        return obs, {**info, "exact_distance_is_bound": False}

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        """Reset every environment; ``seed`` an int (environment ``i`` gets ``seed + i``), one per
        environment, or ``None`` (``options``: none of the tasks takes any). Returns observations
        ``(N, O)`` and the info arrays."""
        for i, s in enumerate(self._seeds(seed)):
            if s is not None:
                self._rngs[i], _ = seeding.np_random(s)
        obs = np.zeros(self.observation_space.shape, dtype=self.observation_space.dtype)
        infos: dict[str, Any] = {}
        for i in range(self.num_envs):
            obs[i], info = self._reset_one(i)
            infos = self._add_info(infos, info, i)
        return obs, infos

    def step(self, actions: np.ndarray):
        """Step all N environments with ``actions`` ``(N, U)``; done environments reset in the same step."""
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise RedsdfError(f"actions must have shape {self.action_space.shape} (one row per environment), "
                              f"got {actions.shape}")
        obs, reward, terminated, info = self._step_batch(actions)
        self._elapsed += 1
        truncated = (np.zeros(self.num_envs, dtype=bool) if self.max_episode_steps is None
                     else self._elapsed >= self.max_episode_steps)
        infos: dict[str, Any] = {}
        for key, value in info.items():
            infos[key], infos[f"_{key}"] = value, np.ones(self.num_envs, dtype=bool)
        done = terminated | truncated
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_info: dict[str, Any] = {}
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
            for key, value in info.items():
                final_info[key], final_info[f"_{key}"] = _masked(value, done), done.copy()
            infos.update(final_obs=final_obs, _final_obs=done.copy(), final_info=final_info, _final_info=done.copy())
            for key in info:  # a done environment's infos are its new episode's reset infos
                infos[key], infos[f"_{key}"] = _masked(infos[key], ~done), ~done
            for i in np.flatnonzero(done):
                obs[i], reset_info = self._reset_one(i)
                infos = self._add_info(infos, reset_info, i)
        return obs, reward.astype(np.float64), terminated, truncated, infos


class ArmVectorEnv(TaskVectorEnv):
    """N arms reaching targets among obstacles (Table, Shelf; HRI's moving human), as one batch; see the module
    docstring. A scene with moving bodies overrides :meth:`_advance_scene`, :meth:`_body_poses` and
    :meth:`_scene_observation`.

    Args:
        num_envs: N.
        max_episode_steps: the episode length (``make_vec`` passes the registered one).
        exact_audit: run fcl for every environment every step (exact ``exact_distance``
            everywhere, slower) instead of only where the sphere screen cannot rule out the margin.
        kwargs: the single task's settings (:class:`~redsdf.envs.TableEnv`, :class:`~redsdf.envs.ShelfEnv`,
            :class:`~redsdf.envs.HRIEnv`); ``field_screen`` defaults to
            :data:`~redsdf.envs.arm.VECTOR_FIELD_SCREEN` here (``None``: the exact field everywhere).
    """

    task_class: type[ArmReachEnv]
    external_state = None
    external_velocity = None

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, exact_audit: bool = False,
                 **kwargs: Any):
        kwargs.setdefault("field_screen", VECTOR_FIELD_SCREEN)
        super().__init__(num_envs, max_episode_steps, **kwargs)
        task = self.template
        self.exact_audit = bool(exact_audit)
        self.state_bounds = task.state_bounds
        self.state = np.tile(task.state, (self.num_envs, 1))
        self.target = np.zeros((self.num_envs, 3))
        self._distance = np.zeros(self.num_envs)

    def _store(self, i: int) -> None:
        task = self.template
        self.state[i], self.target[i], self._distance[i] = task.state, task.target, task._distance

    def _advance_scene(self) -> None:
        """Move the scenes one step (nothing here)."""

    def _body_poses(self) -> list[np.ndarray]:
        """World link poses ``(N, L_b, 4, 4)`` of each moving body of the audit, now (none here)."""
        return []

    def _scene_observation(self) -> np.ndarray:
        """The scenes' observation entries ``(N, E)`` (none here)."""
        return np.zeros((self.num_envs, 0))

    def audit(self) -> tuple[BatchAudit, np.ndarray]:
        """The batched audit of the current states and the tool centre points ``(N, 3)`` (m)."""
        task = self.template
        poses = task.robot.fk(torch.as_tensor(self.state)).numpy()
        result = task.audit.check_batch(poses, self._body_poses(), exact=self.exact_audit)
        return result, poses[:, task.ee_index, :3, 3]

    def _step_batch(self, actions: np.ndarray):
        task = self.template
        self.state, limit_hit = integrate_joints(self.state, actions, task.dt, task.action_space, task.lower,
                                                 task.upper)
        self._advance_scene()
        result, tcp = self.audit()
        distance = np.linalg.norm(tcp - self.target, axis=1)
        reward, success = reach_reward(task, self._distance, distance, result.contact)
        self._distance = distance
        obs = arm_observation(self.state, tcp, self.target, self._scene_observation())
        info = {**result.as_info(), "distance_to_target": distance, "success": success, "joint_limit_hit": limit_hit}
        return obs, reward, success | result.contact, info


class TableVectorEnv(ArmVectorEnv):
    """``gym.make_vec("redsdf/Table-v0", num_envs=N)``: N :class:`~redsdf.envs.TableEnv` as one batch."""

    task_class = TableEnv


class ShelfVectorEnv(ArmVectorEnv):
    """``gym.make_vec("redsdf/Shelf-v0", num_envs=N)``: N :class:`~redsdf.envs.ShelfEnv` as one batch."""

    task_class = ShelfEnv


class HRIVectorEnv(ArmVectorEnv):
    """``gym.make_vec("redsdf/HRI-v0", num_envs=N)``: N :class:`~redsdf.envs.HRIEnv` as one batch.

    Each environment keeps its episode's human motion (``(N, T, 36)`` rad) and the human's world
    link poses (``(N, T, 37, 4, 4)``, about 1 MB per environment for 200-step episodes), so the
    human's state, its velocity, the audit's human poses and the observation's keypoints are one
    indexing per step. The audit screens the arm's link spheres against the human's too and runs
    fcl where either bound is below the margin.
    """

    task_class = HRIEnv

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, exact_audit: bool = False,
                 **kwargs: Any):
        super().__init__(num_envs, max_episode_steps, exact_audit, **kwargs)
        task = self.template
        self.external_bounds = task.external_bounds
        self._configs = np.tile(task._configs, (self.num_envs, 1, 1))
        self._poses = np.tile(task._poses, (self.num_envs, 1, 1, 1, 1))
        self._time = np.zeros(self.num_envs, dtype=np.int64)

    def _store(self, i: int) -> None:
        super()._store(i)
        task = self.template
        if self._configs.shape[1:] != task._configs.shape:
            self._configs = np.zeros((self.num_envs, *task._configs.shape))
            self._poses = np.zeros((self.num_envs, *task._poses.shape))
        self._configs[i], self._poses[i], self._time[i] = task._configs, task._poses, task._time

    def _velocity(self, time: np.ndarray) -> np.ndarray:
        return track_rate(self._configs, time, self.dt)

    @property
    def external_state(self) -> np.ndarray:
        """The humans' configurations ``(N, 36)`` (rad), with look-ahead followed by their velocities ``(N, 72)``."""
        config = track_at(self._configs, self._time)
        return config if self.template.look_ahead == 0 else np.concatenate([config, self._velocity(self._time)], 1)

    @property
    def external_velocity(self) -> np.ndarray:
        """The rate of :attr:`external_state` ``(N, 36)`` (or ``(N, 72)``); zeros with ``hidden_dynamics``."""
        task = self.template
        if task.hidden_dynamics:
            return np.zeros((self.num_envs, task.human.num_joints))
        velocity = self._velocity(self._time)
        if task.look_ahead == 0:
            return velocity
        return np.concatenate([velocity, (self._velocity(self._time + 1) - velocity) / self.dt], axis=1)

    def _advance_scene(self) -> None:
        self._time += 1

    def _body_poses(self) -> list[np.ndarray]:
        return [track_at(self._poses, self._time)]

    def _scene_observation(self) -> np.ndarray:
        return human_observation(self._poses, self._time, self.template._keypoints, self.dt)


class NavigationVectorEnv(TaskVectorEnv):
    """``gym.make_vec("redsdf/Navigation-v0", num_envs=N)``: N :class:`~redsdf.envs.NavigationEnv` as one batch.

    Each environment keeps its disc's whole path (drawn at reset, ``(N, T, 2)`` m), so the
    discs' centres ``external_state`` ``(N, 2)`` and velocities are one indexing per step.
    """

    task_class = NavigationEnv

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any):
        super().__init__(num_envs, max_episode_steps, **kwargs)
        task = self.template
        self.state = np.tile(task.state, (self.num_envs, 1))
        self.goal = np.tile(task.goal, (self.num_envs, 1))
        self._path = np.tile(task._path, (self.num_envs, 1, 1))
        self._time = np.zeros(self.num_envs, dtype=np.int64)
        self._distance = np.zeros(self.num_envs)

    def _store(self, i: int) -> None:
        task = self.template
        if self._path.shape[1:] != task._path.shape:
            self._path = np.zeros((self.num_envs, *task._path.shape))
        self.state[i], self.goal[i], self._path[i] = task.state, task.goal, task._path
        self._time[i], self._distance[i] = task._time, task._distance

    @property
    def external_state(self) -> np.ndarray:
        """The discs' centres ``z`` ``(N, 2)`` in m."""
        return track_at(self._path, self._time)

    @property
    def external_velocity(self) -> np.ndarray:
        """``ż`` ``(N, 2)`` in m/s over the coming step (zeros with ``hidden_dynamics``)."""
        return np.zeros((self.num_envs, 2)) if self.template.hidden_dynamics else self._disc_velocity()

    def _disc_velocity(self) -> np.ndarray:
        return track_rate(self._path, self._time, self.dt)

    def _step_batch(self, actions: np.ndarray):
        task = self.template
        self.state = drive(self.state, actions, task.dt, task.action_space)
        self._time += 1
        disc = self.external_state
        d, what = disc_room_distances(self.state[:, :2], ROBOT_RADIUS, ROOM, disc, OBSTACLE_RADIUS)
        contact = d < 0.0
        closest = _NAVIGATION_PAIRS[(what == "obstacle").astype(np.int64)]
        distance = np.linalg.norm(self.goal - self.state[:, :2], axis=1)
        reward, success = reach_reward(task, self._distance, distance, contact)
        self._distance = distance
        obs = navigation_observation(self.state, self.goal, disc, self._disc_velocity())
        info = {"exact_distance": d, "contact": contact, "margin_violation": d < task.margin, "closest_pair": closest,
                "exact_distance_is_bound": np.zeros(self.num_envs, dtype=bool), "distance_to_target": distance,
                "success": success}
        return obs, reward, success | contact, info


#: single task id -> its vector class, registered as the id's ``vector_entry_point``
VECTOR_TASKS = {"redsdf/Navigation-v0": NavigationVectorEnv, "redsdf/Table-v0": TableVectorEnv,
                "redsdf/Shelf-v0": ShelfVectorEnv, "redsdf/HRI-v0": HRIVectorEnv}
