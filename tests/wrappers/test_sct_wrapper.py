"""SCTWrapper on a fake task of the SCT protocol: the commanded pose, the twist, the rewards, the phase."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from redsdf.errors import RedsdfError
from redsdf.fields.primitives import Plane, Sphere
from redsdf.sct import builtin_template
from redsdf.sct.builtin import THERMOS_CLEARANCE, THERMOS_LENGTH, THERMOS_RADIUS
from redsdf.sct.se3 import displacement, tilt_angle
from redsdf.wrappers import ATACOMWrapper, SCTTask, SCTWrapper
from tests.helpers import FakeToolTask
from tests.wrappers.test_atacom_wrapper import DiscEnv


def pour_fields():
    """A mug well away from the approach and a table at z = -0.3 in the mug tip frame."""
    return {"mug": Sphere(center=(0.0, 0.3, -0.1), radius=0.05), "table": Plane((0.0, 0.0, 1.0), -0.3)}


def test_wrapped_fake_task_passes_the_gymnasium_checker():
    env = SCTWrapper(FakeToolTask(fields=pour_fields()), "pour", reward="shaped")
    check_env(env, skip_render_check=True)
    assert isinstance(env.unwrapped, SCTTask)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
    assert env.observation_space.shape == (6 + 3,)


def test_the_tool_reaches_the_pose_the_template_commands():
    task = FakeToolTask(start=(0.001, 0.002, 0.03))
    env = SCTWrapper(task, "insert")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        before = task.tool_pose.copy()
        a = rng.uniform(-1, 1, 3)
        desired = env.template.step("insert", before, a, task.dt)
        _, _, _, _, info = env.step(a.astype(np.float32))
        assert not info["sct_clipped"]
        np.testing.assert_allclose(task.tool_pose, desired, atol=1e-6)
        np.testing.assert_allclose(task.commands[-1], displacement(before, desired) / task.dt, atol=1e-5)
        assert np.all(np.abs(task.tool_pose[:2, 3]) <= 0.004 + 1e-6)  # inside the 0.8 cm cuboid


def test_a_twist_beyond_the_bounds_is_scaled_keeping_its_direction():
    task = FakeToolTask(start=(0.3, 0.1, 0.2), high=(0.01, 0.01, 0.01, 1.0, 1.0, 1.0), fields=pour_fields())
    env = SCTWrapper(task, "pour")
    env.reset(seed=0)
    a = np.array([1.0, 0.5, -0.2])
    _, _, _, _, info = env.step(a)
    assert info["sct_clipped"]
    command = task.commands[-1]
    assert np.all(np.abs(command) <= task.action_space.high + 1e-7)
    assert np.max(np.abs(command[:3])) == pytest.approx(0.01, rel=1e-6)
    np.testing.assert_allclose(command[:3] / np.linalg.norm(command[:3]), a / np.linalg.norm(a), atol=1e-6)


def test_rewards_are_the_templates_from_the_measured_poses_and_force():
    task = FakeToolTask(start=(0.0, 0.0, -0.004), floor=0.0, stiffness=500.0)
    shaped = SCTWrapper(task, "insert", reward="shaped")
    shaped.reset(seed=0)
    a = np.array([0.2, 0.0, -1.0])
    before = task.tool_pose.copy()
    _, reward, _, _, info = shaped.step(a)
    f = task.tool_force
    assert f[2] > 0
    d0, d1 = abs(before[2, 3] + 0.01), abs(task.tool_pose[2, 3] + 0.01)
    assert reward == pytest.approx(300.0 * (d0 - d1) - a @ a - f @ f / 12.0, rel=1e-9)
    assert info["sct_distance"] == pytest.approx(d1) and info["sct_phase"] == "insert"
    assert info["env_reward"] != reward
    sparse = SCTWrapper(FakeToolTask(start=(0.0, 0.0, 0.02), success_radius=0.05), "insert")
    sparse.reset(seed=0)
    _, reward, terminated, _, info = sparse.step(a)
    assert terminated and info["terminal_reward"] == 200.0
    assert reward == pytest.approx(200.0 - a @ a)


def test_the_phase_one_hot_follows_the_fsm_through_a_pour():
    task = FakeToolTask(start=(0.2, 0.1, 0.1), fields=pour_fields())
    env = SCTWrapper(task, "pour", reward="shaped")
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs[6:], [1, 0, 0])
    seen = [info["sct_phase"]]
    for _ in range(300):
        p = task.tool_pose[:3, 3]
        a = -p / np.linalg.norm(p) * min(1.0, np.linalg.norm(p) / 0.005) if seen[-1] != "pour" else [0, -1, 0]
        obs, reward, _, _, info = env.step(np.asarray(a, dtype=np.float32))
        assert obs[6 + env.template.names.index(info["sct_phase"])] == 1 and obs[6:].sum() == 1
        assert abs(reward) < 10.0  # no jump of the shaping term at the phase changes
        seen.append(info["sct_phase"])
        if info["sct_complete"]:
            break
    assert info["sct_complete"] and abs(tilt_angle(task.tool_pose) - 2.0) < 0.05
    assert list(dict.fromkeys(seen)) == ["translational", "tilt", "pour"]


def test_keep_out_by_name_holds_the_tool_above_the_tasks_table():
    task = FakeToolTask(start=(0.3, 0.0, 0.05), fields={"mug": Sphere((5.0, 5.0, 5.0), 0.1),
                                                         "table": Plane((0.0, 0.0, 1.0), 0.0)})
    env = SCTWrapper(task, "pour")
    env.reset(seed=0)
    for _ in range(40):
        env.step(np.array([0.0, 0.0, -1.0], dtype=np.float32))
    lowest = task.tool_pose[2, 3] - THERMOS_LENGTH  # the thermos' far end, upright
    assert lowest == pytest.approx(THERMOS_RADIUS + THERMOS_CLEARANCE, abs=1e-6)


def test_bad_setups_raise_one_line():
    cases = [
        (lambda: SCTWrapper(gym.make("Pendulum-v1"), "pour"), "does not implement redsdf.wrappers.SCTTask"),
        (lambda: SCTWrapper(FakeToolTask(), "pour"), "keep-out field 'mug' is not among"),
        (lambda: SCTWrapper(FakeToolTask(), "insert", reward="dense"), "reward must be one of"),
        (lambda: SCTWrapper(FakeToolTask(), "stir"), "unknown built-in"),
        (lambda: SCTWrapper(ATACOMWrapper(DiscEnv(), contraction=10.0), "insert"), "cannot wrap an ATACOMWrapper"),
    ]
    for build, text in cases:
        with pytest.raises(RedsdfError, match=text) as err:
            build()
        assert "\n" not in str(err.value)


def test_a_mapping_period_other_than_the_tasks_is_refused():
    from dataclasses import replace
    insert = builtin_template("insert")
    phase = replace(insert.phases[0], mapping=replace(insert.phases[0].mapping, dt=0.1))
    with pytest.raises(RedsdfError, match=r"phases\[0\].mapping.dt = 0.1 differs"):
        SCTWrapper(FakeToolTask(dt=0.05), replace(insert, phases=(phase,)))
    SCTWrapper(FakeToolTask(dt=0.1), replace(insert, phases=(phase,)))  # the same period is fine


def test_a_task_without_terminal_reward_in_info_is_named():
    class Silent(FakeToolTask):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            return obs, reward, terminated, truncated, {}

    env = SCTWrapper(Silent(start=(0.0, 0.0, 0.02)), "insert")
    env.reset(seed=0)
    with pytest.raises(RedsdfError, match="lacks 'terminal_reward'"):
        env.step(np.zeros(3, dtype=np.float32))
