"""The native vector tasks: N environments as one batch, against N single tasks stepped alike.

The reference is gymnasium's ``SyncVectorEnv`` over the single tasks (``make_vec(...,
vectorization_mode="sync")`` with same-step autoreset): the same seeding (``seed + i``), the
same autoreset and info layout. Floats are compared to 1e-12 rather than bitwise: the vector
tasks' batched forward kinematics (``(N, 7)``) and norms over an axis may round in another order
than the single tasks' ``(7,)`` calls (on this machine they agree bitwise).
"""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

import redsdf.envs  # noqa: F401  (registers the tasks)
from redsdf.envs.arm import VECTOR_FIELD_SCREEN
from redsdf.envs.vector import HRIVectorEnv, NavigationVectorEnv, ShelfVectorEnv, TableVectorEnv
from redsdf.errors import RedsdfError

IDS = {"navigation": "redsdf/Navigation-v0", "table": "redsdf/Table-v0", "shelf": "redsdf/Shelf-v0",
       "hri": "redsdf/HRI-v0"}
FLAGS = ("contact", "margin_violation", "success")


def _pair(task: str, n: int, steps: int, **kwargs):
    native = gym.make_vec(IDS[task], num_envs=n, max_episode_steps=steps, **kwargs)
    reference = gym.make_vec(IDS[task], num_envs=n, max_episode_steps=steps, vectorization_mode="sync",
                             vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs)
    return native, reference


