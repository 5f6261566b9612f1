"""Pouring with a KUKA iiwa: the simulated task of the RL-SCT paper (Sect. 5.1, Fig. 5), ``redsdf/Pour-v0``.

Scene (world frame: the robot's base at the origin, z up; metres):

* the iiwa (``load_robot("iiwa")``, pybullet_data's model) holds a thermos, a closed cylinder of
  radius 3 cm and length 22 cm lying across its flange: its axis is ``lbr_iiwa_link_7``'s x axis
  turned by -:data:`GRASP_ANGLE` about the flange normal (link 7's z axis), its centre 7.5 cm out
  along that normal (the flange face is at 4.5 cm);
* a table, the box x ∈ [0.3, 1.0], y ∈ [-0.5, 0.5], z ∈ [0, 0.4];
* a mug on it, an open cup of outer radius 5 cm, inner radius 4.5 cm, height 10 cm with a 1 cm
  bottom, its axis at (0.55, 0).

Frames (the SCT task protocol, ``docs/tasks.md``): the task frame is the mug tip frame, at the
centre of the mug's opening (0.55, 0, 0.5), z up, x horizontal from the mug towards the robot's
base (world -x), y = world -y. The tool frame is the thermos tip frame, at the centre of the
thermos opening, with the task frame's orientation when the thermos stands upright. Tilting it
about its x axis (positive roll) turns the opening towards the task's -y; at the arm's
:data:`REST` posture this is mostly joint 7. The tilt is α = arccos(z_tool · z_task).

Control: the action is the tool twist [v (3) m/s, ω (3) rad/s] in task axes, bounded by
:data:`MAX_SPEED` and :data:`MAX_ANGULAR_SPEED`, held for the step :data:`DT`;
:meth:`CartesianArm.follow <redsdf.envs.cartesian.CartesianArm.follow>` moves the arm so that
the tool makes that motion: damped least squares (λ = 0.01 m) and Gauss-Newton corrections on
the FK Jacobian to within 0.1 mm and 0.1 mrad of the twist's end pose (a fine-period Cartesian
controller without its integration drift), or, where the linearization does not hold over the
step (near a singularity or a joint limit), the damped least-squares controller at 100 Hz (the
paper's Cartesian controller rate for the simulated iiwa), :data:`DT` / :data:`CONTROL_DT`
explicit-Euler periods; both with a null-space pull towards the upright start's posture, within
the URDF's joint speeds (10 rad/s; the action's bounds keep the joints far slower away from
singularities). Between the step's ends the tool moves at the constant twist that joins them
(the commanded one where the arm follows it); the balls' release is checked along it every
:data:`CONTROL_DT` = 0.01 s. The paper does not give the agent's step; :data:`DT` = 0.1 s is its
real robot's (9700 steps in 16 min for pouring, 9820 in 17 min for insertion, both ≈ 0.1 s a
step). Nor does it give the time limit: ``max_episode_steps`` = 200 (20 s).

The liquid: two balls of radius 2 cm (the paper's 4 cm ping-pong balls). While the tilt exceeds
:data:`BALL_RELEASE_TILT` a ball leaves the thermos, the second at least :data:`BALL_INTERVAL`
after the first (checked every :data:`CONTROL_DT` along the step's motion): it starts at the
thermos tip's origin with the tip's velocity (the step's mean twist) and flies ballistically
(g = 9.81 m/s², no drag, no contact with the thermos or the arm). It is poured if its centre
crosses the mug's rim plane (z = 0 in the task frame) downwards within ``inner radius - ball
radius`` = 2.5 cm of the mug's axis, and spilled if it crosses it further out; one that starts
below the rim plane is poured if it is then inside the cup (within 2.5 cm of the axis, above
its bottom), else spilled (it falls on the table). The outcome is known in closed form at the
release and counts when the ball crosses the rim plane.

Episode ends: an exact contact of the thermos or any arm link with the mug or the table at the
end of a step (python-fcl mesh distance, :mod:`.audit`) ends it with r_T = -10; a spill ends it (a failure,
r_T = 0: eq. 8 has no spill term); both balls poured end it with r_T = +200 (a collision in the
same step wins). Every step's info has ``terminal_reward`` (r_T), ``success``, ``collision``,
``spill``, and ``poured``, ``balls_in_thermos``, ``tilt``, the audit's ``exact_distance`` and
``closest_pair``, and ``joint_limit_hit``.

Observation (8,): the thermos tip's position (m) and Euler angles [φx, φy, φz] (rad; roll-pitch-
yaw, R = Rz(φz) Ry(φy) Rx(φx), as eq. 13 uses) in the mug tip frame: the paper's state; then the
number of balls still in the thermos and in flight, without which the state is not Markov (the
same pose may be before or after the pour). The second ball's release delay is not observed.

Rewards (``reward=``), with a the action divided by its bounds (each component in [-1, 1]):

* ``"sparse"`` (eq. 8-9): r_t = r_T - aᵀa;
* ``"shaped"`` (RL-Shaped, eq. 11-13): r_t = r_dist + r_tilt / 4 - aᵀa + r_T with j_t = ‖tip‖ the
  distance of the tips, r_dist = 15 (j_{t-1} - j_t) (+ 0.2 if j_t ≤ 0.04), r_tilt = -|δφx| - |δφy| -
  |δφz| if j_t > 0.04, else 20 δφx - |δφy| - |δφz|, δφ = φ_t - φ_{t-1} wrapped into (-π, π].

Start: the thermos upright but for small roll and pitch (±0.05 rad) and yaw (±0.2 rad), its tip
at x ∈ [-0.1, 0.1], y ∈ [-0.25, 0.25], z ∈ [0.25, 0.35] in the mug tip frame (so its bottom is
above the rim), reached by inverse kinematics from the arm's upright nominal posture; a start
closer than 2 cm to the mug or table by the exact audit is drawn again. The paper gives no
start distribution; this is ours.

SCT protocol members on the env: ``dt``, ``tool_pose`` (4, 4), ``tool_force`` (zeros: no contact
model), ``sct_fields`` {"mug", "table"} in the task frame: the table's box exactly, and for the
mug its bounding box (|x|, |y| ≤ 5 cm, z ∈ [-0.1, 0]), which never overestimates the distance to
the cup (it contains the cup).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from redsdf.envs.audit import LinkSet, MeshAudit, StaticMesh
from redsdf.envs.cartesian import CartesianArm, displaced
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.primitives import Box
from redsdf.kinematics import load_robot
from redsdf.sct.se3 import rotation_of

#: the tilt α (rad) past which the balls leave the thermos
BALL_RELEASE_TILT = 1.75
#: the least time (s) between the two balls' releases
BALL_INTERVAL = 0.2
BALL_RADIUS = 0.02
N_BALLS = 2
GRAVITY = 9.81
#: the environment step (s), and the controller's period (s) at which the balls' release is checked along it
DT = 0.1
CONTROL_DT = 0.01
#: the action's bounds: tool speed (m/s) and angular speed (rad/s), per component
MAX_SPEED = 0.25
MAX_ANGULAR_SPEED = 1.0
SUCCESS_REWARD = 200.0
COLLISION_REWARD = -10.0
#: the shaped reward's phase threshold on the tips' distance j_t (m), eq. 12-13
SHAPED_NEAR = 0.04

TOOL_LINK = "lbr_iiwa_link_7"
#: the thermos lies across the flange turned by -GRASP_ANGLE (rad) about link 7's z axis, so the
#: upright start has joint 7 at +GRASP_ANGLE: pouring (positive roll) turns joint 7 negative, and
#: this leaves it room for the 1.75 rad tilt from any start (its limits are ±3.05 rad)
GRASP_ANGLE = 1.2
THERMOS_RADIUS = 0.03
THERMOS_LENGTH = 0.22
#: the thermos axis' offset from link 7's origin along its z axis (m): the flange at 4.5 cm plus the radius
THERMOS_OFFSET = 0.075
TABLE_LOWER, TABLE_UPPER = np.array([0.3, -0.5, 0.0]), np.array([1.0, 0.5, 0.4])
MUG_AXIS = np.array([0.55, 0.0])
MUG_HEIGHT, MUG_OUTER_RADIUS, MUG_INNER_RADIUS, MUG_BOTTOM = 0.10, 0.05, 0.045, 0.01
#: the arm's rest posture (rad): forearm forward, flange horizontal towards +x (the inverse kinematics' pull)
REST = np.array([0.0, 0.7, 0.0, -1.4, 0.0, -1.07, GRASP_ANGLE])
#: the start's tip position box in the mug tip frame (m) and the bounds of its roll, pitch, yaw (rad)
START_LOWER, START_UPPER = np.array([-0.1, -0.25, 0.25]), np.array([0.1, 0.25, 0.35])
START_ANGLES = np.array([0.05, 0.05, 0.2])
START_CLEARANCE = 0.02


def task_pose() -> np.ndarray:
    """(4, 4) pose of the mug tip frame in the world."""
    pose = np.diag([-1.0, -1.0, 1.0, 1.0])
    pose[:3, 3] = [MUG_AXIS[0], MUG_AXIS[1], TABLE_UPPER[2] + MUG_HEIGHT]
    return pose


def _grasp() -> np.ndarray:
    """(4, 4) the rotation by -GRASP_ANGLE about link 7's z axis."""
    return trimesh.transformations.rotation_matrix(-GRASP_ANGLE, [0.0, 0.0, 1.0])


