"""``redsdf/HRI-v0``: the Panda arm reaches targets above the table while a human moves beside it.

The scene of :mod:`redsdf.envs.table`, plus the meshed 36-joint human (``load_robot("human")``)
standing at the table's long side: its model frame (soles on z = 0, facing +x) is turned to face
-y and placed at (0.05, 0.65, 0), 0.25 m from the table's edge and 0.8 m along it from the robot's
base, so its reaching hands share the arm's workspace but cannot sweep through the arm's
shoulder (which no joint speed can move out of the way). Each episode plays a fresh generated
motion (:func:`~redsdf.kinematics.human_motion`, ``"reach"`` by default: one arm reaches
forward, over the table, and back) in real time.

The human's configuration ``z`` (36,) is the external state and ``ż`` its velocity over the
coming step, so ATACOM's drift term ``J_z ż`` anticipates the human's motion. The constraints
are named ``"joints"``, ``"table"`` and ``"human"``. With ``look_ahead = τ > 0`` each arm link
also keeps the margin from where the human will be ``τ`` seconds on at its present closing
speed (speed and separation, :class:`~redsdf.constraints.FieldConstraint`); the external state
is then the configuration and its velocity (72,), and ``ż`` their rates. It is off by default
(docs/experiments.md: it asked for more joint speed than the limits give). The human field is
articulated, ``d(x, z)`` in the human model's frame, and the arm's points are mapped into that
frame before it is queried.
"""

from __future__ import annotations

import numpy as np
import torch

from redsdf.constraints import Constraint, FieldConstraint
from redsdf.data.meshes import make_table, table_parts
from redsdf.envs.arm import ArmReachEnv
from redsdf.envs.audit import LinkSet
from redsdf.envs.fields import FieldSpec, resolve_field
from redsdf.envs.table import TABLE_BASE, TARGET_HIGH, TARGET_LOW, checked_table_field
from redsdf.envs.tracks import track_at, track_rate
from redsdf.errors import RedsdfError
from redsdf.fields.base import required_certified_overestimate
from redsdf.kinematics import human_motion, load_robot

HUMAN_PLACEMENT = np.array([[0, 1.0, 0, 0.05], [-1.0, 0, 0, 0.65], [0, 0, 1.0, 0.0], [0, 0, 0, 1.0]])
KEYPOINTS = ("middle_pelvis", "middle_head", "left_hand", "right_hand")


def human_observation(poses: np.ndarray, time, keypoints: list[int], dt: float) -> np.ndarray:
    """The keypoints' positions (4 x 3, m: pelvis, head, left and right hand) at step ``time`` of the
    world link poses ``poses`` ``(T, L, 4, 4)``, and the hands' velocities over the coming step
    (2 x 3, m/s): ``(18,)``; or ``(N, 18)`` for ``(N, T, L, 4, 4)`` at steps ``time`` ``(N,)``."""
    now, later = track_at(poses, time)[..., :3, 3], track_at(poses, np.add(time, 1))[..., :3, 3]
    points = now[..., keypoints, :]
    hands = (later[..., keypoints[2:], :] - points[..., 2:, :]) / dt
    return np.concatenate([points.reshape(*points.shape[:-2], -1), hands.reshape(*hands.shape[:-2], -1)], axis=-1)


