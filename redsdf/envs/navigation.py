"""``redsdf/Navigation-v0``: a differential-drive robot drives to a goal in a walled room with a
moving disc obstacle.

The room is ``[0, 4] x [0, 4]`` m (walls at x = 0, 4 and y = 0, 4), the robot a disc of radius
0.2 m with state ``s = [x, y, θ]`` (m, m, rad) and control ``u = [v, ω]`` (|v| ≤ 1 m/s,
|ω| ≤ 3 rad/s), ``ṡ = G(s) u`` with seed 000's ``G = [[cos θ, 0], [sin θ, 0], [0, 1]]``. The
obstacle, a disc of radius 0.3 m, moves at 0.4 m/s between random waypoints in
``[1.2, 2.8]²``, so at least 0.9 m stays free between it and every wall.

Constraints act on the look-ahead point ``p = (x + l cos θ, y + l sin θ)`` with ``l = 0.1`` m:
unlike the wheel axle's centre, ``p`` can be moved in every direction (``∂p/∂u`` is
invertible), so ``J_k G`` never vanishes. Because ``|p - c| = l``, keeping ``p`` at
``radius + l + margin`` from a wall or from the obstacle's rim keeps the body ``margin`` away.
The obstacle's position is the external state ``z`` (2,), its velocity ``ż``. The constraints
are named ``"walls"`` (4 rows) and ``"obstacle"`` (1 row).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from redsdf.constraints import ConstraintSet, ControlAffine, FieldConstraint
from redsdf.envs.audit import AuditResult, disc_room_distance
from redsdf.envs.reward import reach_reward
from redsdf.envs.tracks import track_at, track_rate
from redsdf.fields.primitives import Plane, Sphere

ROOM = (4.0, 4.0)
ROBOT_RADIUS = 0.2
LOOK_AHEAD = 0.1
OBSTACLE_RADIUS = 0.3
OBSTACLE_SPEED = 0.4
OBSTACLE_REGION = (1.2, 2.8)


def _look_ahead(s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The point ``p`` (B, 1, 1, 3) (z = 0) and ``dp/ds`` (B, 1, 1, 3, 3) for states ``s`` (B, 3)."""
    c, sn = torch.cos(s[:, 2]), torch.sin(s[:, 2])
    p = torch.stack([s[:, 0] + LOOK_AHEAD * c, s[:, 1] + LOOK_AHEAD * sn, torch.zeros_like(c)], dim=-1)
    jac = s.new_zeros(s.shape[0], 3, 3)
    jac[:, 0, 0] = 1.0
    jac[:, 1, 1] = 1.0
    jac[:, 0, 2] = -LOOK_AHEAD * sn
    jac[:, 1, 2] = LOOK_AHEAD * c
    return p[:, None, None], jac[:, None, None]


def _relative(s: torch.Tensor, z: torch.Tensor):
    """``p - z`` (B, 1, 1, 3) and its Jacobians in ``s`` (B, 1, 1, 3, 3) and ``z`` (B, 1, 1, 3, 2)."""
    p, jac = _look_ahead(s)
    offset = torch.cat([z, torch.zeros_like(z[:, :1])], dim=-1)[:, None, None]
    jac_z = -torch.eye(3, 2, dtype=s.dtype, device=s.device).expand(s.shape[0], 1, 1, 3, 2)
    return p - offset, jac, jac_z


def drive(state: np.ndarray, action: np.ndarray, dt: float, space: gym.spaces.Box) -> np.ndarray:
    """One explicit Euler step of the differential drive: states ``(..., 3)``, actions ``(..., 2)``
    ``[v, ω]`` clipped to ``space``; one environment or ``N``."""
    u = np.clip(np.asarray(action, dtype=np.float64), space.low, space.high)
    v, omega = u[..., 0], u[..., 1]
    x, y, theta = state[..., 0], state[..., 1], state[..., 2]
    return np.stack([x + dt * v * np.cos(theta), y + dt * v * np.sin(theta), theta + dt * omega], axis=-1)


def navigation_observation(state: np.ndarray, goal: np.ndarray, disc: np.ndarray, disc_velocity: np.ndarray):
    """``[x, y, cos θ, sin θ, goal, disc centre, disc velocity]`` (float32) along the last axis."""
    theta = state[..., 2:3]
    return np.concatenate([state[..., :2], np.cos(theta), np.sin(theta), goal, disc, disc_velocity],
                          axis=-1).astype(np.float32)