def tool_offset() -> np.ndarray:
    """(4, 4) pose of the thermos tip frame in link 7's frame: before the grasp's turn, the opening
    (z) along link 7's -x, x along its -z (into the flange), y along its -y."""
    offset = np.eye(4)
    offset[:3, :3] = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
    offset[:3, 3] = [-THERMOS_LENGTH / 2, 0.0, THERMOS_OFFSET]
    return _grasp() @ offset


def thermos_mesh() -> trimesh.Trimesh:
    """The thermos (closed cylinder) in link 7's frame (m)."""
    mesh = trimesh.creation.cylinder(radius=THERMOS_RADIUS, height=THERMOS_LENGTH, sections=32)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0.0, 1.0, 0.0]))
    return mesh.apply_translation([0.0, 0.0, THERMOS_OFFSET]).apply_transform(_grasp())


def mug_mesh() -> trimesh.Trimesh:
    """The mug, a watertight open cup (a revolved wall-and-bottom profile), in the world frame (m)."""
    profile = np.array([[0.0, 0.0], [MUG_OUTER_RADIUS, 0.0], [MUG_OUTER_RADIUS, MUG_HEIGHT],
                        [MUG_INNER_RADIUS, MUG_HEIGHT], [MUG_INNER_RADIUS, MUG_BOTTOM], [0.0, MUG_BOTTOM]])
    mesh = trimesh.creation.revolve(profile, sections=48)
    return mesh.apply_translation([MUG_AXIS[0], MUG_AXIS[1], TABLE_UPPER[2]])


