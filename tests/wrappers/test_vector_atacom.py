"""ATACOM over a native vector task: one batched call, the single wrapper's controls, and SB3 on top."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from redsdf.envs import atacom_settings
from redsdf.envs.arm import VECTOR_FIELD_SCREEN
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper, BackupShield, VectorATACOMWrapper

IDS = {"navigation": "redsdf/Navigation-v0", "table": "redsdf/Table-v0", "shelf": "redsdf/Shelf-v0",
       "hri": "redsdf/HRI-v0"}


def _vector(task: str, n: int, **kwargs) -> VectorATACOMWrapper:
    return ATACOMWrapper(gym.make_vec(IDS[task], num_envs=n, **kwargs), **atacom_settings(task, shield=False))


@pytest.mark.parametrize("task", ["navigation", "table", "hri"])
def test_same_controls_as_the_single_wrapper(task):
    """Environment i of the vector wrapper gets the single wrapper's control at the same state and
    action (to 1e-10: the batched linear algebra may round in another order than a batch of 1),
    the single arm tasks given the vector tasks' field screen."""
    n = 3
    env = _vector(task, n)
    screen = {} if task == "navigation" else {"field_screen": VECTOR_FIELD_SCREEN}
    singles = [ATACOMWrapper(gym.make(IDS[task], **screen), **atacom_settings(task, shield=False)) for _ in range(n)]
    assert isinstance(env, VectorATACOMWrapper) and env.action_space.shape == (n, env.atacom.action_dim)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    env.reset(seed=4)
    for i, single in enumerate(singles):
        single.reset(seed=4 + i)
    rng = np.random.default_rng(0)
    for _ in range(15):
        actions = rng.uniform(-1.2, 1.2, env.action_space.shape).astype(np.float32)
        controls = env.actions(actions)
        diagnostics = env.diagnostics
        for i, single in enumerate(singles):
            np.testing.assert_allclose(controls[i], single.action(actions[i]), rtol=0, atol=1e-10)
            for key, value in single.diagnostics.items():
                if isinstance(value, str):
                    assert diagnostics[key][i] == value
                else:
                    np.testing.assert_allclose(diagnostics[key][i], value, rtol=0, atol=1e-10)
        env.env.step(controls)
        for i, single in enumerate(singles):
            single.env.step(controls[i])
        np.testing.assert_allclose(env.env.state, np.stack([s.unwrapped.state for s in singles]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("task", ["navigation", "table", "shelf", "hri"])
def test_constraints_hold_under_random_actions(task):
    env = _vector(task, 4)
    base = env.env
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    worst = -np.inf
    for t in range(80):
        if t % 5 == 0:  # held random actions push into the constraints
            actions = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        _, _, _, _, info = env.step(actions)
        assert not info["contact"].any() and not info["margin_violation"].any()
        assert info["_atacom_scale"].all() and info["atacom_scale"].shape == (4,)
        z = None if base.external_state is None else torch.as_tensor(base.external_state)
        with torch.no_grad():
            worst = max(worst, float(base.constraints.value(torch.as_tensor(base.state), z).max()))
    assert worst < 1e-3


def test_bad_input():
    sync = gym.make_vec(IDS["navigation"], num_envs=2, vectorization_mode="sync")
    with pytest.raises(RedsdfError, match="does not implement"):
        ATACOMWrapper(sync, **atacom_settings("navigation"))
    with pytest.raises(RedsdfError, match="shield"):
        ATACOMWrapper(gym.make_vec(IDS["navigation"], num_envs=2), shield=BackupShield(watch=("obstacle",)))
    native = gym.make_vec(IDS["navigation"], num_envs=2)
    native.state = native.state[0]  # one environment's state where the wrapper needs (N, S)
    with pytest.raises(RedsdfError, match="batched"):
        ATACOMWrapper(native, **atacom_settings("navigation"))
    env = _vector("navigation", 2)
    env.reset(seed=0)
    with pytest.raises(RedsdfError, match="shape"):
        env.step(np.zeros(2, dtype=np.float32))


def test_sb3_adapter_episodes_match_the_vector_env():
    pytest.importorskip("stable_baselines3")
    from redsdf.rl.vector import SB3VectorEnv

    adapter = SB3VectorEnv(_vector("navigation", 3, max_episode_steps=7))
    plain = _vector("navigation", 3, max_episode_steps=7)
    adapter.seed(5)
    obs = adapter.reset()
    plain_obs, _ = plain.reset(seed=5)
    np.testing.assert_array_equal(obs, plain_obs)
    rng = np.random.default_rng(2)
    returns, episodes, adapter_episodes = np.zeros(3), [], []
    for _ in range(16):
        actions = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        obs, reward, done, infos = adapter.step(actions)
        plain_obs, plain_reward, terminated, truncated, info = plain.step(actions)
        np.testing.assert_array_equal(obs, plain_obs)
        np.testing.assert_array_equal(done, terminated | truncated)
        returns += plain_reward
        for i in np.flatnonzero(done):
            episodes.append((i, returns[i]))
            returns[i] = 0.0
            adapter_episodes.append((i, infos[i]["episode"]["r"]))
            assert infos[i]["episode"]["l"] == 7 and infos[i]["TimeLimit.truncated"]
            np.testing.assert_array_equal(infos[i]["terminal_observation"], info["final_obs"][i])
            assert infos[i]["distance_to_target"] == info["final_info"]["distance_to_target"][i]
    assert len(episodes) == 6
    for (i, r), (j, s) in zip(episodes, adapter_episodes):
        assert i == j and s == pytest.approx(r, abs=1e-5)


def test_sac_trains_on_the_adapter():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import SAC

    from redsdf.rl.vector import SB3VectorEnv

    torch.manual_seed(0)
    env = SB3VectorEnv(_vector("table", 4, max_episode_steps=40))
    model = SAC("MlpPolicy", env, learning_starts=100, batch_size=32, seed=0, verbose=0)
    model.learn(300)
    assert model.num_timesteps == 300 and model.n_envs == 4 and len(model.ep_info_buffer) > 0
    with pytest.raises(RedsdfError, match="same-step"):
        SB3VectorEnv(gym.make_vec(IDS["navigation"], num_envs=2, vectorization_mode="sync",
                                  vector_kwargs={"autoreset_mode": AutoresetMode.NEXT_STEP}))


def test_final_info_holds_atacom_diagnostics_of_the_ending_step():
    env = _vector("navigation", 3, max_episode_steps=2)
    env.reset(seed=0)
    actions = np.full((3, 2), 0.3, dtype=np.float32)
    env.step(actions)
    _, _, terminated, truncated, info = env.step(actions)
    done = terminated | truncated
    assert done.all()  # truncated after 2 steps
    last = env.diagnostics
    for key, value in last.items():
        np.testing.assert_array_equal(info["final_info"][f"_{key}"], done)
        np.testing.assert_array_equal(info["final_info"][key], value)  # the ending step's, as at the top level
