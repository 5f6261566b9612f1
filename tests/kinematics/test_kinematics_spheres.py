"""Covering spheres: they cover the link surfaces, stick out by at most the set protrusion, and move
with the links (Jacobian against finite differences)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from redsdf.errors import RedsdfError
from redsdf.kinematics.spheres import cover_with_spheres, uncovered_distance
from tests.conftest import box_sdf
from tests.helpers import fd_jacobian


def _sphere_surface(centres: np.ndarray, radii: np.ndarray, per_sphere: int = 200) -> np.ndarray:
    """Points (S * per_sphere, 3) on the spheres' surfaces (Fibonacci lattice)."""
    i = np.arange(per_sphere) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / per_sphere), np.pi * (1 + 5**0.5) * i
    unit = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
    return (centres[:, None] + radii[:, None, None] * unit[None]).reshape(-1, 3)


@pytest.mark.parametrize("protrusion", [0.01, 0.03])
def test_spheres_cover_a_box_and_stick_out_by_at_most_the_protrusion(box_mesh, protrusion):
    centres, radii = cover_with_spheres(box_mesh, protrusion)
    dense = trimesh.sample.sample_surface(box_mesh, 20000, seed=3)[0]
    assert uncovered_distance(dense, centres, radii).max() < 0.006  # samples about 5 mm apart on this 0.52 m² box
    assert box_sdf(centres).max() < 1e-9  # every centre inside the box or on its surface
    assert box_sdf(_sphere_surface(centres, radii)).max() <= protrusion + 1e-9


def test_a_smaller_protrusion_takes_more_spheres(box_mesh):
    assert len(cover_with_spheres(box_mesh, 0.01)[1]) > len(cover_with_spheres(box_mesh, 0.03)[1])


def test_protrusion_must_be_positive(box_mesh):
    with pytest.raises(RedsdfError, match="protrusion must be positive"):
        cover_with_spheres(box_mesh, 0.0)


def test_robot_spheres_cover_every_link_and_their_jacobian_matches_finite_differences(tiny):
    link, centre, radius = tiny.collision_spheres(0.01)
    meshes = tiny.collision_meshes
    for name in tiny.shapes:
        mine = (link == tiny.link_names.index(name)).numpy()
        dense = trimesh.sample.sample_surface(meshes[name], 5000, seed=1)[0]
        assert mine.any() and uncovered_distance(dense, centre[mine].numpy(), radius[mine].numpy()).max() < 0.004
    q = torch.tensor([[0.3, 0.1], [-0.7, 0.15]], dtype=torch.float64)
    x, jac = tiny.sphere_centres_and_jacobian(q, 0.01)
    assert x.shape == (2, len(radius), 3) and jac.shape == (2, len(radius), 3, tiny.num_joints)
    fd = fd_jacobian(lambda v: tiny.sphere_centres_and_jacobian(v, 0.01)[0], q)
    torch.testing.assert_close(jac, fd, atol=1e-7, rtol=1e-6)
    poses = tiny.fk(q[0]).numpy()
    world = np.einsum("sij,sj->si", poses[link.numpy(), :3, :3], centre.numpy()) + poses[link.numpy(), :3, 3]
    np.testing.assert_allclose(x[0].numpy(), world, atol=1e-12)
    torch.testing.assert_close(tiny.sphere_centres(q, 0.01), x, atol=1e-12, rtol=0)
