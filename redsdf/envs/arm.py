"""The Panda arm reaching targets among obstacles: the common part of Table, Shelf and HRI.

Kinematic simulation: the state is the joint configuration ``q`` (7,) in rad, the action the
joint velocities (rad/s), integrated by explicit Euler with step ``dt``; the joint stops clip
``q`` to the joint limits. Subclasses choose the scene (where the robot stands, the obstacle,
its field and mesh, how targets are drawn) and may add a moving body (:mod:`redsdf.envs.hri`).
The constraints are named ``"joints"`` (the joint limits, 14 rows) and after the obstacle
(``"table"``, ``"shelf"``: one row per arm link), then the scene's own (:meth:`scene_constraints`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
import trimesh

from redsdf.constraints import Constraint, ConstraintSet, ControlAffine, FieldConstraint, JointLimits
from redsdf.envs.audit import AuditResult, LinkSet, MeshAudit, StaticMesh
from redsdf.envs.reward import reach_reward
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField, required_certified_overestimate
from redsdf.kinematics import RobotPoints, load_robot

EE_LINK = "panda_hand_tcp"
#: ``field_screen`` (m) of the vector tasks: their batched ATACOM call runs the learned field only for
#: the covering spheres whose centre is within this of the obstacle's box prior (about 2 % of them
#: under random actions on the table), the prior's value and gradient for the rest
VECTOR_FIELD_SCREEN = 0.2


def integrate_joints(state: np.ndarray, action: np.ndarray, dt: float, space: gym.spaces.Box, lower: np.ndarray,
                     upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One explicit Euler step of joint velocity control, for ``(7,)`` or batched ``(N, 7)`` arrays.

    The action (rad/s) is clipped to ``space``, the new configuration to the joint stops
    ``[lower, upper]`` (rad). Returns the configuration and whether the stops clipped it
    (bool, ``()`` or ``(N,)``)."""
    u = np.clip(np.asarray(action, dtype=np.float64), space.low, space.high)
    moved = state + dt * u
    clipped = np.clip(moved, lower, upper)
    return clipped, (moved != clipped).any(axis=-1)


def arm_observation(state: np.ndarray, tcp: np.ndarray, target: np.ndarray, scene: np.ndarray) -> np.ndarray:
    """``[q, tool centre point, target, scene entries]`` (float32) along the last axis, one or ``N`` environments."""
    return np.concatenate([state, tcp, target, scene], axis=-1).astype(np.float32)


