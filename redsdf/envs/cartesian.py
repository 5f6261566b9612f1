"""A robot arm whose held tool follows a commanded twist: damped least-squares IK on the batched FK Jacobian.

The tool frame is fixed to one link (``tool_offset``, its pose in that link's frame); poses and
twists are expressed in a fixed task frame (``task_pose``, its pose in the world). A twist
``[v (3) m/s, ω (3) rad/s]`` is the velocity of the tool's origin and the tool's angular velocity,
both in task axes. Each control period of ``control_dt`` the controller computes the joint
velocities

    q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ [v, ω],

with J (6, Q) the tool frame's geometric Jacobian (:meth:`redsdf.kinematics.Robot.frame_jacobian`)
in task axes and λ the damping (m), which keeps q̇ bounded near singularities at the price of a
tracking error of about λ²/σ² of the commanded twist along a direction of singular value σ. With
a rest posture, ``k (I - J⁺J)(q_rest - q)`` is added: a motion in the Jacobian's null space, which
the tool does not feel, that keeps the 7-joint arm from drifting through its redundancy. When a
joint velocity exceeds its limit, q̇ is scaled down as a whole (the tool keeps its direction of
motion, slower); then ``q ← clip(q + control_dt q̇)`` into the joint limits (explicit Euler).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from redsdf.errors import RedsdfError
from redsdf.kinematics import Robot

#: the longest step (of the 6-D pose error [m, rad]) of one :meth:`CartesianArm.solve` iteration
MAX_IK_STEP = 0.1


def pose_error(target: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The twist (6,) [translation (m), rotation vector (rad)] that takes ``pose`` to ``target``
    ((4, 4) each), in the axes of their common frame, the rotation about the pose's origin."""
    rotation = Rotation.from_matrix(target[:3, :3] @ pose[:3, :3].T).as_rotvec()
    return np.concatenate([target[:3, 3] - pose[:3, 3], rotation])


class CartesianArm:
    """An arm with a tool, driven in task-space twists.

    Args:
        robot: the arm (its world frame is the base pose's).
        link: the link that carries the tool (one of ``robot.link_names``).
        tool_offset: (4, 4) pose of the tool frame in the link's frame.
        task_pose: (4, 4) pose of the task frame in the world.
        control_dt: the controller's period (s).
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
        self._last: tuple[bytes, np.ndarray, np.ndarray] | None = None

    def tool(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(pose (4, 4) of the tool in the task frame, Jacobian (6, Q) in task axes)`` at ``q`` (Q,);
        the last answer is kept, as a control period asks again at the configuration it reached."""
        key = np.asarray(q, dtype=np.float64).tobytes()
        if self._last is None or self._last[0] != key:
            pose, jacobian = self.robot.frame_jacobian(torch.as_tensor(q, dtype=torch.float64), self.link,
                                                       self.tool_offset)
            self._last = (key, self._task_inverse @ pose.numpy(), self._to_task @ jacobian.numpy())
        return self._last[1].copy(), self._last[2].copy()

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

    def solve(self, target: np.ndarray, q: np.ndarray, iterations: int = 100,
              tolerance: float = 1e-6) -> tuple[np.ndarray, float]:
        """Inverse kinematics: damped Gauss-Newton steps from ``q`` (Q,) towards the tool pose ``target``
        (4, 4) in the task frame, within the joint limits, each also moving half-way towards
        :attr:`rest` in the Jacobian's null space. Returns ``(q, the remaining error)``, the error the
        larger of the position (m) and rotation (rad) error norms."""
        error = np.inf
        for _ in range(iterations):
            pose, jacobian = self.tool(q)
            twist = pose_error(target, pose)
            error = max(np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:]))
            pull = self.null_space_pull(jacobian, q, 0.5)
            if error < tolerance and np.linalg.norm(pull) < tolerance:
                break
            twist *= min(1.0, MAX_IK_STEP / max(np.linalg.norm(twist), tolerance))  # short steps: no jumps
            q = np.clip(q + self.joint_velocity(jacobian, twist) + pull, self.lower, self.upper)
        else:  # out of iterations: the error where the last step went
            twist = pose_error(target, self.tool(q)[0])
            error = max(np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:]))
        return q, float(error)
