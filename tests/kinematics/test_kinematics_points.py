"""Collision points: on the surfaces, evenly spread, and a Jacobian that matches finite differences."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from redsdf.kinematics import Robot
from tests.helpers import fd_jacobian


def _interior(robot: Robot, n: int, seed: int) -> torch.Tensor:
    """Configurations at least 1e-3 inside the limits, so central differences stay legal."""
    q = robot.sample_configurations(n, torch.Generator().manual_seed(seed), dtype=torch.float64)
    lower, upper = (v.double() for v in robot.joint_limits)
    return torch.clamp(q, lower + 1e-3, upper - 1e-3)


@pytest.mark.parametrize("name", ["tiny", "panda", "human"])
def test_point_jacobian_matches_finite_differences(name, request):
    robot = request.getfixturevalue(name)
    q = _interior(robot, 4, seed=5)
    points, jacobian = robot.collision_points_and_jacobian(q, 48)
    assert points.shape == (4, 48, 3) and jacobian.shape == (4, 48, 3, robot.num_joints)
    fd = fd_jacobian(lambda v: robot.collision_points(v, 48), q)
    torch.testing.assert_close(jacobian, fd, atol=1e-7, rtol=1e-6)
    torch.testing.assert_close(robot.point_jacobian(q, 48), jacobian)


def test_autograd_through_fk_agrees_with_the_jacobian(panda):
    q = _interior(panda, 3, seed=6).requires_grad_(True)
    points = panda.collision_points(q, 32)
    (grad,) = torch.autograd.grad(points.sum(), q)
    torch.testing.assert_close(grad, panda.point_jacobian(q.detach(), 32).sum(dim=(1, 2)))


def test_points_lie_on_the_posed_link_surfaces(panda):
    q = _interior(panda, 1, seed=7)[0]
    points = panda.collision_points(q, 200).numpy()
    posed = trimesh.util.concatenate(list(panda.posed_link_meshes(q).values()))
    _, distance, _ = trimesh.proximity.closest_point(posed, points)
    assert distance.max() < 1e-6


def test_points_are_spread_evenly(panda):
    """Farthest-point sampling: no two points much closer than the area-based spacing."""
    points = panda.collision_points(panda.home, 64).double()
    gaps = torch.cdist(points, points) + torch.eye(64, dtype=torch.float64) * 1e9
    nearest = gaps.min(dim=1).values
    area = sum(m.area for m in panda.collision_meshes.values())
    spacing = np.sqrt(area / 64)
    assert nearest.min() > 0.3 * spacing
    assert nearest.max() < 2.0 * spacing


def test_point_sets_are_cached_and_seeded(panda):
    link, local = panda.surface_points(64, seed=0)
    again, local_again = panda.surface_points(64, seed=0)
    assert torch.equal(link, again) and torch.equal(local, local_again)
    assert not torch.equal(panda.surface_points(64, seed=1)[1], local)
    assert set(panda.link_names[i] for i in link.tolist()) <= set(panda.shapes)


def test_points_keep_dtype_and_leading_dims(tiny):
    q = tiny.home
    assert tiny.collision_points(q, 10).shape == (10, 3)
    x, jacobian = tiny.collision_points_and_jacobian(q.double().expand(2, 5, -1), 10)
    assert x.shape == (2, 5, 10, 3) and jacobian.shape == (2, 5, 10, 3, 2) and x.dtype == torch.float64
