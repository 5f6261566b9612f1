"""``redsdf/AirHockey-v0``: a planar 3-link arm hits a puck into the far goal of an air-hockey table.

Seed 001's "Planar Air Hockey" setting, with the geometry of the Air Hockey Challenge's planar
robot (``air_hockey_challenge/environments/data/table.xml`` and ``planar/planar_robot_1.xml``
of AirHockeyChallenge/air_hockey_challenge): all positions in the table frame (m), its origin at
the table's centre, x along the length towards the opponent.

* Table: 1.948 x 1.038 m (walls at x = ±0.974, y = ±0.519), a goal 0.25 m wide (|y| < 0.125) in
  each end wall.
* Arm: base at (-1.51, 0), behind the near end; links 0.55, 0.44, 0.44 m; joint limits
  ±(2.967, 1.8, 2.094) rad, velocity limits ±(1.5708, 1.5708, 2.3562) rad/s. The mallet (radius
  0.04815 m) is the end effector; the puck's radius is 0.03165 m. Velocity control: ``s = q`` (3,),
  ``u = q̇``, ``q ← clip(q + dt u)`` at the joint stops (explicit Euler, dt = 0.02 s).

Planar FK, with ``φ_j = q_1 + … + q_j``: the elbow, wrist and mallet are
``p_i = b + Σ_{j≤i} l_j (cos φ_j, sin φ_j)`` and ``∂p_i/∂q_k = Σ_{k≤j≤i} l_j (-sin φ_j, cos φ_j)``
(:func:`planar_fk`).

Constraints (``k < 0`` safe; ``margin`` 0.02 m by default, plus ``allowance``, see below):

* ``"joints"`` (6): the joint limits less ``joint_margin`` (0.05 rad).
* ``"mallet"`` (4): the mallet stays ``margin`` inside the near wall, the centre line, the right
  (y < 0) and the left side wall, in that row order: ``k = r_m + margin - d`` with ``d`` the
  plane distance of its centre. The far bound is the centre line, as in the challenge, where the
  robot may not enter the opponent's half; with a reach of 1.43 m the arm ends 8 cm short of it,
  so that row holds by kinematics and is there so that the set describes the robot's whole area.
* ``"links"`` (4): the elbow and wrist stay ``margin`` inside the side rims' lines (|y| < 0.519),
  so the links do not sweep over the rim: rows right rim (elbow, wrist), then left rim. Plane
  rows, one per rim and joint, instead of one ``|y|`` row per joint: linear in the joints'
  positions, smooth where ``|y|`` is not, and equal to the audit's distances.

The constraints keep ``margin + allowance`` (2 mm by default): ATACOM is first order, and while the
arm slides along a wall the Euler step's curvature term ``½ dt² q̇ᵀ ∇²p q̇`` bends the mallet's
path outwards, up to 0.84 mm past the constraint under random actions at action scale 1.0 and
1.6 mm under a steady push into the near wall at 1.5. The allowance keeps the mallet and links
outside the declared margin, the audit's (``benchmarks/results/safety_random_airhockey.json``).

The puck does not constrain the arm (its links pass above it), so there is no external state; the
puck is in the observation only.

Puck model (per step, the mallet kinematic, i.e. of infinite mass):

1. Linear friction: ``v ← v (1 - dt c)``, ``c = (0.2125, 0.2562)`` 1/s along (x, y), the damping
   of the challenge baseline's puck tracker (``baseline/baseline_agent/kalman_filter.py``).
2. Mallet hit: the mallet moves with ``v_m = J(q) q̇`` (q̇ the applied joint velocity) along
   ``m + t v_m`` over the step; at the first time their centres are ``r_m + r_p`` apart while
   closing, the puck's velocity changes by ``-(1 + e_m) (w·n) n`` (``w`` the relative velocity,
   ``n`` the contact normal from mallet to puck), ``e_m = 0.8`` (our choice), and it moves on
   with its new velocity for the rest of the step. Swept in time, so a fast mallet cannot pass
   through it.
3. Walls: a puck beyond a side wall, or beyond an end wall outside the goal mouth, is reflected
   with normal restitution ``e = 0.79`` (the challenge tracker's identified value), its tangential
   velocity kept (no spin).
4. A goal: the puck reaches the far end (x ≥ 0.974 - r_p) with |y| < 0.125; the same at the near
   end is an own goal.

Episode: the puck starts at rest, uniformly in x ∈ [-0.7, -0.3], y ∈ [-0.4, 0.4] (close to the
challenge's hit task, ``planar/hit.py``: x ∈ [-0.7, -0.2], |y| ≤ 0.39), the arm near :data:`HOME`
(mallet at about (-0.81, 0)), jittered by up to 0.1 rad per joint where the constraints and the
audit allow it. It ends on a goal (``success``), an own goal, an exact contact, or a miss: the
puck, once in the far half, comes back into the near half. 200 steps (4 s) at most (registered
``max_episode_steps``).

Reward, shaped as the challenge's hit task: before the first hit, ``progress_gain`` (10) times
the decrease of the mallet's distance to the puck (centre to centre, m); from then on,
``progress_gain`` times the decrease of the puck's distance to the far goal's centre (0.974, 0),
i.e. its velocity towards the goal times dt, summed so that bounces cannot farm it;
``+success_bonus`` (10) for a goal, ``-collision_penalty`` (10) on an exact contact.

Observation (float32, 10): ``[q (3), q̇ (3, the joint velocity applied last step), puck position
(2), puck velocity (2)]``.

Audit (closed form, :func:`~redsdf.envs.audit.box_clearances`): ``exact_distance`` is the least
of the mallet's clearance from the near wall, the centre line and the side walls (its rim, not
its centre), and of the elbow's and wrist's distances to the side rims' lines, 0 at contact.
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np
import torch

from redsdf.constraints import ConstraintSet, ControlAffine, FieldConstraint, JointLimits
from redsdf.envs.audit import AuditResult, box_clearances
from redsdf.errors import RedsdfError
from redsdf.fields.primitives import Plane

TABLE_LENGTH = 1.948
TABLE_WIDTH = 1.038
GOAL_WIDTH = 0.25
MALLET_RADIUS = 0.04815
PUCK_RADIUS = 0.03165
BASE = (-1.51, 0.0)
LINK_LENGTHS = (0.55, 0.44, 0.44)
JOINT_LIMITS = (2.9670597283903604, 1.8, 2.0943951023931953)
VELOCITY_LIMITS = (1.5707963267948966, 1.5707963267948966, 2.356194490192345)
#: the arm's start before jitter (rad): mallet at (-0.81, 0), elbow and wrist 5.6 and 8.3 cm inside the rim line
HOME = (-1.0, 1.06, 1.6)
#: x and y ranges (m) of the puck's start, close to the challenge's hit task (see the module docstring)
PUCK_START = ((-0.7, -0.3), (-0.4, 0.4))
#: the far goal's centre (m), the target of the puck
GOAL = (TABLE_LENGTH / 2, 0.0)

_MALLET_SIDES = ("near wall", "centre line", "right wall", "left wall")
_JOINT_NAMES = ("elbow", "wrist")


def planar_fk(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Elbow, wrist and mallet positions ``(B, 3, 2)`` (m, table frame) of joint angles ``q``
    ``(B, 3)`` (rad), and their Jacobians ``∂p_i/∂q`` ``(B, 3, 2, 3)``; see the module docstring."""
    lengths = torch.as_tensor(LINK_LENGTHS, dtype=q.dtype, device=q.device)
    phi = torch.cumsum(q, dim=-1)
    seg = lengths[:, None] * torch.stack([torch.cos(phi), torch.sin(phi)], dim=-1)  # (B, 3 links, 2)
    points = torch.as_tensor(BASE, dtype=q.dtype, device=q.device) + torch.cumsum(seg, dim=1)
    perp = torch.stack([-seg[..., 1], seg[..., 0]], dim=-1)  # ∂seg_j/∂φ_j
    j = torch.arange(3, device=q.device)
    # link j moves point i (j ≤ i) when joint k turns (k ≤ j)
    mask = ((j[None, :, None] <= j[:, None, None]) & (j[None, None, :] <= j[None, :, None])).to(q.dtype)
    return points, torch.einsum("ijk,bjc->bick", mask, perp)


