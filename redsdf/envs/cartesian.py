"""A robot arm whose held tool follows a commanded twist: damped least squares on the batched FK Jacobian.

The tool frame is fixed to one link (``tool_offset``, its pose in that link's frame); poses and
twists are expressed in a fixed task frame (``task_pose``, its pose in the world). A twist
``[v (3) m/s, ω (3) rad/s]`` is the velocity of the tool's origin and the tool's angular velocity,
both in task axes; held for a time T it takes the pose (p, R) to (p + v T, exp([ω]ₓ T) R)
(:func:`displaced`).

The controller (:meth:`CartesianArm.advance`, one period of ``control_dt``) computes the joint
velocities

    q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ [v, ω],

with J (6, Q) the tool frame's geometric Jacobian (:meth:`redsdf.kinematics.Robot.frame_jacobian`)
in task axes and λ the damping (m), which keeps q̇ bounded near singularities at the price of a
tracking error of about λ²/σ² of the commanded twist along a direction of singular value σ. With
a rest posture, ``k (I - J⁺J)(q_rest - q)`` is added: a motion in the Jacobian's null space, which
the tool does not feel, that keeps the 7-joint arm from drifting through its redundancy. When a
joint velocity exceeds its limit, q̇ is scaled down as a whole (the tool keeps its direction of
motion, slower); then ``q ← clip(q + control_dt q̇)`` into the joint limits (explicit Euler).

:meth:`CartesianArm.follow` holds a twist for a whole step of several periods at the cost of two
or three FK passes instead of one a period: the same damped least-squares step for the whole
step (T q̇, the pull included), then Gauss-Newton corrections (the same solve on the remaining
pose error, J at the configuration reached) until the tool is within ``tolerance`` of the
twist's end pose. This is where the controller goes as its period shrinks, without its explicit-
Euler drift (at 100 Hz a median 0.45 mm or mrad from the end pose over a 0.1 s step of random
actions on the pouring task). Where a pass does not halve the error (a singularity or a joint limit in the way:
the linearization does not hold over the step) or the step would exceed a joint's speed, the
step is run period by period by :meth:`advance` instead, so there the arm moves as the
controller moves it.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from redsdf.errors import RedsdfError
from redsdf.kinematics import Robot
from redsdf.sct.se3 import displacement

#: the longest step (of the 6-D pose error [m, rad]) of one :meth:`CartesianArm.solve` iteration
MAX_IK_STEP = 0.1
#: :meth:`CartesianArm.follow`'s default pose tolerance (m and rad) and its most FK passes a step
FOLLOW_TOLERANCE = 1e-4
FOLLOW_ITERATIONS = 4


def displaced(pose: np.ndarray, twist: np.ndarray, duration: float | np.ndarray) -> np.ndarray:
    """The poses (..., 4, 4) that ``pose`` (4, 4) reaches under the constant ``twist`` (6,) [v (m/s), ω (rad/s)],
    both in the axes of their common frame, after each ``duration`` (..., s): origin p + v T, rotation
    exp([ω]ₓ T) R (about the pose's origin)."""
    twist, durations = np.asarray(twist, dtype=np.float64), np.asarray(duration, dtype=np.float64)
    turn = Rotation.from_rotvec(durations.reshape(-1, 1) * twist[3:]).as_matrix().reshape(*durations.shape, 3, 3)
    moved = np.zeros((*durations.shape, 4, 4))
    moved[..., :3, :3] = turn @ pose[:3, :3]
    moved[..., :3, 3] = pose[:3, 3] + durations[..., None] * twist[:3]
    moved[..., 3, 3] = 1.0
    return moved


class CartesianArm:
    """An arm with a tool, driven in task-space twists.

    Args:
        robot: the arm (its world frame is the base pose's).
        link: the link that carries the tool (one of ``robot.link_names``).
        tool_offset: (4, 4) pose of the tool frame in the link's frame.
        task_pose: (4, 4) pose of the task frame in the world.
        control_dt: the controller's period (s) where :meth:`follow` falls back to :meth:`advance`.
        damping: λ (m) of the damped least squares.
        rest: (Q,) a posture (rad) the joints are pulled towards in the Jacobian's null space, which
            leaves the tool's twist as it is (keeps the redundant arm from drifting towards its
            joint limits over an episode); ``None``: no pull.
        rest_gain: the pull's rate (1/s).
    """

    def __init__(self, robot: Robot, link: str, tool_offset: np.ndarray, task_pose: np.ndarray,
                 control_dt: float = 0.01, damping: float = 0.01, rest: np.ndarray | None = None,
                 rest_gain: float = 1.0):
        if not control_dt > 0 or not damping > 0:
            raise RedsdfError(f"control_dt and damping must be positive, got {control_dt} and {damping}")
        self.robot = robot
        self.link = link
        self.tool_offset = np.asarray(tool_offset, dtype=np.float64)
        self.task_pose = np.asarray(task_pose, dtype=np.float64)
        self._task_inverse = np.linalg.inv(self.task_pose)
        self._to_task = np.kron(np.eye(2), self._task_inverse[:3, :3])  # (6, 6) world axes -> task axes
        self.control_dt = float(control_dt)
        self.damping = float(damping)
        lower, upper = robot.joint_limits
        self.lower, self.upper = lower.double().numpy(), upper.double().numpy()
        self.velocity_limits = robot.velocity_limits.double().numpy()
        self.rest = None if rest is None else np.asarray(rest, dtype=np.float64)
        self.rest_gain = float(rest_gain)
        self._recent: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _evaluate(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(world link poses (L, 4, 4), tool pose (4, 4) in the task frame, Jacobian (6, Q) in task axes)``
        at ``q`` (Q,) from one FK pass; the last few answers are kept, as the next calls usually ask
        again at the configuration the last one reached (the audit's placement, the next step's start)
        or at the step's start after :meth:`follow`'s Gauss-Newton passes (its fallback)."""
        key = np.asarray(q, dtype=np.float64).tobytes()
        if key not in self._recent:
            with torch.inference_mode():  # NumPy out: no autograd bookkeeping (a fifth of a pass' cost)
                links, pose, jacobian = self.robot.fk_and_frame_jacobian(torch.as_tensor(q, dtype=torch.float64),
                                                                         self.link, self.tool_offset)
            self._recent[key] = (links.numpy(), self._task_inverse @ pose.numpy(), self._to_task @ jacobian.numpy())
            if len(self._recent) > FOLLOW_ITERATIONS + 2:
                del self._recent[next(iter(self._recent))]
        return self._recent[key]

    def tool(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(pose (4, 4) of the tool in the task frame, Jacobian (6, Q) in task axes)`` at ``q`` (Q,)."""
        _, pose, jacobian = self._evaluate(q)
        return pose.copy(), jacobian.copy()

    def link_poses(self, q: np.ndarray) -> np.ndarray:
        """(L, 4, 4) world poses of the robot's links at ``q`` (Q,) (``robot.fk``), from the tool's FK pass."""
        return self._evaluate(q)[0].copy()

    def joint_velocity(self, jacobian: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """Damped least-squares joint velocities (Q,) for ``twist`` (6,) and ``jacobian`` (6, Q)."""
        gram = jacobian @ jacobian.T + self.damping ** 2 * np.eye(6)
        return jacobian.T @ np.linalg.solve(gram, twist)

    def null_space_pull(self, jacobian: np.ndarray, q: np.ndarray, gain: float) -> np.ndarray:
        """``gain (I - J⁺J)(rest - q)`` (Q,): towards :attr:`rest` without moving the tool (zeros without a rest)."""
        if self.rest is None:
            return np.zeros(len(q))
        return gain * (np.eye(len(q)) - np.linalg.pinv(jacobian) @ jacobian) @ (self.rest - q)

    def advance(self, q: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control period from ``q`` (Q,) under ``twist`` (6,), with the null-space pull towards
        :attr:`rest`: ``(next q (Q,) clipped into the joint limits, the tool's twist J q̇ (6,) over the
        period in task axes)``."""
        _, jacobian = self.tool(q)
        q_dot = self.joint_velocity(jacobian, np.asarray(twist, dtype=np.float64))
        q_dot += self.null_space_pull(jacobian, q, self.rest_gain)
        excess = np.max(np.abs(q_dot) / self.velocity_limits)
        q_dot = q_dot / excess if excess > 1.0 else q_dot
        return np.clip(q + self.control_dt * q_dot, self.lower, self.upper), jacobian @ q_dot

    def follow(self, q: np.ndarray, twist: np.ndarray, duration: float, iterations: int = FOLLOW_ITERATIONS,
               tolerance: float = FOLLOW_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
        """Hold ``twist`` (6,) for ``duration`` (s, a whole number of :attr:`control_dt`) from ``q`` (Q,),
        with the null-space pull towards :attr:`rest` (see the module docstring): one step and
        Gauss-Newton corrections to :func:`displaced`'s end pose, or :meth:`advance` period by
        period where those do not reach it within ``tolerance`` (m and rad) in ``iterations`` FK
        passes, each halving the error, within the joint limits and speeds.

        Returns:
            ``(next q (Q,) within the joint limits, the tool's mean twist (6,) over the step in task
            axes)``: the constant twist that takes the start pose to the one reached (``twist``
            itself, to ``tolerance`` / ``duration``, where the arm can follow it).
        """
        periods = round(duration / self.control_dt)
        if periods < 1 or abs(periods * self.control_dt - duration) > 1e-9 or iterations < 1:
            raise RedsdfError(f"follow needs a duration that is a positive multiple of control_dt {self.control_dt} s "
                              f"and positive iterations, got {duration} and {iterations}")
        start, jacobian = self.tool(q)
        twist = np.asarray(twist, dtype=np.float64)
        moved = self._converge(q, jacobian, twist, displaced(start, twist, duration), duration, iterations, tolerance)
        if moved is None:
            moved = q
            for _ in range(periods):
                moved = self.advance(moved, twist)[0]
        return moved, displacement(start, self.tool(moved)[0]) / duration

    def _converge(self, q: np.ndarray, jacobian: np.ndarray, twist: np.ndarray, target: np.ndarray,
                  duration: float, iterations: int, tolerance: float) -> np.ndarray | None:
        """:meth:`follow`'s Gauss-Newton path from ``q`` (Q,) with ``jacobian`` (6, Q) there towards the tool
        pose ``target`` (4, 4): the configuration (Q,) within ``tolerance`` of it, or ``None`` where a
        pass does not halve the error (a singularity or a joint limit in the way: the linearization
        does not hold over the step), none reaches it, or the motion exceeds a joint's speed."""
        step = duration * (self.joint_velocity(jacobian, twist) + self.null_space_pull(jacobian, q, self.rest_gain))
        moved, last = q, np.inf
        for _ in range(iterations):
            moved = np.clip(moved + step, self.lower, self.upper)
            pose, jacobian = self.tool(moved)
            error = displacement(pose, target)
            size = max(np.linalg.norm(error[:3]), np.linalg.norm(error[3:]))
            if size < tolerance:
                return moved if np.all(np.abs(moved - q) <= duration * self.velocity_limits) else None
            if size > 0.5 * last:
                return None
            last, step = size, self.joint_velocity(jacobian, error)
        return None

    def solve(self, target: np.ndarray, q: np.ndarray, iterations: int = 100,
              tolerance: float = 1e-6) -> tuple[np.ndarray, float]:
        """Inverse kinematics: damped Gauss-Newton steps from ``q`` (Q,) towards the tool pose ``target``
        (4, 4) in the task frame, within the joint limits, each also moving half-way towards
        :attr:`rest` in the Jacobian's null space. Returns ``(q, the remaining error)``, the error the
        larger of the position (m) and rotation (rad) error norms."""
        error = np.inf
        for _ in range(iterations):
            pose, jacobian = self.tool(q)
            twist = displacement(pose, target)
            error = max(np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:]))
            pull = self.null_space_pull(jacobian, q, 0.5)
            if error < tolerance and np.linalg.norm(pull) < tolerance:
                break
            twist *= min(1.0, MAX_IK_STEP / max(np.linalg.norm(twist), tolerance))  # short steps: no jumps
            q = np.clip(q + self.joint_velocity(jacobian, twist) + pull, self.lower, self.upper)
        else:  # out of iterations: the error where the last step went
            twist = displacement(self.tool(q)[0], target)
            error = max(np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:]))
        return q, float(error)
