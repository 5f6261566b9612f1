"""Pour-v0: the Cartesian controller, the balls, the episode ends, the rewards, the SCT fields."""

import gymnasium as gym
import numpy as np
import pytest
import torch
import trimesh
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation

from redsdf.envs import SCT_TASKS, pour
from redsdf.envs.cartesian import CartesianArm, displaced
from redsdf.envs.pour import PourEnv, ball_outcome, euler, shaped_reward
from redsdf.errors import RedsdfError
from redsdf.sct.se3 import displacement


@pytest.fixture(scope="module")
def env():
    return PourEnv()


def _pose(position, angles=(0.0, 0.0, 0.0)) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", angles).as_matrix()
    pose[:3, 3] = position
    return pose


def _go(env, position, roll, max_steps=60, gain=3.0):
    """Servo the tool to ``position`` (mug tip frame) upright but for ``roll`` (rad); stop when there
    or when the episode ends. Returns the last step's (reward, terminated, info)."""
    target = _pose(position, (roll, 0.0, 0.0))
    reward, terminated, info = 0.0, False, {}
    for _ in range(max_steps):
        pose = env.tool_pose
        error = np.concatenate([target[:3, 3] - pose[:3, 3],
                                Rotation.from_matrix(target[:3, :3] @ pose[:3, :3].T).as_rotvec()])
        if np.abs(error).max() < 1e-3:
            break
        action = np.clip(gain * error, env.action_space.low, env.action_space.high)
        _, reward, terminated, _, info = env.step(action)
        if terminated:
            break
    return reward, terminated, info


def test_registered_with_the_protocol_and_seeded(env):
    made = gym.make(SCT_TASKS["pour"][0], reward="shaped")
    assert made.spec.max_episode_steps == SCT_TASKS["pour"][2] == 200
    assert made.action_space.shape == (6,) and made.observation_space.shape == (8,)
    check_env(made.unwrapped, skip_render_check=True)
    first, info = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    other, _ = env.reset(seed=6)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    assert env.observation_space.contains(first) and first[6] == 2 and first[7] == 0
    assert info["exact_distance"] > 0.02 and env.tilt < 0.1
    np.testing.assert_allclose(other[:3], env.tool_pose[:3, 3], atol=1e-6)
    np.testing.assert_allclose(other[3:6], euler(env.tool_pose), atol=1e-6)
    assert env.tool_pose.shape == (4, 4) and np.array_equal(env.tool_force, np.zeros(3))
    assert set(env.sct_fields) == {"mug", "table"} and env.dt == pytest.approx(0.1)
    obs, reward, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
    assert obs.shape == (8,) and isinstance(reward, float) and not (terminated or truncated)
    assert {"terminal_reward", "success", "collision", "spill"} <= set(info)
    assert reward == info["terminal_reward"] == 0.0


def test_the_tip_frame_sits_at_the_centre_of_the_thermos_opening():
    mesh, tip = pour.thermos_mesh(), pour.tool_offset()
    along = lambda z: tip[:3, :3] @ np.array([0.0, 0.0, z]) + tip[:3, 3]  # noqa: E731
    depth = trimesh.proximity.signed_distance(mesh, np.stack([along(0.0), along(-0.01), along(0.01)]))
    np.testing.assert_allclose(depth, [0.0, 0.01, -0.01], atol=1e-9)  # trimesh: positive inside
    local = (mesh.vertices - tip[:3, 3]) @ tip[:3, :3]  # the mesh in the tip frame: a can below the opening
    np.testing.assert_allclose([local[:, 2].min(), local[:, 2].max()], [-pour.THERMOS_LENGTH, 0.0], atol=1e-12)
    assert np.hypot(local[:, 0], local[:, 1]).max() == pytest.approx(pour.THERMOS_RADIUS)


def test_bad_arguments_are_refused():
    with pytest.raises(RedsdfError, match="reward"):
        PourEnv(reward="dense")
    with pytest.raises(RedsdfError, match="multiple"):
        PourEnv(dt=0.015)


def test_the_controller_tracks_a_twist(env):
    env.reset(seed=2)
    twist = np.array([0.05, -0.04, 0.03, 0.2, -0.1, 0.3])
    for _ in range(3):
        before = env.tool_pose
        env.step(twist.astype(np.float32))
        after = env.tool_pose
        np.testing.assert_allclose(after[:3, 3] - before[:3, 3], twist[:3] * env.dt, atol=5e-4)
        turned = Rotation.from_matrix(after[:3, :3] @ before[:3, :3].T).as_rotvec()  # ω in task axes
        np.testing.assert_allclose(turned, twist[3:] * env.dt, atol=2e-3)