def table_mesh() -> trimesh.Trimesh:
    """The table box in the world frame (m)."""
    box = trimesh.creation.box(extents=TABLE_UPPER - TABLE_LOWER)
    return box.apply_translation((TABLE_LOWER + TABLE_UPPER) / 2)


def task_fields() -> dict[str, DistanceField]:
    """``{"mug": its bounding box, "table": the table box}`` as fields in the mug tip frame (m)."""
    inverse = np.linalg.inv(task_pose())
    centre = inverse[:3, :3] @ ((TABLE_LOWER + TABLE_UPPER) / 2) + inverse[:3, 3]
    return {"mug": Box((0.0, 0.0, -MUG_HEIGHT / 2), (MUG_OUTER_RADIUS, MUG_OUTER_RADIUS, MUG_HEIGHT / 2)),
            "table": Box(tuple(centre), tuple((TABLE_UPPER - TABLE_LOWER) / 2))}


def tilt(poses: np.ndarray) -> np.ndarray:
    """α (rad), the angle between the tool's z axis and the task's, of poses (..., 4, 4) in the mug tip frame."""
    return np.arccos(np.clip(poses[..., 2, 2], -1.0, 1.0))


def euler(pose: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (3,) (rad) of a rigid pose's rotation (orthonormal): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rotation_of(pose[:3, :3]).as_euler("xyz")


def ball_outcome(position: np.ndarray, velocity: np.ndarray) -> tuple[bool, float]:
    """Where a ball released at ``position`` (3,) (m, mug tip frame) with ``velocity`` (3,) (m/s) ends:
    ``(poured, the time (s) until its centre reaches the rim plane)``, 0 for a ball released below it."""
    inside = MUG_INNER_RADIUS - BALL_RADIUS
    height = position[2]
    if height <= 0.0:
        in_cup = np.hypot(position[0], position[1]) <= inside and height >= BALL_RADIUS + MUG_BOTTOM - MUG_HEIGHT
        return bool(in_cup), 0.0
    fall = (velocity[2] + np.sqrt(velocity[2] ** 2 + 2.0 * GRAVITY * height)) / GRAVITY
    landing = position[:2] + velocity[:2] * fall
    return bool(np.hypot(*landing) <= inside), float(fall)


def shaped_reward(previous: np.ndarray, current: np.ndarray, action_cost: float, terminal: float) -> float:
    """RL-Shaped's reward (eq. 11-13) between the tool poses ``previous`` and ``current`` ((4, 4) each,
    mug tip frame), with the action cost aᵀa and the terminal reward r_T."""
    j_previous, j = np.linalg.norm(previous[:3, 3]), np.linalg.norm(current[:3, 3])
    delta = np.angle(np.exp(1j * (euler(current) - euler(previous))))  # wrapped into (-pi, pi]
    near = j <= SHAPED_NEAR
    r_dist = 15.0 * (j_previous - j) + (0.2 if near else 0.0)
    r_tilt = (20.0 * delta[0] if near else -abs(delta[0])) - abs(delta[1]) - abs(delta[2])
    return float(r_dist + r_tilt / 4.0 - action_cost + terminal)


class PourEnv(gym.Env):
    """Pour two balls from a thermos held by the iiwa into a mug (see the module docstring).

    Args:
        reward: ``"sparse"`` (eq. 8-9) or ``"shaped"`` (RL-Shaped, eq. 11-13).
        dt: the environment step (s), a whole number of :data:`CONTROL_DT` periods.
        damping: the controller's damped least-squares λ (m).
    """

    metadata = {"render_modes": []}

    def __init__(self, reward: str = "sparse", dt: float = DT, damping: float = 0.01):
        if reward not in ("sparse", "shaped"):
            raise RedsdfError(f"unknown reward {reward!r}: choose 'sparse' or 'shaped'")
        periods = round(dt / CONTROL_DT)
        if periods < 1 or abs(periods * CONTROL_DT - dt) > 1e-9:
            raise RedsdfError(f"dt must be a positive multiple of the release check period {CONTROL_DT} s, got {dt}")
        self.reward_type = reward
        self.dt = float(dt)
        self._periods = periods
        self.robot = load_robot("iiwa")
        self.arm = CartesianArm(self.robot, TOOL_LINK, tool_offset(), task_pose(), CONTROL_DT, damping, rest=REST)
        self.sct_fields = task_fields()
        self.tool_force = np.zeros(3)
        high = np.array([MAX_SPEED] * 3 + [MAX_ANGULAR_SPEED] * 3, dtype=np.float32)
        self.action_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (8,), dtype=np.float32)
        meshes = self.robot.collision_meshes | {"thermos": thermos_mesh()}
        self.links = LinkSet(meshes, self.robot.link_names, carriers={"thermos": TOOL_LINK})
        self.audit = MeshAudit(self.links, [StaticMesh(mug_mesh(), "mug"), StaticMesh(table_mesh(), "table")])
        upright = np.eye(4)
        upright[:3, 3] = (START_LOWER + START_UPPER) / 2
        self.nominal, error = self.arm.solve(upright, REST.copy(), iterations=300)
        if error > 1e-6:
            raise RedsdfError(f"the pouring scene's nominal posture is unreachable (error {error:.3g}): "
                              "check the scene constants")
        self.arm.rest = self.nominal  # the upright start's posture: the controller's and the start's pull
        self.state = self.nominal.copy()
        self.tool_pose = self.arm.tool(self.state)[0]
        self._period = 0  # CONTROL_DT periods since the reset
        self._balls: list[tuple[float, bool]] = []  # (the time it crosses the rim plane, poured) per released ball
        self._last_release = -np.inf

    # -- the scene -----------------------------------------------------------------------
    @property
    def tilt(self) -> float:
        """α (rad), the angle between the thermos axis and the vertical."""
        return float(tilt(self.tool_pose))

    @property
    def time(self) -> float:
        """Seconds since the reset."""
        return self._period * CONTROL_DT

    @property
    def balls_in_thermos(self) -> int:
        """The balls not yet released."""
        return N_BALLS - len(self._balls)

    def _landed(self) -> tuple[int, int, int]:
        """``(poured, spilled, in flight)`` balls at the current time."""
        landed = [poured for land, poured in self._balls if land <= self.time + 1e-12]
        return sum(landed), len(landed) - sum(landed), len(self._balls) - len(landed)

    def _observation(self) -> np.ndarray:
        flying = self._landed()[2]
        return np.concatenate([self.tool_pose[:3, 3], euler(self.tool_pose),
                               [self.balls_in_thermos, flying]]).astype(np.float32)

    def _audit(self):
        self.links.place(self.arm.link_poses(self.state))
        return self.audit.check()

    def _release(self, previous: np.ndarray, twist: np.ndarray) -> None:
        """Release the balls due along the step from the tool pose ``previous`` (4, 4) under the step's
        mean ``twist`` (6,) (task axes), checked every :data:`CONTROL_DT`."""
        path = displaced(previous, twist, np.arange(1, self._periods + 1) * CONTROL_DT)
        for k, (pose, angle) in enumerate(zip(path, tilt(path)), start=self._period + 1):
            time = k * CONTROL_DT
            due = time - self._last_release >= BALL_INTERVAL - 1e-9
            if self.balls_in_thermos and angle > BALL_RELEASE_TILT and due:
                poured, fall = ball_outcome(pose[:3, 3], twist[:3])
                self._balls.append((time + fall, poured))
                self._last_release = time

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        for _ in range(20):
            target = np.eye(4)
            target[:3, :3] = Rotation.from_euler("xyz", self.np_random.uniform(-START_ANGLES, START_ANGLES)).as_matrix()
            target[:3, 3] = self.np_random.uniform(START_LOWER, START_UPPER)
            self.state, error = self.arm.solve(target, self.nominal.copy())
            result = self._audit()
            if error < 1e-4 and result.exact_distance > START_CLEARANCE:
                break
        else:
            self.state = self.nominal.copy()
            result = self._audit()
        self.tool_pose = self.arm.tool(self.state)[0]
        self._period, self._balls, self._last_release = 0, [], -np.inf
        info = {"terminal_reward": 0.0, "success": False, "collision": False, "spill": False, "poured": 0,
                "balls_in_thermos": N_BALLS, "tilt": self.tilt, "exact_distance": result.exact_distance,
                "closest_pair": result.closest}
        return self._observation(), info

    def step(self, action: np.ndarray):
        high = self.action_space.high.astype(np.float64)
        twist = np.clip(np.asarray(action, dtype=np.float64).reshape(6), -high, high)
        previous = self.tool_pose
        self.state, velocity = self.arm.follow(self.state, twist, self.dt)
        limit_hit = bool(np.any((self.state <= self.arm.lower) | (self.state >= self.arm.upper)))
        self.tool_pose = self.arm.tool(self.state)[0]
        if self.balls_in_thermos:
            self._release(previous, velocity)
        self._period += self._periods
        result = self._audit()
        poured, spilled, _ = self._landed()
        collision, spill = result.contact, spilled > 0
        success = poured == N_BALLS and not collision
        terminal = COLLISION_REWARD if collision else SUCCESS_REWARD if success else 0.0
        action_cost = float(np.sum((twist / high) ** 2))
        if self.reward_type == "sparse":
            reward = terminal - action_cost
        else:
            reward = shaped_reward(previous, self.tool_pose, action_cost, terminal)
        info: dict[str, Any] = {"terminal_reward": terminal, "success": success, "collision": collision,
                                "spill": spill, "poured": poured, "balls_in_thermos": self.balls_in_thermos,
                                "tilt": self.tilt, "exact_distance": result.exact_distance,
                                "closest_pair": result.closest, "joint_limit_hit": limit_hit}
        return self._observation(), float(reward), bool(collision or spill or success), False, info
