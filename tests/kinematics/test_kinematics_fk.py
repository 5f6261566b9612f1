"""FK against yourdfpy's link poses, and dtype / device / shape handling."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yourdfpy

from redsdf.errors import RedsdfError
from redsdf.kinematics import Robot
from redsdf.kinematics.urdf_assets import model_urdf


def _yourdfpy_poses(path, robot: Robot, q: torch.Tensor) -> np.ndarray:
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    out = np.empty((len(q), len(robot.link_names), 4, 4))
    for b, config in enumerate(q.tolist()):
        urdf.update_cfg(dict(zip(robot.joint_names, config)))
        for i, link in enumerate(robot.link_names):
            out[b, i] = urdf.get_transform(link, urdf.base_link)
    return out


def _check_against_yourdfpy(path, robot: Robot, seed: int) -> None:
    q = robot.sample_configurations(6, torch.Generator().manual_seed(seed), dtype=torch.float64)
    ours = robot.fk(q).numpy()
    np.testing.assert_allclose(ours, _yourdfpy_poses(path, robot, q), atol=1e-10)


def test_tiny_fk_matches_yourdfpy_with_prismatic_and_mimic(tiny, tiny_urdf):
    assert tiny.joint_names == ["swing", "slide"]  # twin_joint mimics swing
    _check_against_yourdfpy(tiny_urdf, tiny, seed=0)


@pytest.mark.parametrize("name", ["panda", "human", "iiwa", "tiago"])
def test_named_model_fk_matches_yourdfpy(name):
    try:
        path, _ = model_urdf(name)
    except RedsdfError as exc:  # the optional extra is not installed
        pytest.skip(str(exc))
    _check_against_yourdfpy(path, Robot.from_urdf(path), seed=1)


def test_human_base_pose_makes_it_z_up_on_the_floor(human):
    poses = human.fk(human.home)
    head = poses[human.link_names.index("middle_head"), :3, 3]
    foot = poses[human.link_names.index("left_foot"), :3, 3]
    assert head[2] > 1.4 and 0.0 < foot[2] < 0.15
    assert foot[1] > 0.0  # left side on +y
    sole = min(float(m.bounds[0, 2]) for m in human.posed_link_meshes(human.home).values())
    assert abs(sole) < 1e-3


def test_fk_keeps_dtype_and_leading_dims(tiny):
    lower, upper = tiny.joint_limits
    q = (lower + upper) / 2
    for dtype in (torch.float32, torch.float64):
        single = tiny.fk(q.to(dtype))
        assert single.shape == (len(tiny.link_names), 4, 4) and single.dtype == dtype
    batched = tiny.fk(q.expand(2, 3, -1))
    assert batched.shape == (2, 3, len(tiny.link_names), 4, 4)
    torch.testing.assert_close(batched[1, 2], tiny.fk(q))


def test_float32_close_to_float64(panda):
    q = panda.sample_configurations(16, torch.Generator().manual_seed(2), dtype=torch.float64)
    torch.testing.assert_close(panda.fk(q.float()).double(), panda.fk(q), atol=1e-5, rtol=0)


def test_fixed_joints_freeze_the_fingers(panda, panda_arm):
    assert panda_arm.joint_names == panda.joint_names[:7]
    q = panda_arm.sample_configurations(4, torch.Generator().manual_seed(3), dtype=torch.float64)
    opened = torch.cat([q, torch.full((4, 1), 0.04, dtype=torch.float64)], dim=1)
    torch.testing.assert_close(panda_arm.fk(q), panda.fk(opened))


def test_first_use_under_inference_mode_keeps_autograd_working(tiny_urdf):
    robot = Robot.from_urdf(tiny_urdf)
    with torch.inference_mode():
        robot.fk(torch.zeros(2, dtype=torch.float32))
    q = torch.zeros(2, requires_grad=True)
    robot.collision_points(q, 8).sum().backward()
    assert q.grad is not None and torch.isfinite(q.grad).all()


def test_velocity_limits_come_from_the_urdf(tiny):
    # actuated joints swing (1 rad/s) and slide (0.5 m/s); the mimic joint follows swing
    assert tiny.velocity_limits.tolist() == [1.0, 0.5]


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """The rotation vector of a (3, 3) rotation (rad)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rotation).as_rotvec()


@pytest.mark.parametrize("model", ["tiny", "panda"])
def test_frame_jacobian_matches_finite_differences_of_the_frame_pose(model, request):
    robot = request.getfixturevalue(model)
    q = 0.5 * robot.sample_configurations(3, torch.Generator().manual_seed(1), dtype=torch.float64)
    q = robot.clip(q)
    link = robot.link_names[-1]  # tiny: "twin", moved by a prismatic joint and a mimic joint
    offset = np.eye(4)
    offset[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    offset[:3, 3] = [0.05, -0.02, 0.1]
    pose, jacobian = robot.frame_jacobian(q, link, offset)
    assert pose.shape == (3, 4, 4) and jacobian.shape == (3, 6, robot.num_joints)
    np.testing.assert_allclose(pose.numpy(), robot.fk(q)[:, robot.link_names.index(link)].numpy() @ offset, atol=1e-12)
    eps = 1e-6
    for i in range(robot.num_joints):
        step = torch.zeros(robot.num_joints, dtype=torch.float64)
        step[i] = eps
        ahead, behind = robot.frame_jacobian(q + step, link, offset)[0], robot.frame_jacobian(q - step, link, offset)[0]
        linear = (ahead - behind)[:, :3, 3].numpy() / (2 * eps)
        angular = np.stack([_rotation_vector(a[:3, :3] @ b[:3, :3].T) for a, b in zip(ahead.numpy(), behind.numpy())])
        np.testing.assert_allclose(jacobian[:, :3, i].numpy(), linear, atol=1e-7)
        np.testing.assert_allclose(jacobian[:, 3:, i].numpy(), angular / (2 * eps), atol=1e-7)


@pytest.mark.parametrize("model", ["tiny", "panda"])
def test_fk_and_frame_jacobian_is_fk_and_frame_jacobian_from_one_pass(model, request):
    robot = request.getfixturevalue(model)
    q = robot.clip(0.5 * robot.sample_configurations(4, torch.Generator().manual_seed(2), dtype=torch.float64))
    link, offset = robot.link_names[-1], np.eye(4)
    offset[:3, 3] = [0.03, 0.0, -0.07]
    poses, pose, jacobian = robot.fk_and_frame_jacobian(q.reshape(2, 2, -1), link, offset)
    assert poses.shape == (2, 2, len(robot.link_names), 4, 4) and jacobian.shape == (2, 2, 6, robot.num_joints)
    expected_pose, expected_jacobian = robot.frame_jacobian(q, link, offset)
    np.testing.assert_array_equal(poses.reshape(4, -1, 4, 4).numpy(), robot.fk(q).numpy())
    np.testing.assert_array_equal(pose.reshape(4, 4, 4).numpy(), expected_pose.numpy())
    np.testing.assert_array_equal(jacobian.reshape(4, 6, -1).numpy(), expected_jacobian.numpy())


def test_frame_jacobian_refuses_an_unknown_link(tiny):
    with pytest.raises(RedsdfError, match="not a link"):
        tiny.frame_jacobian(tiny.home, "flange")
