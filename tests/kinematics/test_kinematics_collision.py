"""Self-collision: a known colliding pose is caught, the home pose is not, and the pair rule."""

from __future__ import annotations

import igl
import numpy as np
import torch


def _vertices_inside(mesh_a, mesh_b) -> int:
    """How many vertices of ``mesh_a`` lie inside ``mesh_b`` (generalised winding number)."""
    return int((np.abs(igl.winding_number(mesh_b.vertices, mesh_b.faces, mesh_a.vertices)) > 0.5).sum())


def test_home_is_collision_free(panda, human, tiny):
    for robot in (panda, human, tiny):
        assert not robot.self_collision(robot.home)


def test_folded_panda_collides_and_meshes_really_overlap(panda):
    folded = torch.tensor([0.0, 0.0, 0.0, -3.0, 0.0, 0.0, 0.0, 0.02])
    pairs = panda.self_collision_pairs(folded)
    assert panda.self_collision(folded) and ("panda_link5", "panda_hand") in pairs
    meshes = panda.posed_link_meshes(folded)
    for a, b in pairs:  # independent check of every reported contact
        assert _vertices_inside(meshes[a], meshes[b]) + _vertices_inside(meshes[b], meshes[a]) > 0


def test_adjacent_links_are_not_checked(panda, human):
    checked = {frozenset(p) for p in panda.collision_checker.pairs}
    assert frozenset(("panda_link3", "panda_link4")) not in checked
    assert frozenset(("panda_link7", "panda_hand")) not in checked  # joined through geometry-less link8
    assert frozenset(("panda_link1", "panda_link7")) in checked
    human_checked = {frozenset(p) for p in human.collision_checker.pairs}
    assert frozenset(("middle_pelvis", "left_upperleg")) not in human_checked  # through two virtual links
    assert frozenset(("left_hand", "left_upperleg")) in human_checked


def test_primitives_collide_exactly(tiny):
    index = {n: i for i, n in enumerate(tiny.joint_names)}
    q = torch.zeros(2)
    q[index["swing"]] = 1.5  # arm swings horizontal, its tip sphere into the post
    assert ("post", "slider") in tiny.self_collision_pairs(q)
    q[index["swing"]] = 0.6
    assert not tiny.self_collision(q)


def test_human_leg_through_the_belly_collides(human):
    q = human.home.clone()
    q[human.joint_names.index("left_hip_Z")] = 2.8
    assert human.self_collision(q)


def test_posed_meshes_follow_fk(panda):
    q = panda.home
    poses = panda.fk(q.double()).numpy()
    posed = panda.posed_link_meshes(q)
    for name, mesh in panda.collision_meshes.items():
        expected = trimesh_transform(mesh.vertices, poses[panda.link_names.index(name)])
        np.testing.assert_allclose(posed[name].vertices, expected, atol=1e-12)


def trimesh_transform(vertices: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return vertices @ pose[:3, :3].T + pose[:3, 3]