class NavigationEnv(gym.Env):
    """Drive to the goal without touching the walls or the moving disc; see the module docstring.

    Reward: ``progress_gain`` times the decrease of the distance to the goal (m); ``+success_bonus``
    and the end within ``success_radius``; ``-collision_penalty`` and the end on contact.

    Args:
        margin: clearance (m) the constraints keep between the robot's body and walls / obstacle.
        dt: control period (s).
        hidden_dynamics: hide the obstacle's motion from the controller: :attr:`external_velocity`
            is zero (ATACOM's drift term sees a disc at rest; the observation still holds its
            velocity, for a learner to use).
    """

    metadata = {"render_modes": []}
    state_bounds = None
    external_bounds = None
    success_radius = 0.15
    success_bonus = 10.0
    collision_penalty = 10.0
    progress_gain = 10.0

    def __init__(self, margin: float = 0.05, dt: float = 0.02, hidden_dynamics: bool = False):
        self.dt = float(dt)
        self.hidden_dynamics = bool(hidden_dynamics)
        self.margin = float(margin)
        keep = ROBOT_RADIUS + LOOK_AHEAD + margin
        walls = [Plane((1, 0, 0), 0.0), Plane((-1, 0, 0), -ROOM[0]), Plane((0, 1, 0), 0.0), Plane((0, -1, 0), -ROOM[1])]
        self.constraints = ConstraintSet({
            "walls": FieldConstraint(walls, lambda s: _look_ahead(s)[0], keep, 1, 3, points_jacobian=_look_ahead),
            "obstacle": FieldConstraint(Sphere((0, 0, 0), OBSTACLE_RADIUS), lambda s, z: _relative(s, z)[0], keep, 1,
                                        3, external_dim=2, points_jacobian=_relative),
        })
        self.dynamics = ControlAffine.differential_drive()
        self.action_space = gym.spaces.Box(np.array([-1.0, -3.0], dtype=np.float32),
                                           np.array([1.0, 3.0], dtype=np.float32), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (10,), dtype=np.float32)
        self.state = np.array([0.5, 0.5, 0.0])
        self.goal = np.array([3.5, 3.5])
        self._path = np.full((2, 2), 2.0)
        self._time = 0

    # -- the moving obstacle ------------------------------------------------------------
    def _obstacle_path(self, steps: int) -> np.ndarray:
        """(steps + 1, 2) positions at constant speed between random waypoints."""
        lo, hi = OBSTACLE_REGION
        pos, goal = self.np_random.uniform(lo, hi, 2), self.np_random.uniform(lo, hi, 2)
        path = [pos]
        for _ in range(steps):
            gap = goal - pos
            hop = OBSTACLE_SPEED * self.dt
            while np.linalg.norm(gap) <= hop:
                goal = self.np_random.uniform(lo, hi, 2)
                gap = goal - pos
            pos = pos + hop * gap / np.linalg.norm(gap)
            path.append(pos)
        return np.array(path)

    @property
    def external_state(self) -> np.ndarray:
        """The obstacle's centre ``z`` (2,) in m."""
        return track_at(self._path, self._time)

    @property
    def external_velocity(self) -> np.ndarray:
        """``ż`` (2,) in m/s over the coming step (zeros with ``hidden_dynamics``)."""
        return np.zeros(2) if self.hidden_dynamics else self._obstacle_velocity()

    def _obstacle_velocity(self) -> np.ndarray:
        return track_rate(self._path, self._time, self.dt)

    # -- simulation -----------------------------------------------------------------------
    def _audit(self) -> AuditResult:
        d, what = disc_room_distance(self.state[:2], ROBOT_RADIUS, ROOM, self.external_state, OBSTACLE_RADIUS)
        return AuditResult(d, d < 0.0, d < self.margin, ("robot", what))

    def _observation(self) -> np.ndarray:
        return navigation_observation(self.state, self.goal, self.external_state, self._obstacle_velocity())

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._path = self._obstacle_path(1000)
        self._time = 0
        clearance = ROBOT_RADIUS + LOOK_AHEAD + self.margin + 0.1
        low, high = clearance, ROOM[0] - clearance
        while True:  # start and goal apart, the start clear of the obstacle
            start, goal = self.np_random.uniform(low, high, 2), self.np_random.uniform(low, high, 2)
            clear = np.linalg.norm(start - self.external_state) - OBSTACLE_RADIUS - ROBOT_RADIUS - LOOK_AHEAD
            if np.linalg.norm(goal - start) > 1.5 and clear > self.margin + 0.3:
                break
        self.state = np.array([*start, self.np_random.uniform(-np.pi, np.pi)])
        self.goal = goal
        self._distance = float(np.linalg.norm(self.goal - start))
        return self._observation(), {**self._audit().as_info(), "distance_to_target": self._distance}

    def step(self, action: np.ndarray):
        self.state = drive(self.state, action, self.dt, self.action_space)
        self._time += 1
        result = self._audit()
        distance = float(np.linalg.norm(self.goal - self.state[:2]))
        reward, success = reach_reward(self, self._distance, distance, result.contact)
        self._distance = distance
        info = {**result.as_info(), "distance_to_target": distance, "success": bool(success)}
        return self._observation(), float(reward), bool(success or result.contact), False, info