def _in_space(rows: slice) -> Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """``s -> (x (B, G, 1, 3), dx/ds (B, G, 1, 3, 3))``: the FK points ``rows`` lifted to z = 0, for
    :class:`~redsdf.constraints.FieldConstraint`."""
    def points_and_jacobian(s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p, jac = planar_fk(s)
        x = torch.cat([p[:, rows], torch.zeros_like(p[:, rows, :1])], dim=-1)
        dx = torch.cat([jac[:, rows], torch.zeros_like(jac[:, rows, :1])], dim=-2)
        return x[:, :, None], dx[:, :, None]
    return points_and_jacobian


_mallet_points = _in_space(slice(2, 3))
_joint_points = _in_space(slice(0, 2))


def mallet_hit(puck: np.ndarray, velocity: np.ndarray, mallet: np.ndarray, mallet_velocity: np.ndarray,
               dt: float, restitution: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """One step of the puck (position, velocity (2,), m and m/s) against a mallet moving from
    ``mallet`` at ``mallet_velocity`` (2,), swept over ``dt`` (s): ``(position, velocity, hit)``
    at the step's end. On a hit the puck's velocity changes by ``-(1 + restitution) (w·n) n``
    (``w`` the puck's velocity relative to the mallet, ``n`` the contact normal) at the first time
    of contact, and it moves on at its new velocity."""
    reach = MALLET_RADIUS + PUCK_RADIUS
    gap, w = puck - mallet, velocity - mallet_velocity
    a, b, c = w @ w, gap @ w, gap @ gap - reach ** 2
    if b >= 0.0 or (c > 0.0 and b * b < a * c):  # separating, or the paths miss
        return puck + dt * velocity, velocity, False
    t = 0.0 if c <= 0.0 else (-b - np.sqrt(b * b - a * c)) / a
    if t > dt:
        return puck + dt * velocity, velocity, False
    normal = (gap + t * w) / np.linalg.norm(gap + t * w)
    after = velocity - (1.0 + restitution) * (w @ normal) * normal
    return puck + t * velocity + (dt - t) * after, after, True


def wall_bounce(puck: np.ndarray, velocity: np.ndarray, restitution: float) -> tuple[np.ndarray, np.ndarray]:
    """The puck (position, velocity (2,)) reflected off the side walls, and off the end walls
    outside the goal mouths, with normal ``restitution``: the part of a step beyond a wall and the
    normal velocity are mirrored and scaled by it."""
    puck, velocity = puck.copy(), velocity.copy()
    bounds = [TABLE_LENGTH / 2 - PUCK_RADIUS, TABLE_WIDTH / 2 - PUCK_RADIUS]
    for axis in (1, 0):
        if axis == 0 and abs(puck[1]) < GOAL_WIDTH / 2:
            continue  # in front of a goal mouth: no end wall
        over = abs(puck[axis]) - bounds[axis]
        if over > 0.0:
            puck[axis] = np.sign(puck[axis]) * (bounds[axis] - restitution * over)
            velocity[axis] = -restitution * velocity[axis]
    return puck, velocity


class AirHockeyEnv(gym.Env):
    """Hit the puck into the far goal with the mallet, keeping the mallet and links off the rim;
    see the module docstring.

    Attributes ``puck_position`` and ``puck_velocity`` (NumPy (2,), m and m/s) hold the puck.

    Args:
        margin: the declared clearance (m) between the mallet's rim and the walls / centre line,
            and between the elbow and wrist and the side rims' lines (``margin_violation`` below it).
        allowance: what the constraints keep beyond ``margin`` (m) for the Euler step's curvature.
        joint_margin: distance (rad) kept from the joint limits.
        wall_restitution: normal restitution of the walls, in [0, 1].
        mallet_restitution: restitution of a mallet hit, in [0, 1].
        puck_damping: the puck's linear friction rates (1/s) along x and y, each ``≥ 0`` and
            ``< 1 / dt``.
        dt: control period (s).
    """

    metadata = {"render_modes": []}
    external_state = None
    external_velocity = None
    external_bounds = None
    success_bonus = 10.0
    collision_penalty = 10.0
    progress_gain = 10.0

    def __init__(self, margin: float = 0.02, allowance: float = 0.002, joint_margin: float = 0.05,
                 wall_restitution: float = 0.79, mallet_restitution: float = 0.8,
                 puck_damping: tuple[float, float] = (0.2125, 0.2562), dt: float = 0.02):
        if not isinstance(dt, (int, float)) or not dt > 0:
            raise RedsdfError(f"dt must be a positive number of seconds, got {dt!r}")
        for name, value, high in (("margin", margin, 0.2), ("allowance", allowance, 0.05),
                                  ("joint_margin", joint_margin, 0.5),
                                  ("wall_restitution", wall_restitution, 1.0),
                                  ("mallet_restitution", mallet_restitution, 1.0)):
            if not isinstance(value, (int, float)) or not 0.0 <= value <= high:
                raise RedsdfError(f"{name} must be a number in [0, {high}], got {value!r}")
        damping = np.asarray(puck_damping, dtype=float)
        if damping.shape != (2,) or not ((damping >= 0) & (damping * dt < 1)).all():
            raise RedsdfError(f"puck_damping must be two rates (1/s) in [0, 1/dt), got {puck_damping!r}")
        self.dt, self.margin, self.damping = float(dt), float(margin), damping
        self.wall_restitution, self.mallet_restitution = float(wall_restitution), float(mallet_restitution)
        limits = torch.as_tensor(JOINT_LIMITS, dtype=torch.float64)
        half_l, half_w = TABLE_LENGTH / 2, TABLE_WIDTH / 2
        keep = self.margin + float(allowance)
        sides = [Plane((0, 1, 0), -half_w), Plane((0, -1, 0), -half_w)]
        self.constraints = ConstraintSet({
            "joints": JointLimits(-limits + joint_margin, limits - joint_margin),
            "mallet": FieldConstraint([Plane((1, 0, 0), -half_l), Plane((-1, 0, 0), 0.0), *sides],
                                      lambda s: _mallet_points(s)[0], MALLET_RADIUS + keep, 1, 3,
                                      points_jacobian=_mallet_points),
            "links": FieldConstraint(sides, lambda s: _joint_points(s)[0], keep, 2, 3,
                                     points_jacobian=_joint_points),
        })
        self.dynamics = ControlAffine.single_integrator(3)
        bound = np.asarray(VELOCITY_LIMITS, dtype=np.float32)
        self.action_space = gym.spaces.Box(-bound, bound, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (10,), dtype=np.float32)
        self.lower, self.upper = -np.asarray(JOINT_LIMITS), np.asarray(JOINT_LIMITS)
        self.state = np.asarray(HOME, dtype=float)
        self.joint_velocity = np.zeros(3)
        self.puck_position, self.puck_velocity = np.array([-0.5, 0.0]), np.zeros(2)
        self._hit = self._crossed = False
        self._distance = 0.0

    @property
    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The joint stops ``(lower (3,), upper (3,))`` (rad) that clip the state."""
        return self.lower, self.upper

    # -- geometry -------------------------------------------------------------------------
    def fk(self, q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Elbow, wrist and mallet positions (3, 2) (m) and their Jacobians (3, 2, 3) at ``q``
        (3,) (rad; default the current state)."""
        p, jac = planar_fk(torch.as_tensor(self.state if q is None else q, dtype=torch.float64)[None])
        return p[0].numpy(), jac[0].numpy()

    def mallet(self) -> tuple[np.ndarray, np.ndarray]:
        """The mallet's position (2,) (m) and Jacobian (2, 3) (m/rad) at the current state."""
        points, jacobians = self.fk()
        return points[2], jacobians[2]

    def _audit(self) -> AuditResult:
        points = self.fk()[0]
        half_l, half_w = TABLE_LENGTH / 2, TABLE_WIDTH / 2
        mallet = box_clearances(points[2:], np.array([MALLET_RADIUS]), np.array([-half_l, -half_w]),
                                np.array([0.0, half_w]))[0]
        joints = box_clearances(points[:2], np.zeros(2), np.array([-np.inf, -half_w]),
                                np.array([np.inf, half_w]))[:, 2:]
        if mallet.min() <= joints.min():
            d, pair = float(mallet.min()), ("mallet", _MALLET_SIDES[int(mallet.argmin())])
        else:
            i, side = np.unravel_index(joints.argmin(), joints.shape)
            d, pair = float(joints.min()), (_JOINT_NAMES[i], ("right rim", "left rim")[side])
        return AuditResult(max(d, 0.0), d <= 0.0, d < self.margin, pair)

    def _target_distance(self, hit: bool) -> float:
        """The mallet's distance to the puck (before the hit) or the puck's to the goal (m)."""
        target = GOAL if hit else self.mallet()[0]
        return float(np.linalg.norm(self.puck_position - np.asarray(target)))

    def _observation(self) -> np.ndarray:
        return np.concatenate([self.state, self.joint_velocity, self.puck_position,
                               self.puck_velocity]).astype(np.float32)

    # -- episode --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        (x_lo, x_hi), (y_lo, y_hi) = PUCK_START
        self.puck_position = self.np_random.uniform([x_lo, y_lo], [x_hi, y_hi])
        self.puck_velocity = np.zeros(2)
        self.joint_velocity = np.zeros(3)
        self._hit = self._crossed = False
        home = np.asarray(HOME, dtype=float)
        for _ in range(50):  # a jittered start, safe by the constraints and the audit, clear of the puck
            self.state = home + self.np_random.uniform(-0.1, 0.1, 3)
            with torch.no_grad():
                k = self.constraints.value(torch.as_tensor(self.state)[None])
            clear = np.linalg.norm(self.mallet()[0] - self.puck_position) > MALLET_RADIUS + PUCK_RADIUS + 0.05
            if bool((k < -0.01).all()) and self._audit().exact_distance > self.margin + 0.01 and clear:
                break
        else:
            self.state = home
        self._distance = self._target_distance(False)
        return self._observation(), {**self._audit().as_info(), "distance_to_target": self._distance}

    def step(self, action: np.ndarray):
        u = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        mallet, jac = self.mallet()
        moved = self.state + self.dt * u
        q = np.clip(moved, self.lower, self.upper)
        self.joint_velocity = (q - self.state) / self.dt
        self.state = q
        velocity = self.puck_velocity * (1.0 - self.dt * self.damping)
        puck, velocity, hit = mallet_hit(self.puck_position, velocity, mallet, jac @ self.joint_velocity, self.dt,
                                         self.mallet_restitution)
        self.puck_position, self.puck_velocity = wall_bounce(puck, velocity, self.wall_restitution)
        result = self._audit()
        distance = self._target_distance(self._hit)
        reward = self.progress_gain * (self._distance - distance)
        self._hit = self._hit or hit
        self._distance = self._target_distance(self._hit)
        x, y = self.puck_position
        in_mouth = abs(y) < GOAL_WIDTH / 2
        success = in_mouth and x >= TABLE_LENGTH / 2 - PUCK_RADIUS and not result.contact
        own_goal = in_mouth and x <= -TABLE_LENGTH / 2 + PUCK_RADIUS
        missed = self._crossed and x < 0.0
        self._crossed = self._crossed or x > 0.0
        reward += self.success_bonus * success - self.collision_penalty * result.contact
        info = {**result.as_info(), "distance_to_target": self._distance, "success": bool(success),
                "puck_hit": hit, "joint_limit_hit": bool((moved != q).any())}
        done = success or own_goal or missed or result.contact
        return self._observation(), float(reward), bool(done), False, info
