"""Convex-hull face planes as a link prior: never above the exact distance, tighter than a box."""

import numpy as np
import pytest
import torch
import trimesh

from redsdf import RedsdfError
from redsdf.data.labels import exact_signed_distance
from redsdf.fields.hull import box_distance, hull_planes, plane_distances
from redsdf.fields.kinematic import LinkFrames


def _oriented_box(mesh: trimesh.Trimesh):
    transform = np.asarray(mesh.bounding_box_oriented.primitive.transform)
    return transform[:3, 3], np.asarray(mesh.bounding_box_oriented.primitive.extents) / 2, transform[:3, :3]


def _prior(mesh, count, x):
    box = _oriented_box(mesh)
    normals, offsets = hull_planes(mesh, box, count)
    return np.maximum(box_distance(x, *box), plane_distances(x, normals, offsets).max(axis=1))


@pytest.fixture(scope="module")
def ell():
    """An L-shaped (non-convex) solid: its hull holds air the planes cannot see into."""
    return trimesh.boolean.union([trimesh.creation.box((0.3, 0.1, 0.1)),
                                  trimesh.creation.box((0.1, 0.3, 0.1), trimesh.transformations.translation_matrix(
                                      (-0.1, 0.1, 0.0)))], engine="manifold")


def test_the_hull_prior_never_exceeds_the_exact_distance_inside_or_out(ell):
    x = np.random.default_rng(0).uniform(-0.3, 0.3, (20_000, 3))
    exact, _ = exact_signed_distance(ell, x)
    prior = _prior(ell, 8, x)
    assert (exact < 0).mean() > 0.01 and (exact > 0).mean() > 0.9
    assert (prior <= exact + 1e-9).all()


def test_all_planes_of_a_convex_solid_give_its_exact_distance_inside():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.2)
    x = np.random.default_rng(1).normal(size=(5000, 3)) * 0.05
    exact, _ = exact_signed_distance(sphere, x)
    inside = exact < 0
    assert inside.mean() > 0.99
    prior = _prior(sphere, len(sphere.faces), x)
    np.testing.assert_allclose(prior[inside], exact[inside], atol=1e-9)


def test_more_planes_tighten_the_prior_of_a_rounded_link():
    cylinder = trimesh.creation.cylinder(radius=0.05, height=0.3, sections=48)
    x = cylinder.sample(4000, return_index=False)
    x = x + np.random.default_rng(2).normal(size=x.shape) * 0.05
    exact, _ = exact_signed_distance(cylinder, x)
    box = _oriented_box(cylinder)
    gaps = [np.mean(exact - box_distance(x, *box))] + [np.mean(exact - _prior(cylinder, k, x)) for k in (4, 16, 48)]
    assert all(a > b for a, b in zip(gaps, gaps[1:]))
    assert gaps[-1] < 0.2 * gaps[0]
    assert min(gaps) >= -1e-9


def test_hull_planes_refuse_zero_and_pad_to_the_count():
    tetra = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(RedsdfError, match="at least one hull plane"):
        hull_planes(tetra, _oriented_box(tetra), 0)
    normals, offsets = hull_planes(tetra, _oriented_box(tetra), 10)
    assert normals.shape == (10, 3) and offsets.shape == (10,)
    assert len(np.unique(np.round(normals, 9), axis=0)) <= 4


def test_link_frames_without_hull_planes_use_the_boxes_alone():
    boxes = {"box_centers": [[0.0, 0.0, 0.0]], "box_half_extents": [[0.1, 0.2, 0.3]],
             "box_rotations": [np.eye(3).tolist()]}
    frames = LinkFrames("panda_arm", ["panda_link1"], **boxes)
    offset = torch.randn(50, 1, 3)
    assert torch.equal(frames.prior_distances(offset), frames.box_distances(offset))
    with pytest.raises(RedsdfError, match="come together"):
        LinkFrames("panda_arm", ["panda_link1"], **boxes, hull_normals=[[[1.0, 0.0, 0.0]]])
    with pytest.raises(RedsdfError, match=r"\(L, K, 3\)"):
        LinkFrames("panda_arm", ["panda_link1"], **boxes, hull_normals=[[1.0, 0.0, 0.0]], hull_offsets=[[0.1]])
    planes = LinkFrames("panda_arm", ["panda_link1"], **boxes, hull_normals=[[[1.0, 0.0, 0.0]]],
                        hull_offsets=[[0.05]])
    x = torch.tensor([[[0.5, 0.0, 0.0]], [[0.07, 0.0, 0.0]]])
    # the plane x = 0.05 is tighter than the box face x = 0.1 from the +x side
    torch.testing.assert_close(planes.prior_distances(x)[:, 0], torch.tensor([0.45, 0.02]))
