"""``redsdf/Insert-v0``: insert a compliantly held square peg into a square hole whose position is uncertain.

Seed 002's grid-clamp placement (Sect. 5.2) as a peg-in-hole task: the robot holds the peg over
the hole it believes in (the nominal hole frame), but the true hole is off by a few millimetres
in x-y (the grasp, the kinematics and the table calibration in the paper), unknown to the policy,
which has to find it by feeling the contact forces. The paper gives no dimensions of the clamp's
pegs; ours (:class:`~redsdf.envs.contact.PegHoleModel`): a 10 mm square peg 30 mm long, a 12 mm
square hole (1 mm clearance per side), 15 mm deep, with a 1.5 mm lead-in chamfer at 45° on its
rim, as real holes (and the clamp's heads) have: pressed down on the chamfer, the peg is pushed
towards the hole's axis and slides in (friction 0.3, below the self-centering limit 1). The hole's
centre is drawn per episode uniformly in ``[-hole_uncertainty, hole_uncertainty]²`` (3 mm by
default, so that it stays inside the paper's 0.8 cm x 0.8 cm SCT cuboid about the nominal axis).
Straight down succeeds within the clearance and the chamfer, 2.5 mm per axis (2.62 mm with the
penalty contact's rounding of the chamfer's outer edge at the leash's 30 N), so for about
(2.62 mm / 3 mm)² ≈ 76 % of the draws; the rest need a search of the last half millimetre, which
the contact force guides (``PegHoleModel(chamfer=0)``: a sharp rim, only within the clearance,
1/9 of the draws).

Frames (the SCT task protocol that :class:`~redsdf.wrappers.SCTWrapper` reads): the task frame
is the nominal hole frame, origin at the centre of the hole's entry on the plate's top face, z up;
the tool is the peg tip (centre of the peg's bottom face), its orientation fixed and equal to the
hole frame's. The true hole frame is the nominal one shifted by :attr:`InsertEnv.hole_offset`
(x-y only), so z is the same in both.

Control: the action is the tool twist ``[v (3) m/s, ω (3) rad/s]`` in the hole frame,
``|v_i| ≤ max_speed`` (2 cm/s), ``|ω_i| ≤ 0.2`` rad/s. The commanded tip position integrates
``v`` (``ω`` is ignored: the orientation is held fixed, as the paper's SCT constrains it); a
Cartesian impedance with penalty contact and Coulomb friction moves the actual peg
(:mod:`redsdf.envs.contact`, its docstring has the model's equations and constants). Period
``dt`` = 0.1 s (the paper's real-robot rate: 9820 steps in about 17 min); 200 steps (20 s) at
most, registered as ``max_episode_steps`` (the paper gives no limit; its learning averaged about
140 steps an episode).

State and observation (float32, 6): ``s_t = [x_t, f_t]``, the tip's position (m) in the nominal
hole frame and the contact force on the peg (N, hole frame, the period's mean: the force/torque
sensor's reading), as in the paper. Each episode starts at rest, ``start_height`` (3 cm) above
the nominal hole's centre.

Rewards (``a`` the clipped action scaled to [-1, 1] per component, all six):

* ``r_T`` = 50 on success (eq. 14), else 0; success: the tip below ``-INSERT_DEPTH`` (1 cm into
  the hole), which ends the episode.
* ``reward="sparse"``: ``r_t = r_T - aᵀa``.
* ``reward="shaped"`` (eq. 15): ``r_t = r_T + 300 (d_{t-1} - d_t) - force_weight f_tᵀ f_t - aᵀa``,
  ``force_weight`` = 1/12 (0 for the paper's runs without force cost), ``d_t = z_t +
  INSERT_DEPTH`` the z distance of the tip to the inserted depth (m), in SI units throughout.
  Eq. 15 is the reward the paper derives from its insertion SCT; it hand-designs no other shaped
  reward for this task, so without an SCT ``"shaped"`` is the same formula.

Info keys of ``step`` (and ``reset``): ``success``, ``collision`` (always False: the paper
defines no damaging contact for this task, and the controller's leash bounds the force, 30 N per
axis by default), ``terminal_reward`` (``r_T``). ``sct_fields`` is empty: a keep-out field of the
plate would forbid the insertion itself; the SCT's constraint here is its cuboid.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from redsdf.envs.contact import CompliantPeg, PegHoleModel
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField

#: inserted: the tip more than this (m) below the plate's top face
INSERT_DEPTH = 0.01
#: the largest angular speed (rad/s) of an action; the rotation is ignored (fixed orientation)
MAX_TURN = 0.2
REWARDS = ("sparse", "shaped")


class InsertEnv(gym.Env):
    """Find the uncertain hole and insert the peg with low force; see the module docstring.

    Args:
        reward: ``"sparse"`` (``r_T - aᵀa``) or ``"shaped"`` (eq. 15).
        hole_uncertainty: half-width (m) of the square the true hole's centre is drawn from.
        start_height: the tip's height (m) above the plate at the start.
        max_speed: the largest tip speed (m/s) per axis of an action.
        force_weight: the weight (1/N²) of ``f_tᵀ f_t`` in the shaped reward.
        dt: control period (s).
        model: the peg, hole, controller and contact constants (default :class:`PegHoleModel`).
    """

    metadata = {"render_modes": []}
    success_reward = 50.0
    progress_gain = 300.0

    def __init__(self, reward: str = "sparse", hole_uncertainty: float = 0.003, start_height: float = 0.03,
                 max_speed: float = 0.02, force_weight: float = 1.0 / 12.0, dt: float = 0.1,
                 model: PegHoleModel | None = None):
        if reward not in REWARDS:
            raise RedsdfError(f"unknown reward {reward!r}: choose from {', '.join(REWARDS)}")
        for name, value, zero_ok in (("hole_uncertainty", hole_uncertainty, True), ("force_weight", force_weight, True),
                                     ("start_height", start_height, False), ("max_speed", max_speed, False),
                                     ("dt", dt, False)):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and (value > 0 or zero_ok and value == 0)):
                raise RedsdfError(f"{name} must be a {'non-negative' if zero_ok else 'positive'} number, got {value!r}")
        self.reward_kind = reward
        self.hole_uncertainty = float(hole_uncertainty)
        self.start_height = float(start_height)
        self.force_weight = float(force_weight)
        self.dt = float(dt)
        self.peg = CompliantPeg(model)
        self.sct_fields: dict[str, DistanceField] = {}
        high = np.array([max_speed] * 3 + [MAX_TURN] * 3, dtype=np.float32)
        self.action_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (6,), dtype=np.float32)
        self._distance = self.start_height + INSERT_DEPTH

    @property
    def tool_pose(self) -> np.ndarray:
        """The peg tip's pose (4, 4) in the nominal hole frame: identity rotation, the actual tip position (m)."""
        return _pose(self.peg.position)

    @property
    def commanded_pose(self) -> np.ndarray:
        """The impedance controller's commanded tip pose (4, 4) in the nominal hole frame."""
        return _pose(self.peg.command)

    @property
    def tool_force(self) -> np.ndarray:
        """The contact force (3,) on the peg (N) in the hole frame, mean over the last period."""
        return self.peg.force.copy()

    @property
    def hole_offset(self) -> np.ndarray:
        """The true hole centre (2,) in the nominal hole frame (m): hidden from the policy."""
        return self.peg.hole.copy()

    def _observation(self) -> np.ndarray:
        return np.concatenate([self.peg.position, self.peg.force]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start at rest over the nominal hole; ``options={"hole_offset": (x, y)}`` (m) places the true hole."""
        super().reset(seed=seed)
        options = options or {}
        if "hole_offset" in options:
            hole = np.asarray(options["hole_offset"], dtype=np.float64)
            if hole.shape != (2,) or not np.all(np.isfinite(hole)):
                raise RedsdfError(f"options['hole_offset'] must be 2 finite numbers (m), got {hole.tolist()!r}")
        else:
            hole = self.np_random.uniform(-self.hole_uncertainty, self.hole_uncertainty, 2)
        self.peg.reset(np.array([0.0, 0.0, self.start_height]), hole)
        self._distance = self.start_height + INSERT_DEPTH
        return self._observation(), {"success": False, "collision": False, "terminal_reward": 0.0}

    def step(self, action: np.ndarray):
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        force = self.peg.step(action[:3], self.dt)
        distance = float(self.peg.position[2]) + INSERT_DEPTH
        success = distance < 0.0
        terminal = self.success_reward * success
        scaled = action / self.action_space.high
        reward = terminal - float(scaled @ scaled)
        if self.reward_kind == "shaped":
            reward += self.progress_gain * (self._distance - distance) - self.force_weight * float(force @ force)
        self._distance = distance
        info = {"success": bool(success), "collision": False, "terminal_reward": float(terminal)}
        return self._observation(), float(reward), bool(success), False, info


def _pose(position: np.ndarray) -> np.ndarray:
    """A (4, 4) pose with identity rotation at ``position`` (3,)."""
    pose = np.eye(4)
    pose[:3, 3] = position
    return pose