class ArmReachEnv(gym.Env):
    """Reach a target with the Panda arm's tool centre point without touching the obstacle.

    Reward per step: ``progress_gain`` times the decrease of the TCP's distance to the target
    (m); ``+success_bonus`` and the episode ends when it is within ``success_radius``;
    ``-collision_penalty`` and the episode ends on an exact contact (see :mod:`.audit`).

    Args:
        base_pose: (4, 4) pose of the robot's base in the world (the obstacle's frame).
        field: the obstacle's distance field in the world frame.
        mesh: the obstacle's exact mesh (world frame) for the audit.
        name: the obstacle's name in ``info["closest_pair"]`` and of its constraint.
        boxes: ``(extents, centre)`` boxes whose union contains ``mesh``, for the audit's lower
            bound (:class:`~redsdf.envs.audit.StaticMesh`); ``None``: the mesh's bounds.
        margin: the exact distance (m) the arm keeps from the obstacle (the declared margin, which the
            audit checks). The obstacle's constraint keeps ``field_margin``: this plus the field's
            certified overestimate (:func:`~redsdf.fields.base.required_certified_overestimate`), so the true
            clearance stays at least ``margin`` and a tighter field leaves the arm more room.
        joint_margin: distance (rad) kept from the joint limits.
        max_joint_velocity: bound (rad/s) of every joint velocity (the action space); ``None``:
            the Panda's own limits from its URDF (2.175 rad/s for joints 1-4, 2.61 for 5-7).
        spheres: the most (m) the arm's covering spheres may stick out of its links (see
            :class:`~redsdf.kinematics.RobotPoints`); ``None``: surface points instead, which leave
            gaps an obstacle's edge can reach into. The fixed base link's are dropped either way.
        n_points: surface points sampled on the arm (when ``spheres`` is ``None``).
        per_link: most surface points kept per link.
        temperature: soft-min temperature (m) over each link's points.
        field_screen: ``None`` (exact, the default) or the distance (m) beyond which the obstacle's
            constraint stands in the field's box prior for the learned field
            (:class:`~redsdf.constraints.FieldConstraint`'s ``screen_beyond``); the vector tasks
            default to :data:`VECTOR_FIELD_SCREEN`.
        dt: control period (s).
    """

    metadata = {"render_modes": []}
    external_state = None
    external_velocity = None
    external_bounds = None
    success_radius = 0.05
    success_bonus = 10.0
    collision_penalty = 10.0
    progress_gain = 10.0

    def __init__(self, base_pose: np.ndarray, field: DistanceField, mesh: trimesh.Trimesh, name: str,
                 boxes=None, margin: float = 0.02, joint_margin: float = 0.05, max_joint_velocity: float | None = 1.5,
                 spheres: float | None = 0.02, n_points: int = 512, per_link: int = 16, temperature: float = 0.005,
                 field_screen: float | None = None, dt: float = 0.02):
        self.dt = float(dt)
        self.margin = float(margin)
        self.field_margin = self.margin + required_certified_overestimate([field], f"the {name} field")
        self.robot = load_robot("panda_arm", base_pose=np.asarray(base_pose, dtype=np.float64))
        lower, upper = self.robot.joint_limits
        self.lower, self.upper = lower.double().numpy(), upper.double().numpy()
        self.points = RobotPoints(self.robot, spheres, n_points, per_link, exclude=("panda_link0",))
        self.temperature = float(temperature)
        self.constraints = ConstraintSet({
            "joints": JointLimits(lower + joint_margin, upper - joint_margin),
            name: FieldConstraint(field, self.points.positions, self.field_margin, self.points.groups,
                                  self.robot.num_joints, reduce="softmin", temperature=self.temperature,
                                  points_jacobian=self.points, radii=self.points.radii, point_ids=self.points.index,
                                  screen_beyond=field_screen),
            **self.scene_constraints(),
        })
        self.dynamics = ControlAffine.single_integrator(self.robot.num_joints)
        bound = (self.robot.velocity_limits.numpy() if max_joint_velocity is None
                 else np.full(self.robot.num_joints, float(max_joint_velocity)))
        self.action_space = gym.spaces.Box(-bound.astype(np.float32), bound.astype(np.float32), dtype=np.float32)
        self.robot_links = LinkSet(self.robot.collision_meshes, self.robot.link_names)
        self.audit = MeshAudit(self.robot_links, [StaticMesh(mesh, name, boxes)], self.moving_bodies(), margin)
        self.ee_index = self.robot.link_names.index(EE_LINK)
        self.state = self.robot.home.double().numpy()
        self.target = np.zeros(3)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.observation_dim(),), dtype=np.float32)

    # -- hooks for subclasses -----------------------------------------------------------
    @property
    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The joint stops ``(lower (7,), upper (7,))`` (rad) that clip the state."""
        return self.lower, self.upper

    def moving_bodies(self) -> list[LinkSet]:
        """Link sets of moving bodies the audit also checks (none here)."""
        return []

    def scene_constraints(self) -> dict[str, Constraint]:
        """The scene's own named constraints, after the obstacle's (none here); :attr:`points` exists."""
        return {}

    def sample_target(self) -> np.ndarray:
        """A target (3,) in the world frame (m), drawn with ``self.np_random``."""
        raise NotImplementedError

    def reset_scene(self) -> None:
        """Start the scene's own motion for a new episode (nothing here)."""

    def advance_scene(self) -> None:
        """Move the scene one step (nothing here)."""

    def place_scene(self) -> None:
        """Pose the moving bodies for the audit at the current time (nothing here)."""

    def scene_observation(self) -> np.ndarray:
        """Extra observation entries of the scene (none here)."""
        return np.zeros(0)

    def scene_snapshot(self) -> dict[str, Any]:
        """The scene's own state for :meth:`restore` (none here)."""
        return {}

    def restore_scene(self, snapshot: dict[str, Any]) -> None:
        """Put the scene back as :meth:`scene_snapshot` found it (nothing here)."""

    def observation_dim(self) -> int:
        """Length of the observation: q (7), TCP position (3), target (3), then the scene's entries."""
        return self.robot.num_joints + 6 + len(self.scene_observation())

    # -- simulation ---------------------------------------------------------------------
    def _fk(self) -> np.ndarray:
        return self.robot.fk(torch.as_tensor(self.state)).numpy()

    def _check(self) -> tuple[AuditResult, np.ndarray]:
        poses = self._fk()
        self.robot_links.place(poses)
        self.place_scene()
        return self.audit.check(), poses[self.ee_index, :3, 3]

    def _observation(self, tcp: np.ndarray) -> np.ndarray:
        return arm_observation(self.state, tcp, self.target, self.scene_observation())

    def _safe_start(self) -> bool:
        with torch.no_grad():
            s = torch.as_tensor(self.state)[None]
            k = self.constraints.value(s, self._external_tensor())
        return bool((k < -0.01).all())

    def _external_tensor(self) -> torch.Tensor | None:
        z = self.external_state
        return None if z is None else torch.as_tensor(z, dtype=torch.float64)[None]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.reset_scene()
        home = self.robot.home.double().numpy()
        self.target = self.sample_target()
        for _ in range(50):  # a random start near home that is safe by the constraints and the audit
            start = home + self.np_random.uniform(-0.2, 0.2, home.shape)
            self.state = np.clip(start, self.lower + 0.06, self.upper - 0.06)
            result, tcp = self._check()
            if result.exact_distance > self.margin + 0.02 and self._safe_start():
                break
        else:
            self.state = home
            result, tcp = self._check()
        self._distance = float(np.linalg.norm(tcp - self.target))
        return self._observation(tcp), {**result.as_info(), "distance_to_target": self._distance}

    def snapshot(self) -> dict[str, Any]:
        """This moment of the episode (the arm's configuration, the target, the scene) for
        :meth:`restore`, e.g. to try several controls from the same state. The arrays are copies,
        except the scene's read-only ones."""
        return {"state": self.state.copy(), "target": self.target.copy(), "distance": self._distance,
                "scene": self.scene_snapshot()}

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Go back to a :meth:`snapshot` of this environment (after a first :meth:`reset`)."""
        if not isinstance(snapshot, dict) or set(snapshot) != {"state", "target", "distance", "scene"}:
            raise RedsdfError("restore takes a dict made by this task's snapshot(): call env.snapshot() to make one")
        self.state, self.target = snapshot["state"].copy(), snapshot["target"].copy()
        self._distance = snapshot["distance"]
        self.restore_scene(snapshot["scene"])

    def step(self, action: np.ndarray):
        self.state, limit_hit = integrate_joints(self.state, action, self.dt, self.action_space, self.lower, self.upper)
        self.advance_scene()
        result, tcp = self._check()
        distance = float(np.linalg.norm(tcp - self.target))
        reward, success = reach_reward(self, self._distance, distance, result.contact)
        self._distance = distance
        success = bool(success)
        info: dict[str, Any] = {**result.as_info(), "distance_to_target": distance, "success": success,
                                "joint_limit_hit": bool(limit_hit)}
        return self._observation(tcp), float(reward), bool(success or result.contact), False, info