class HRIEnv(ArmReachEnv):
    """Reach targets above the table next to a moving human; see the module docstring.

    Args:
        table_field: the table's field (object, file or ``"builtin:table"``).
        human_field: the human's articulated field (36 configuration variables): object, file or
            ``"builtin:human"`` (default).
        motion: the kind of generated human motion (see :data:`~redsdf.kinematics.HUMAN_MOTIONS`).
        human_margin: the exact distance (m) the arm keeps from the human, with the arm's covering
            spheres and ``atacom_settings("hri")``'s slack on the human's rows (docs/tasks.md); the
            human's constraint keeps this plus the human field's certified overestimate.
        look_ahead: seconds (τ) the arm also keeps the margin from where the human will be at
            its present speed (speed-and-separation; see :class:`~redsdf.constraints.FieldConstraint`);
            0 for none.
        horizon: frames of motion generated per episode (at least the episode length).
        hidden_dynamics: hide the human's motion from the controller: :attr:`external_velocity`
            is zero (ATACOM's drift term sees a human at rest; the observation still holds the
            hands' velocities). Not with ``look_ahead``, which needs the velocity.
        kwargs: :class:`~redsdf.envs.arm.ArmReachEnv` settings (margin, max_joint_velocity, ...).
            ``max_joint_velocity`` defaults to the Panda's own limits (2.175-2.61 rad/s), not
            Table's 1.5 rad/s: a reaching hand can close on the arm faster than 1.5 rad/s joints
            retreat, and ATACOM's agent part stays at ``action_scale`` anyway.
    """

    def __init__(self, table_field: FieldSpec = "builtin:table", human_field: FieldSpec = "builtin:human",
                 motion: str = "reach", human_margin: float = 0.03, look_ahead: float = 0.0,
                 horizon: int = 200, hidden_dynamics: bool = False, **kwargs):
        if hidden_dynamics and look_ahead:
            raise RedsdfError("look_ahead predicts the human from its velocity, which hidden_dynamics hides: "
                              "use one of them")
        self.hidden_dynamics = bool(hidden_dynamics)
        self.human = load_robot("human")
        human_motion(motion, 1, robot=self.human)  # an unknown motion kind fails here, not at reset
        self.motion = motion
        self.look_ahead = float(look_ahead)
        self.horizon = int(horizon)
        self.human_links = LinkSet(self.human.collision_meshes, self.human.link_names, prefix="human:")
        self._keypoints = [self.human.link_names.index(n) for n in KEYPOINTS]
        self._time = 0
        self._set_motion(self.human.home.double()[None].expand(self.horizon + 1, -1))
        kwargs.setdefault("max_joint_velocity", None)
        self._human_field = resolve_field(human_field, "human_field", ("human",), q_dim=self.human.num_joints)
        self._human_margin = float(human_margin)
        self.human_field_margin = self._human_margin + required_certified_overestimate(
            [self._human_field], "the human field")
        super().__init__(TABLE_BASE, checked_table_field(table_field), make_table(), "table", table_parts(), **kwargs)
        self.audit.margin = min(self.margin, self._human_margin)

    def scene_constraints(self) -> dict[str, Constraint]:
        """``"human"``: each arm link ``human_margin`` from the human's articulated field, in its frame."""
        placement = torch.as_tensor(HUMAN_PLACEMENT)
        return {"human": FieldConstraint(
            self._human_field, lambda s: self.points.positions_in_frame(s, placement), self.human_field_margin,
            self.points.groups, self.robot.num_joints, reduce="softmin", temperature=self.temperature,
            points_jacobian=lambda s: self.points.in_frame(s, placement), radii=self.points.radii,
            point_ids=self.points.index, look_ahead=self.look_ahead)}

    def _set_motion(self, configs: torch.Tensor) -> None:
        """Keep the episode's human motion (T, 36) and its link poses in the world frame."""
        self._configs = configs.double().numpy()
        poses = self.human.fk(configs.double()).numpy()  # (T, L, 4, 4) in the human model's frame
        self._poses = HUMAN_PLACEMENT @ poses
        self._time = 0

    def _human_velocity(self, time: int) -> np.ndarray:
        """The human's joint velocities (36,) in rad/s over the step from ``time`` (0 after the motion ends)."""
        return track_rate(self._configs, time, self.dt)

    @property
    def external_state(self) -> np.ndarray:
        """The human's configuration ``z`` (36,) in rad now, followed by its velocity ``ż`` over the
        coming step (36,) in rad/s when the constraint looks ahead (72,)."""
        config = track_at(self._configs, self._time)
        if self.look_ahead == 0:
            return config
        return np.concatenate([config, self._human_velocity(self._time)])

    @property
    def external_bounds(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Bounds ``(lower, upper)`` of :attr:`external_state`: the human's joint limits (36,)
        (rad), and none on the velocity part with look-ahead."""
        lower, upper = (v.double().numpy() for v in self.human.joint_limits)
        if self.look_ahead == 0:
            return lower, upper
        free = np.full_like(lower, np.inf)
        return np.concatenate([lower, -free]), np.concatenate([upper, free])

    @property
    def external_velocity(self) -> np.ndarray:
        """The rate of :attr:`external_state`: ``ż`` (rad/s), and with look-ahead the acceleration
        ``z̈`` (rad/s²) from the next step's velocity; zeros with ``hidden_dynamics``."""
        if self.hidden_dynamics:
            return np.zeros(self.human.num_joints)
        velocity = self._human_velocity(self._time)
        if self.look_ahead == 0:
            return velocity
        return np.concatenate([velocity, (self._human_velocity(self._time + 1) - velocity) / self.dt])

    def moving_bodies(self) -> list[LinkSet]:
        return [self.human_links]

    def sample_target(self) -> np.ndarray:
        return self.np_random.uniform(TARGET_LOW, TARGET_HIGH)

    def reset_scene(self) -> None:
        seed = int(self.np_random.integers(2**31))
        self._set_motion(human_motion(self.motion, self.horizon + 1, seed=seed, fps=1.0 / self.dt, robot=self.human))

    def scene_snapshot(self) -> dict:
        """The episode's motion (kept, not copied: it is replaced, never changed in place) and time."""
        return {"configs": self._configs, "poses": self._poses, "time": self._time}

    def restore_scene(self, snapshot: dict) -> None:
        self._configs, self._poses, self._time = snapshot["configs"], snapshot["poses"], snapshot["time"]

    def advance_scene(self) -> None:
        self._time += 1

    def place_scene(self) -> None:
        self.human_links.place(track_at(self._poses, self._time))

    def scene_observation(self) -> np.ndarray:
        """The human's pelvis, head, left and right hand positions (4 x 3, m) and the hands'
        velocities over the coming step (2 x 3, m/s)."""
        return human_observation(self._poses, self._time, self._keypoints, self.dt)
