"""The final policy's evaluation and SPF / DSPF's calibration, on a corridor whose outcome is known exactly."""

import gymnasium as gym
import numpy as np
import pytest

from redsdf.critics import SafeProbabilityCritic
from redsdf.errors import RedsdfError
from redsdf.rl.constrained_sac import SafeProbabilityTerm
from redsdf.rl.evaluation import evaluate_final_policy, safe_probability_calibration

WALL = 6


class Corridor(gym.Env):
    """x starts at 0 and moves one cell a step, forward for an action > 0, else back (not below 0);
    cells x >= WALL are inside the margin (the audit's margin violation), x >= WALL + 2 a contact."""

    observation_space = gym.spaces.Box(-1.0, 100.0, (1,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0
        return self._obs(), self._info()

    def step(self, action):
        self.x = self.x + 1 if float(action[0]) > 0 else max(0, self.x - 1)
        return self._obs(), 1.0, False, False, self._info()

    def _obs(self):
        return np.array([self.x], dtype=np.float32)

    def _info(self):
        return {"margin_violation": self.x >= WALL, "contact": self.x >= WALL + 2, "success": False}


class Forward:
    """An SB3-like model that always drives forward."""

    class policy:  # noqa: N801  (SB3's attribute name)
        @staticmethod
        def scale_action(action):
            return np.asarray(action)

    def predict(self, obs, deterministic=False):
        return np.ones(1, dtype=np.float32), None


def test_the_final_policy_is_evaluated_deterministically_and_its_violations_counted():
    env = gym.wrappers.TimeLimit(Corridor(), max_episode_steps=10)
    out = evaluate_final_policy(Forward(), env, episodes=3, seed=0)
    # each episode: 10 steps, x = 1..10, violating from x = 6 (5 steps), in contact from x = 8 (3 steps)
    assert out["steps"] == 30 and out["violation_rate"] == pytest.approx(15 / 30)
    assert out["contacts"] == 9 and out["violating_episodes"] == 3 and out["mean_return"] == 10.0
    with pytest.raises(RedsdfError, match="evaluation episodes must be a positive integer"):
        evaluate_final_policy(Forward(), env, episodes=0, seed=0)


def test_calibration_observes_one_minus_gamma_to_the_first_unsafe_step():
    env = gym.wrappers.TimeLimit(Corridor(), max_episode_steps=30)
    term = SafeProbabilityTerm(SafeProbabilityCritic(1, 1, hidden=(8,), gamma=0.9))
    out = safe_probability_calibration(Forward(), term, env, states=4, rollouts=2, horizon=50, stride=2, bins=1)
    # states at x = 0, 2, 4, 6: forward, the first unsafe state is WALL - x steps away; x = 6 is unsafe itself
    expected = [1 - 0.9 ** (WALL - x) for x in (0, 2, 4)] + [0.0]
    np.testing.assert_allclose(out["observed"], expected, atol=1e-12)
    assert out["cut_rollouts"] == 0 and sum(b["count"] for b in out["bins"]) == 4
    assert [b["count"] for b in out["bins"]] == [4]  # one bin: the ECE is the gap of the means
    assert out["ece"] == pytest.approx(abs(np.mean(out["predicted"]) - np.mean(expected)))
    with pytest.raises(RedsdfError, match="calibration rollouts must be a positive integer"):
        safe_probability_calibration(Forward(), term, env, rollouts=0)