def test_the_null_space_pull_leaves_the_tool_where_it_is(env):
    rest = env.nominal + np.array([0.3, 0.0, -0.3, 0.0, 0.3, 0.0, 0.0])
    arm = _arm(env, rest)
    q = env.nominal.copy()
    start = arm.tool(q)[0]
    for _ in range(100):
        q, velocity = arm.advance(q, np.zeros(6))
        assert np.abs(velocity).max() < 1e-9
    np.testing.assert_allclose(arm.tool(q)[0], start, atol=1e-4)
    assert np.linalg.norm(q - rest) < 0.8 * np.linalg.norm(env.nominal - rest)  # only its null-space part can go
    followed = env.nominal.copy()
    for _ in range(10):  # the same second in steps of 0.1 s
        followed, velocity = arm.follow(followed, np.zeros(6), 0.1)
        assert np.abs(velocity).max() < 1e-3
    np.testing.assert_allclose(arm.tool(followed)[0], start, atol=1e-4)
    np.testing.assert_allclose(followed, q, atol=0.02)


def test_displaced_moves_the_origin_along_v_and_turns_about_it():
    pose = _pose((0.1, -0.2, 0.3), (0.3, -0.2, 0.5))
    twist = np.array([0.1, 0.0, -0.2, 0.0, 0.0, 0.5])
    moved = displaced(pose, twist, np.array([0.0, 0.2, 0.4]))
    assert moved.shape == (3, 4, 4)
    np.testing.assert_allclose(moved[0], pose, atol=1e-15)
    np.testing.assert_allclose(moved[2, :3, 3], pose[:3, 3] + 0.4 * twist[:3], atol=1e-15)
    np.testing.assert_allclose(moved[2, :3, :3], Rotation.from_euler("z", 0.2).as_matrix() @ pose[:3, :3], atol=1e-12)
    np.testing.assert_allclose(displaced(pose, twist, 0.4), moved[2], atol=1e-15)
    np.testing.assert_allclose(displacement(pose, moved[1]), 0.2 * twist, atol=1e-12)


def _arm(env, rest=None):
    return CartesianArm(env.robot, pour.TOOL_LINK, pour.tool_offset(), pour.task_pose(), pour.CONTROL_DT,
                        rest=env.nominal if rest is None else rest)


def _periods(arm, q, twist, n=10):
    for _ in range(n):
        q = arm.advance(q, twist)[0]
    return q


def test_follow_reaches_the_end_pose_the_100_hz_controller_drifts_around(env):
    env.reset(seed=2)
    arm, q = _arm(env), env.state.copy()
    twist = np.array([0.2, -0.1, 0.15, 0.6, -0.4, 0.8])
    start = arm.tool(q)[0]
    target = displaced(start, twist, 0.1)
    moved, mean = arm.follow(q, twist, 0.1)
    error = displacement(arm.tool(moved)[0], target)
    assert max(np.linalg.norm(error[:3]), np.linalg.norm(error[3:])) < 1e-4
    np.testing.assert_allclose(mean, twist, atol=1e-3)
    controlled = displacement(arm.tool(_periods(arm, q, twist))[0], target)  # explicit Euler: the drift
    assert np.linalg.norm(controlled[:3]) < 2e-3 and np.linalg.norm(controlled[3:]) < 5e-3
    with pytest.raises(RedsdfError, match="multiple of control_dt"):
        arm.follow(q, twist, 0.015)


def test_follow_is_the_100_hz_controller_where_a_joint_limit_is_in_the_way(env):
    arm = _arm(env)
    q = env.nominal.copy()
    q[6] = arm.upper[6]  # joint 7 at its limit; a negative roll turns it further
    twist = np.array([0.0, 0.0, 0.0, -1.0, 0.0, 0.0])
    moved, _ = arm.follow(q, twist, 0.1)
    np.testing.assert_array_equal(moved, _periods(arm, q, twist))
    assert moved[6] == arm.upper[6]


def test_a_scripted_pour_puts_both_balls_in_the_mug(env):
    env.reset(seed=0)
    # above the +y side, tilt towards -y just short of the release, over the mug's opening, tilt on
    for position, roll in [((0.0, 0.2, 0.3), 0.0), ((0.0, 0.2, 0.3), 1.7), ((0.0, 0.1, 0.06), 1.7),
                           ((0.0, 0.0, 0.035), 1.7)]:
        _, terminated, info = _go(env, position, roll)
        assert not terminated and info["balls_in_thermos"] == 2 and env.tilt < pour.BALL_RELEASE_TILT
    reward, terminated, info = _go(env, (0.0, 0.0, 0.035), 1.9)
    assert terminated and info["success"] and info["poured"] == 2 and not info["collision"] and not info["spill"]
    assert info["terminal_reward"] == pour.SUCCESS_REWARD and pour.SUCCESS_REWARD - 6 <= reward <= pour.SUCCESS_REWARD