def _same_infos(native: dict, reference: dict) -> None:
    """Every key of the reference info (masks, flags exactly; distances where the native one is exact)."""
    for key, value in reference.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = reference[f"_{key}"]
        np.testing.assert_array_equal(native[f"_{key}"], mask, err_msg=key)
        if key in FLAGS or key == "joint_limit_hit":
            np.testing.assert_array_equal(native[key][mask], value[mask], err_msg=key)
        elif key == "exact_distance":
            exact = mask & ~native["exact_distance_is_bound"]
            np.testing.assert_allclose(native[key][exact], value[exact], rtol=0, atol=1e-12)
            bound = mask & native["exact_distance_is_bound"]
            assert (native[key][bound] <= value[bound] + 1e-12).all()
        elif key == "closest_pair":
            exact = mask & ~native["exact_distance_is_bound"]
            assert list(native[key][exact]) == list(value[exact])
        else:
            np.testing.assert_allclose(native[key][mask], value[mask], rtol=0, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("task,steps", [("navigation", 40), ("table", 25), ("shelf", 25), ("hri", 20)])
def test_vector_task_reproduces_single_tasks(task, steps):
    native, reference = _pair(task, 3, steps)
    assert native.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, info = native.reset(seed=7)
    ref_obs, ref_info = reference.reset(seed=7)
    np.testing.assert_allclose(obs, ref_obs, rtol=0, atol=1e-6)
    _same_infos(info, ref_info)
    rng = np.random.default_rng(0)
    done = 0
    for _ in range(2 * steps + 5):  # through at least two autoresets of every environment
        actions = (rng.uniform(-1, 1, native.action_space.shape) * native.single_action_space.high).astype(np.float32)
        obs, reward, terminated, truncated, info = native.step(actions)
        ref_obs, ref_reward, ref_terminated, ref_truncated, ref_info = reference.step(actions)
        np.testing.assert_allclose(obs, ref_obs, rtol=0, atol=1e-6)
        np.testing.assert_allclose(reward, ref_reward, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(terminated, ref_terminated)
        np.testing.assert_array_equal(truncated, ref_truncated)
        _same_infos(info, ref_info)
        ended = terminated | truncated
        if ended.any():
            done += int(ended.sum())
            np.testing.assert_array_equal(info["_final_obs"], ref_info["_final_obs"])
            for i in np.flatnonzero(ended):
                np.testing.assert_allclose(info["final_obs"][i], ref_info["final_obs"][i], rtol=0, atol=1e-6)
            _same_infos(info["final_info"], ref_info["final_info"])
    assert done >= 6


def test_autoreset_same_step():
    env = gym.make_vec(IDS["navigation"], num_envs=2, max_episode_steps=3)
    env.reset(seed=0)
    for _ in range(2):
        _, _, _, truncated, info = env.step(np.zeros((2, 2), dtype=np.float32))
        assert not truncated.any() and "final_obs" not in info
    obs, _, _, truncated, info = env.step(np.zeros((2, 2), dtype=np.float32))
    assert truncated.all() and info["_final_obs"].all()
    # the last observation is the old episode's, the returned one the new episode's first
    assert all(not np.allclose(info["final_obs"][i], obs[i]) for i in range(2))
    assert info["final_info"]["_success"].all() and not info["_success"].any()
    assert (env._elapsed == 0).all()


@pytest.mark.parametrize("vector_class", [ShelfVectorEnv, HRIVectorEnv])
def test_screened_audit_is_exact_where_it_matters(vector_class):
    """Over the whole joint range (many contacts with the shelf, the table, the human at random
    moments of its motion): the batched screen's flags are the per-environment fcl audit's; its
    distance is exact or a flagged lower bound at least the margin."""
    task = vector_class(num_envs=1).template
    task.reset(seed=0)
    rng = np.random.default_rng(1)
    q = rng.uniform(task.lower, task.upper, (60, 7))
    poses = task.robot.fk(torch.as_tensor(q)).numpy()
    bodies = [] if vector_class is ShelfVectorEnv else [task._poses[rng.integers(0, len(task._poses), 60)]]
    batch = task.audit.check_batch(poses, bodies)
    exact = []
    for i, pose in enumerate(poses):
        task.robot_links.place(pose)
        for body, placed in zip(task.audit.bodies, bodies):
            body.place(placed[i])
        exact.append(task.audit.check())
    np.testing.assert_array_equal(batch.contact, [r.contact for r in exact])
    np.testing.assert_array_equal(batch.margin_violation, [r.margin_violation for r in exact])
    distance = np.array([r.exact_distance for r in exact])
    assert batch.contact.any() and batch.bound.any() and not batch.bound.all()
    np.testing.assert_allclose(batch.exact_distance[~batch.bound], distance[~batch.bound], rtol=0, atol=1e-12)
    assert (batch.exact_distance[batch.bound] <= distance[batch.bound]).all()
    assert (batch.exact_distance[batch.bound] >= task.margin).all()
    full = task.audit.check_batch(poses, bodies, exact=True)
    assert not full.bound.any()
    np.testing.assert_allclose(full.exact_distance, distance, rtol=0, atol=1e-12)


def test_batched_safe_task_members():
    env = gym.make_vec(IDS["navigation"], num_envs=4)
    env.reset(seed=0)
    assert isinstance(env, NavigationVectorEnv)
    assert env.state.shape == (4, 3) and env.external_state.shape == (4, 2) and env.external_velocity.shape == (4, 2)
    k = env.constraints.value(torch.as_tensor(env.state), torch.as_tensor(env.external_state))
    assert k.shape == (4, 5) and (k < 0).all()
    table = gym.make_vec(IDS["table"], num_envs=2)
    assert isinstance(table, TableVectorEnv) and table.external_state is None and table.state.shape == (2, 7)
    assert table.constraints["table"].screen_beyond == VECTOR_FIELD_SCREEN  # the batch runs the net near the table
    assert gym.make_vec(IDS["table"], num_envs=2, field_screen=None).constraints["table"].screen_beyond is None
    assert gym.make(IDS["table"]).unwrapped.constraints["table"].screen_beyond is None  # the single task is exact


def test_bad_input():
    with pytest.raises(RedsdfError, match="num_envs"):
        gym.make_vec(IDS["navigation"], num_envs=0)
    env = gym.make_vec(IDS["navigation"], num_envs=2)
    with pytest.raises(RedsdfError, match="seeds"):
        env.reset(seed=[1, 2, 3])
    env.reset(seed=0)
    with pytest.raises(RedsdfError, match="shape"):
        env.step(np.zeros(2, dtype=np.float32))


def test_bench_vector_writes_its_document(tmp_path):
    from redsdf.cli import main
    from redsdf.evaluation.vector import parse_envs

    assert main(["bench", "vector", "--task", "navigation", "--envs", "1,2", "--steps", "3", "--no-profile",
                 "--output-dir", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "vector_navigation.json").read_text())
    assert [row["num_envs"] for row in doc["envs"]] == [1, 2] and (tmp_path / "vector_navigation.png").exists()
    assert all(0 < row["atacom_share"] < 1 and row["steps_per_s_with_atacom"] > 0 for row in doc["envs"])
    with pytest.raises(RedsdfError, match="envs"):
        parse_envs("1,0")
    assert main(["bench", "vector", "--task", "airhockey", "--envs", "1", "--output-dir", str(tmp_path)]) == 2
    assert main(["bench", "vector", "--task", "navigation", "--exact-field", "--output-dir", str(tmp_path)]) == 2


def test_the_random_action_check_runs_through_the_vector_tasks(tmp_path):
    """``benchmarks.safety_random --envs N``: every environment step counted (the final step of an
    environment that reset in it from ``final_info``), no contact, and its bad input refused."""
    from benchmarks import safety_random

    info = {"contact": np.array([False, False, True]), "_final_info": np.array([False, True, False]),
            "final_info": {"contact": np.array([False, True, False])}}
    assert safety_random._this_step(info, "contact").tolist() == [False, True, True]
    output = tmp_path / "random.json"
    assert safety_random.main(["--tasks", "navigation,table", "--envs", "2", "--steps", "60", "--hold", "5",
                               "--output", str(output)]) == 0
    doc = json.loads(output.read_text())
    assert doc["settings"]["envs"] == 2 and doc["provenance"]["torch_threads"] == 1
    for result in doc["tasks"].values():
        assert result["steps"] == 60 and result["num_envs"] == 2 and result["batched_steps"] == 30
        assert result["contacts"] == 0 and result["margin_violations"] == 0
        closest = result["min_exact_distance_m"]  # None where the audit's screen decided every step
        assert closest is None or closest >= result["declared_margin_m"]
    assert doc["tasks"]["navigation"]["min_exact_distance_m"] is not None  # navigation's audit is exact every step
    for argv, message in ((["--envs", "0"], "at least 1"), (["--envs", "2", "--compile"], "--compile"),
                          (["--envs", "2", "--tasks", "airhockey"], "no vector version")):
        with pytest.raises(RedsdfError, match=message):
            safety_random.main([*argv, "--output", str(tmp_path / "x.json")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["random.json"]
