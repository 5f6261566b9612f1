"""Gymnasium wrapper: the agent acts through a shared control template (seed 002, Fig. 4).

The wrapped task implements :class:`SCTTask` on its ``env.unwrapped``: ``dt``, the measured
``tool_pose`` ``(4, 4)`` and ``tool_force`` ``(3,)`` in the task frame, its obstacle
``sct_fields`` and a tool-twist action space ``Box(-high, high, (6,))`` (``[v m/s, ω rad/s]``,
task frame, ω about the tool origin); ``step``'s info carries ``"terminal_reward"`` (r_T).

Each step the wrapper reads the tool pose ``H_t``, computes the desired pose
``H' = project_q(displace(H_t, map_q(a_t)))`` with the current phase ``q``, and sends the twist
``[(p' - p) / dt, rotvec(R' R_tᵀ) / dt]`` that reaches it in one period, which the task's
Cartesian controller tracks. After the step it advances the FSM from the *measured* pose and
computes the reward (sparse ``r_T - aᵀa``, or the SCT-shaped eq. 7 from ``r_T``, the agent's
input, the transition distance and ``tool_force``; see :mod:`redsdf.sct.template`). Every step
starts from the measured pose, so tracking errors and contacts (a peg that cannot go deeper) do
not accumulate into a runaway reference; a task that starts outside the first phase's
constraints is brought onto them over the first steps, at the action space's speed.

**Stacking with ATACOMWrapper (joint limits): not supported, by design.** ATACOM needs a
control-affine system ``ṡ = f(s) + G(s) u`` whose control ``u`` is what the wrapped environment
steps with. Outside the SCT (``ATACOMWrapper(SCTWrapper(env))``) that control would be the
template's input, whose effect on the joints passes through the projections (clips, Newton
steps on a field) and the controller's IK: not control-affine. Inside
(``SCTWrapper(ATACOMWrapper(env))``) ATACOM's action is a coordinate of its tangent space, not a
twist, so the SCT's twist would be misread. Joint limits belong one level lower, at the joint
velocities inside the task's Cartesian controller (its damped least-squares IK maps the twist
to ``q̇``, where joint limits are a plain ATACOM or clamp on ``q̇``): the SCT stays the outer,
task-space layer and the task keeps the joint space safe. The wrapper refuses an
:class:`~redsdf.wrappers.ATACOMWrapper` inside it.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from redsdf.errors import RedsdfError
from redsdf.sct import SharedControlTemplate, builtin_template
from redsdf.sct.se3 import as_pose, displacement
from redsdf.wrappers.atacom import ATACOMWrapper

REWARDS = ("sparse", "shaped")
#: relative shortening of a twist not reported as clipping: float32 action bounds (e.g. 0.02 m/s)
#: lie a few 1e-9 below the float64 speeds a template commands
CLIP_TOLERANCE = 1e-6


@runtime_checkable
class SCTTask(Protocol):
    """What a task exposes for :class:`SCTWrapper` (on its ``env.unwrapped``).

    Attributes:
        dt: the control period (s).
        tool_pose: ``(4, 4)`` float64: the controlled frame's pose in the task frame.
        tool_force: ``(3,)`` float64: the contact force (N) on the tool, task frame; zeros if none.
        sct_fields: ``{name: DistanceField}`` obstacle fields in the task frame, for keep-outs by name.
    """

    dt: float
    tool_pose: np.ndarray
    tool_force: np.ndarray
    sct_fields: dict


SCT_MEMBERS = ("dt", "tool_pose", "tool_force", "sct_fields")


def sct_task(env: gym.Env) -> SCTTask:
    """``env.unwrapped``, checked to implement :class:`SCTTask` with a 6-D twist action space."""
    base = env.unwrapped
    missing = [m for m in SCT_MEMBERS if not hasattr(base, m)]
    if missing:
        raise RedsdfError(f"{type(base).__name__} does not implement redsdf.wrappers.SCTTask: it lacks "
                          f"{', '.join(missing)} (see the SCT task protocol in redsdf.wrappers.sct)")
    space = env.action_space
    if not isinstance(space, gym.spaces.Box) or space.shape != (6,):
        raise RedsdfError(f"SCTWrapper needs the tool twist Box(-high, high, (6,)) as the action space, got {space}")
    if not (math.isfinite(float(base.dt)) and base.dt > 0):
        raise RedsdfError(f"{type(base).__name__}.dt must be a positive period in seconds, got {base.dt!r}")
    return base


def fit_twist(twist: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, bool]:
    """``twist`` ``(6,)`` scaled down (direction kept) into ``[low, high]``, and whether it had to be.

    Scaling keeps the commanded motion on the segment towards the desired pose, which stays in
    a convex constraint set (cuboid, cone) that holds both ends; ``low < 0 < high`` per axis.
    """
    scale = 1.0
    for v, lo, hi in zip(twist.tolist(), low.tolist(), high.tolist()):
        if v > hi:
            scale = min(scale, hi / v)
        elif v < lo:
            scale = min(scale, lo / v)
    return twist * scale, scale < 1.0 - CLIP_TOLERANCE


class SCTWrapper(gym.Wrapper):
    """Let the agent act in a template's n-D input space ``Box(-1, 1, (n,))`` on a tool-twist task.

    The observation is the environment's (a 1-D Box) followed by a one-hot ``(P,)`` of the
    current phase in the template's phase order (``phase_observation=False`` leaves it out):
    the policy needs the phase because the same input means different motions in different
    phases. ``reset`` and ``step``'s info gain ``"sct_phase"`` (the phase name after the step's
    transition), ``"sct_distance"`` (that phase's transition distance at the measured pose),
    ``"sct_complete"`` (the final phase's distance is below its threshold), ``"sct_clipped"``
    (the twist was scaled down to fit the action space) and ``"env_reward"`` (the task's own
    reward, which the wrapper replaces).

    Args:
        env: the environment; its ``unwrapped`` implements :class:`SCTTask`.
        template: a :class:`~redsdf.sct.SharedControlTemplate` or a built-in's name (``"pour"``,
            ``"insert"``); its keep-outs by name are resolved in the task's ``sct_fields``.
        reward: ``"sparse"`` (``r_T - aᵀa``) or ``"shaped"`` (the SCT-shaped eq. 7).
        phase_observation: append the phase one-hot to the observation.
    """

    def __init__(self, env: gym.Env, template: SharedControlTemplate | str, reward: str = "sparse",
                 phase_observation: bool = True):
        super().__init__(env)
        inner = env
        while isinstance(inner, gym.Wrapper):
            if isinstance(inner, ATACOMWrapper):
                raise RedsdfError("SCTWrapper cannot wrap an ATACOMWrapper (its action is not a twist): keep joint "
                                  "limits in the task's Cartesian controller (see redsdf.wrappers.sct)")
            inner = inner.env
        base = sct_task(env)
        if isinstance(template, str):
            template = builtin_template(template)
        if not isinstance(template, SharedControlTemplate):
            raise RedsdfError(f"template must be a SharedControlTemplate or a built-in's name, got "
                              f"{type(template).__name__}")
        if reward not in REWARDS:
            raise RedsdfError(f"reward must be one of {list(REWARDS)}, got {reward!r}")
        for i, p in enumerate(template.phases):
            if p.mapping.dt is not None and not math.isclose(p.mapping.dt, base.dt):
                raise RedsdfError(f"phases[{i}].mapping.dt = {p.mapping.dt} differs from the environment's dt "
                                  f"{base.dt}: set it to None to use the environment's")
        self.task = base
        self.template = template.resolve(base.sct_fields)
        self.reward_kind = reward
        self.phase_observation = bool(phase_observation)
        self.phase = self.template.initial
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.template.dim,), dtype=np.float32)
        space = env.observation_space
        if self.phase_observation:
            if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
                raise RedsdfError(f"the phase one-hot joins a 1-D Box observation, got {space}: "
                                  "pass phase_observation=False")
            n = len(self.template.phases)
            self.observation_space = gym.spaces.Box(np.concatenate([space.low, np.zeros(n)]).astype(space.dtype),
                                                    np.concatenate([space.high, np.ones(n)]).astype(space.dtype),
                                                    dtype=space.dtype)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        if not self.phase_observation:
            return obs
        one_hot = np.zeros(len(self.template.phases), dtype=np.asarray(obs).dtype)
        one_hot[self.template.names.index(self.phase)] = 1.0
        return np.concatenate([obs, one_hot])

    def _pose(self) -> np.ndarray:
        return as_pose(self.task.tool_pose, "tool_pose")

    def _info(self, pose: np.ndarray) -> dict[str, Any]:
        return {"sct_phase": self.phase, "sct_distance": self.template.distance(self.phase, pose),
                "sct_complete": self.template.complete(self.phase, pose)}

    def reset(self, **kwargs):
        """Reset the environment and the FSM to the template's initial phase."""
        obs, info = self.env.reset(**kwargs)
        self.phase = self.template.initial
        return self._observe(obs), {**info, **self._info(self._pose())}

    def twist(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """The tool twist ``(6,)`` for the agent's input ``action`` ``(n,)`` at the current pose, and whether it
        was scaled down to fit the action space."""
        return self._twist_at(self._pose(), action)

    def _twist_at(self, pose: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool]:
        desired = self.template.step(self.phase, pose, action, self.task.dt)
        space = self.env.action_space
        return fit_twist(displacement(pose, desired) / self.task.dt, space.low.astype(np.float64),
                         space.high.astype(np.float64))

    def step(self, action: np.ndarray):
        """Step the task with the twist towards the template's desired pose; the reward is the chosen one."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        before = self._pose()
        twist, clipped = self._twist_at(before, a)
        obs, env_reward, terminated, truncated, info = self.env.step(twist.astype(self.env.action_space.dtype))
        if "terminal_reward" not in info:
            raise RedsdfError(f"{type(self.task).__name__}.step's info lacks 'terminal_reward' (r_T), which the "
                              "SCT task protocol requires")
        after = self._pose()
        r_terminal = float(info["terminal_reward"])
        if self.reward_kind == "sparse":
            reward = self.template.sparse_reward(r_terminal, a)
        else:
            reward = self.template.shaped_reward(r_terminal, self.phase, before, after, a, self.task.tool_force)
        self.phase = self.template.next_phase(self.phase, after)
        info = {**info, **self._info(after), "sct_clipped": clipped, "env_reward": float(env_reward)}
        return self._observe(obs), reward, terminated, truncated, info
