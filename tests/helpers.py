"""Helpers shared by the tests: the finite-difference Jacobian every Jacobian test checks against,
small analytic fields with known distances, and a fake task of the SCT task protocol."""

import gymnasium as gym
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from redsdf.fields.base import DistanceField
from redsdf.sct.se3 import displace, make_pose


def fd_jacobian(fn, x: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """Central finite differences of ``fn`` in the last dimension of ``x`` ``(..., D)``: ``(*fn(x).shape, D)``.

    For a batched ``fn(x) (B, N)`` of ``x`` ``(B, D)`` that is the Jacobian ``(B, N, D)``; for a
    field ``d(x) (P,)`` of points ``(P, 3)``, the gradient ``(P, 3)``. Use float64 inputs.
    """
    cols = []
    for i in range(x.shape[-1]):
        step = torch.zeros_like(x)
        step[..., i] = h
        cols.append((fn(x + step) - fn(x - step)) / (2 * h))
    return torch.stack(cols, dim=-1)


def stochastic_matrix(n: int, seed: int) -> torch.Tensor:
    """A random row-stochastic ``(n, n)`` float64 transition matrix, skewed so transitions differ."""
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, n, generator=g, dtype=torch.float64) ** 2
    return p / p.sum(1, keepdim=True)


class MovingSphere(DistanceField):
    """A sphere of radius 0.1 whose centre is the configuration: d(x, q) = |x - (q0, q1, 0)| - 0.1."""

    q_dim = 2

    def distance(self, x, q=None):
        centre = torch.cat([q, torch.zeros_like(q[..., :1])], dim=-1)
        return torch.linalg.vector_norm(x - centre, dim=-1) - 0.1


class FakeToolTask(gym.Env):
    """A tiny task of the SCT task protocol: its ideal Cartesian controller moves the tool exactly by
    ``twist · dt`` each step (so a wrapper's commanded pose is reached when the twist fits the bounds).

    Task frame origin = the target. A force ``(0, 0, stiffness (floor - z))`` N acts below ``floor``
    (m). ``r_T`` = +200 and termination once the tool origin is within ``success_radius`` (m) of the
    target. Observation: ``[p (3) m, rotvec (3) rad]``.
    """

    def __init__(self, start=(0.3, 0.1, 0.2), dt: float = 0.05, high=(0.2, 0.2, 0.2, 1.0, 1.0, 1.0),
                 fields=None, floor: float = -1.0, stiffness: float = 1000.0, success_radius: float = 0.0):
        self.dt, self.floor, self.stiffness, self.success_radius = dt, floor, stiffness, success_radius
        self.start = np.asarray(start, dtype=np.float64)
        self.action_space = gym.spaces.Box(-np.asarray(high, np.float32), np.asarray(high, np.float32))
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (6,), dtype=np.float64)
        self.sct_fields = {} if fields is None else dict(fields)
        self.tool_pose = make_pose(self.start)
        self.commands: list[np.ndarray] = []

    @property
    def tool_force(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.stiffness * max(self.floor - self.tool_pose[2, 3], 0.0)])

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.tool_pose[:3, 3], Rotation.from_matrix(self.tool_pose[:3, :3]).as_rotvec()])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.tool_pose = make_pose(self.start)
        return self._obs(), {}

    def step(self, action):
        twist = np.asarray(action, dtype=np.float64)
        self.commands.append(twist)
        self.tool_pose = displace(self.tool_pose, twist * self.dt)
        success = bool(np.linalg.norm(self.tool_pose[:3, 3]) < self.success_radius)
        r_terminal = 200.0 if success else 0.0
        scaled = twist / self.action_space.high
        info = {"terminal_reward": r_terminal, "success": success, "collision": False}
        return self._obs(), r_terminal - float(scaled @ scaled), success, False, info