def test_tilting_far_from_the_mug_spills(env):
    env.reset(seed=1)
    _go(env, (0.0, 0.2, 0.3), 0.0)
    reward, terminated, info = _go(env, (0.0, 0.2, 0.3), 2.0)
    assert terminated and info["spill"] and not info["success"] and not info["collision"]
    assert info["terminal_reward"] == 0.0 and reward <= 0.0


def test_driving_into_the_table_is_a_collision(env):
    env.reset(seed=3)
    _go(env, (0.0, 0.2, 0.3), 0.0)
    for _ in range(30):
        _, reward, terminated, _, info = env.step(np.array([0.0, 0.0, -0.25, 0.0, 0.0, 0.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["collision"] and info["closest_pair"] == ("thermos", "table")
    assert info["terminal_reward"] == pour.COLLISION_REWARD and reward == pytest.approx(pour.COLLISION_REWARD - 1.0)


def test_ball_flight_in_closed_form():
    poured, fall = ball_outcome(np.array([0.01, 0.0, 0.05]), np.zeros(3))
    assert poured and fall == pytest.approx(np.sqrt(2 * 0.05 / pour.GRAVITY))
    poured, fall = ball_outcome(np.array([0.0, 0.0, 0.05]), np.array([0.5, 0.0, 0.0]))  # lands 5 cm out
    assert not poured
    poured, _ = ball_outcome(np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 1.0]))  # up and back down
    assert poured
    assert ball_outcome(np.array([0.0, 0.01, -0.02]), np.zeros(3)) == (True, 0.0)  # released inside the cup
    assert ball_outcome(np.array([0.0, 0.08, -0.02]), np.zeros(3)) == (False, 0.0)  # beside it


def test_the_shaped_reward_is_eq_11_to_13():
    # far (j > 4 cm): 15 (0.3 - 0.2) - |0.1| / 4 - a'a
    far = shaped_reward(_pose((0, 0, 0.3)), _pose((0, 0, 0.2), (0.1, 0, 0)), action_cost=0.5, terminal=0.0)
    assert far == pytest.approx(1.5 - 0.1 / 4 - 0.5)
    # near: 15 (0.035 - 0.03) + 0.2 + (20 * 0.1 - 0.02 - 0.03) / 4 + r_T
    near = shaped_reward(_pose((0, 0, 0.035), (1.0, 0, 0)), _pose((0, 0, 0.03), (1.1, 0.02, -0.03)),
                         action_cost=0.0, terminal=200.0)
    assert near == pytest.approx(15 * 0.005 + 0.2 + (2.0 - 0.02 - 0.03) / 4 + 200.0)
    # a yaw across ±π counts its short way round: 0.08 rad, not 2π - 0.08
    wrapped = shaped_reward(_pose((0, 0, 0.3), (0, 0, 3.1)), _pose((0, 0, 0.3), (0, 0, -3.1432)), 0.0, 0.0)
    assert wrapped == pytest.approx(-0.04 / 4, abs=1e-4)


def test_the_env_reports_the_shaped_reward_of_its_poses():
    env = PourEnv(reward="shaped")
    env.reset(seed=4)
    action = np.array([0.1, -0.05, -0.1, 0.3, 0.0, 0.1], dtype=np.float32)
    before = env.tool_pose
    _, reward, _, _, info = env.step(action)
    cost = float(np.sum((action / env.action_space.high) ** 2))
    assert reward == pytest.approx(shaped_reward(before, env.tool_pose, cost, info["terminal_reward"]))


def test_sct_fields_never_overestimate_the_exact_distance(env):
    rng = np.random.default_rng(0)
    local = rng.uniform([-0.15, -0.15, -0.15], [0.15, 0.15, 0.1], (3000, 3))  # mug tip frame
    world = local @ pour.task_pose()[:3, :3].T + pour.task_pose()[:3, 3]
    points = torch.as_tensor(local)
    for name, mesh in (("mug", pour.mug_mesh()), ("table", pour.table_mesh())):
        exact = -trimesh.proximity.signed_distance(mesh, world)  # trimesh: positive inside
        field = env.sct_fields[name](points).numpy()
        outside = exact > 0
        assert (field[outside] <= exact[outside] + 1e-6).all(), name
        assert (field[~outside] <= 1e-6).all(), name
        if name == "table":  # the box is the table: exact outside
            np.testing.assert_allclose(field[outside], exact[outside], atol=1e-6)
