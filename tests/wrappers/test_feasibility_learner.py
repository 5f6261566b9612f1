"""FeasibilityLearner: the critic learns from the transitions that pass, and ATACOM keeps its constraint."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import redsdf.envs  # noqa: F401  (registers the tasks)
from redsdf.constraints import Slack
from redsdf.envs import atacom_settings
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper, FeasibilityLearner, FeasibilitySettings

QUICK = FeasibilitySettings(hidden=(16, 16), batch_size=32, buffer_size=500, learning_starts=50, threshold_warmup=100)


def _navigation(hidden_dynamics=True):
    return gym.make("redsdf/Navigation-v0", hidden_dynamics=hidden_dynamics, max_episode_steps=60)


def test_the_learner_records_transitions_trains_and_adapts_its_threshold():
    learner = FeasibilityLearner(_navigation(), QUICK, seed=0)
    assert learner.rows == ("walls", "obstacle") and learner.constraint.external_dim == 2
    before = [p.detach().clone() for p in learner.critic.online.parameters()]
    learner.reset(seed=0)
    for _ in range(180):
        _, _, terminated, truncated, info = learner.step(learner.action_space.sample())
        if terminated or truncated:
            learner.reset()
    assert learner.transitions == 180 and learner.updates == 180 - 50
    assert any(not torch.equal(a, b) for a, b in zip(before, learner.critic.online.parameters()))
    x, k = learner._observe()
    np.testing.assert_allclose(x, np.concatenate([learner.task.state, learner.task.external_state]))
    # the walls' cost row is the largest of the four wall rows
    s = torch.as_tensor(learner.task.state)[None]
    assert k[0] == pytest.approx(float(learner.task.constraints["walls"](s).max()))
    assert "feasibility_threshold" in info


def test_atacom_keeps_the_learned_constraint_beside_the_known_ones():
    learner = FeasibilityLearner(_navigation(), QUICK, seed=0)
    settings = atacom_settings("navigation")
    settings["slack"] = {"walls": Slack("exp", beta=30.0), "obstacle": Slack("exp", beta=30.0),
                         "feasibility": Slack("exp", beta=30.0)}
    env = ATACOMWrapper(learner, extra_constraints={"feasibility": learner.constraint}, **settings)
    assert env.atacom.constraints.names == ("walls", "obstacle", "feasibility")
    env.reset(seed=1)
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert not info["contact"]
        if terminated or truncated:
            env.reset()
    with pytest.raises(RedsdfError, match="names of the task's own"):
        ATACOMWrapper(learner, extra_constraints={"walls": learner.constraint}, **atacom_settings("navigation"))


def test_hidden_dynamics_hide_the_obstacle_velocity_from_the_controller_only():
    shown, hidden = _navigation(False).unwrapped, _navigation(True).unwrapped
    for env in (shown, hidden):
        env.reset(seed=3)
        env.step(np.zeros(2, dtype=np.float32))
    assert np.abs(shown.external_velocity).max() > 0 and not hidden.external_velocity.any()
    np.testing.assert_allclose(hidden._observation(), shown._observation())
    with pytest.raises(RedsdfError, match="use one of them"):
        gym.make("redsdf/HRI-v0", hidden_dynamics=True, look_ahead=0.1)


def test_bad_settings_fail_in_one_line():
    with pytest.raises(RedsdfError, match="batch_size must be a positive integer"):
        FeasibilitySettings(batch_size=0)
    learner = FeasibilityLearner(_navigation(), QUICK)
    with pytest.raises(RedsdfError, match="call reset"):
        learner.step(np.zeros(2, dtype=np.float32))


def test_a_sampled_batch_holds_stored_transitions_and_none_before_the_first():
    learner = FeasibilityLearner(_navigation(), QUICK, seed=0)
    with pytest.raises(RedsdfError, match="no transition stored yet"):
        learner.sample_batch()
    learner.reset(seed=0)
    for _ in range(5):
        learner.step(learner.action_space.sample())
    batch = learner.sample_batch()
    assert batch.state.shape == (QUICK.batch_size, 5) and batch.k.shape == (QUICK.batch_size, 2)
    stored = {tuple(row) for row in learner._x[:5]}
    assert all(tuple(row) in stored for row in batch.state.numpy())
