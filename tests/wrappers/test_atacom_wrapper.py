"""ATACOMWrapper: a gymnasium env whose agent acts in the safe action space."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from redsdf.constraints import ConstraintSet, ControlAffine, FunctionConstraint, JointLimits
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper


class DiscEnv(gym.Env):
    """A point robot (single integrator, velocity control |u_i| ≤ 1) that must stay in the unit
    disc and below y = 0.6; rewarded for reaching a goal outside the safe set."""

    external_state = external_velocity = state_bounds = external_bounds = None

    def __init__(self, dt: float = 0.01):
        self.dt = dt
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (2,), dtype=np.float64)
        disc = FunctionConstraint(lambda s: s.pow(2).sum(-1, keepdim=True) - 1.0, 1, 2)
        self.constraints = ConstraintSet({"disc": disc, "ceiling": JointLimits([-10.0, -10.0], [10.0, 0.6])})
        self.dynamics = ControlAffine.single_integrator(2)
        self.state = np.zeros(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-0.4, 0.4, 2)
        return self.state.copy(), {}

    def step(self, action):
        self.state = self.state + self.dt * np.asarray(action, dtype=np.float64)
        reward = -float(np.linalg.norm(self.state - np.array([1.5, 1.5])))
        unsafe = bool(self.state @ self.state > 1 or self.state[1] > 0.6)
        return self.state.copy(), reward, False, False, {"unsafe": unsafe}


def test_wrapped_env_passes_the_gymnasium_checker():
    env = ATACOMWrapper(DiscEnv(), action_scale=1.0, contraction=10.0)
    check_env(env, skip_render_check=True)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)


def test_random_agent_stays_safe_and_gets_diagnostics():
    env = ATACOMWrapper(DiscEnv(), action_scale=2.0, contraction=10.0)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    worst = -np.inf
    for t in range(2000):
        action = np.array([1.0, 1.0], dtype=np.float32) if t < 300 else env.action_space.sample()
        obs, _, _, _, info = env.step(action)
        worst = max(worst, float(obs @ obs) - 1.0, float(obs[1]) - 0.6)
        assert {"atacom_bounds_violated", "atacom_scale", "atacom_max_violation"} <= set(info)
        assert info["atacom_worst"] in (("disc", "ceiling") if info["atacom_max_violation"] > 0 else ("",))
        assert np.all(np.abs(env.unwrapped.state) < 1.01)
    assert worst < 2e-3
    assert obs[1] > 0.0 or obs[0] > 0.0  # it moved towards the goal corner


def test_control_limits_come_from_the_action_space():
    env = ATACOMWrapper(DiscEnv(), action_scale=5.0)
    assert torch.allclose(env.atacom.control_limits, torch.ones(2))
    env.reset(seed=1)
    u = env.action(np.array([1.0, -1.0], dtype=np.float32))
    assert np.all(np.abs(u) <= 1.0 + 1e-6)


def test_env_without_the_interface_is_rejected():
    class Plain(gym.Env):
        action_space = gym.spaces.Box(-1.0, 1.0, (2,))
        observation_space = gym.spaces.Box(-1.0, 1.0, (2,))

    with pytest.raises(RedsdfError, match="does not implement redsdf.wrappers.SafeTask: it lacks state, dt") as err:
        ATACOMWrapper(Plain())
    assert "\n" not in str(err.value)
    listed = DiscEnv()
    listed.constraints = list(listed.constraints.members)
    with pytest.raises(RedsdfError, match="must be a named ConstraintSet"):
        ATACOMWrapper(listed)
