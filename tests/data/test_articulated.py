"""Exact labels of posed robots: the union of link SDFs, checked against libigl per posed mesh and python-fcl."""

import numpy as np
import pytest

from redsdf.cli import main
from redsdf.data.articulated import (
    PosedRobot,
    generate_robot_dataset,
    sample_free_configurations,
    union_signed_distance,
)
from redsdf.data.dataset import read_dataset
from redsdf.data.labels import exact_signed_distance
from redsdf.data.sampling import SamplingConfig
from redsdf.data.torch_data import split_rows
from tests.kinematics.conftest import TINY_URDF


@pytest.fixture(scope="module")
def tiny_robot(tmp_path_factory):
    from redsdf.kinematics import Robot
    path = tmp_path_factory.mktemp("tiny") / "tiny.urdf"
    path.write_text(TINY_URDF)
    return Robot.from_urdf(path)


def test_union_label_is_the_minimum_of_exact_per_link_distances(tiny_robot):
    posed = PosedRobot.of(tiny_robot)
    configs = sample_free_configurations(tiny_robot, 3, seed=0)
    rng = np.random.default_rng(0)
    for q in configs:
        poses = posed.poses(tiny_robot, q)
        points = rng.uniform(-0.8, 0.8, (3000, 3)) + [0.2, 0, 0.3]
        label, normal = union_signed_distance(posed.links, poses, points)
        meshes = tiny_robot.posed_link_meshes(q)
        expected = np.min([exact_signed_distance(m, points)[0] for m in meshes.values()], axis=0)
        np.testing.assert_allclose(label, expected, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-9)


def test_outside_labels_equal_fcl_distance_from_a_tiny_sphere(panda_arm):
    import fcl
    posed = PosedRobot.of(panda_arm)
    configs = sample_free_configurations(panda_arm, 3, seed=1)
    rng = np.random.default_rng(1)
    for q in configs:
        poses = posed.poses(panda_arm, q)
        meshes = panda_arm.posed_link_meshes(q)
        objects = []
        for mesh in meshes.values():
            model = fcl.BVHModel()
            model.beginModel(len(mesh.vertices), len(mesh.faces))
            model.addSubModel(mesh.vertices, mesh.faces)
            model.endModel()
            objects.append(fcl.CollisionObject(model))
        points = rng.uniform(-0.6, 0.6, (40, 3)) + [0.3, 0, 0.5]
        label, _ = union_signed_distance(posed.links, poses, points)
        for p, d in zip(points[label > 0.01], label[label > 0.01]):
            probe = fcl.CollisionObject(fcl.Sphere(1e-4), fcl.Transform(p))
            nearest = min(fcl.distance(probe, o, fcl.DistanceRequest(), fcl.DistanceResult()) for o in objects)
            assert abs(nearest + 1e-4 - d) < 1e-5


def test_robot_dataset_stores_configurations_and_splits_by_them(tiny_robot):
    configs = sample_free_configurations(tiny_robot, 6, seed=2)
    sampling = SamplingConfig(surface=20, near=50, mid=20, far=10)
    data = generate_robot_dataset(tiny_robot, configs, sampling, progress=False)
    assert data.configs.shape == (6, tiny_robot.num_joints) and len(data) == 6 * 100
    assert np.bincount(data.config_index).tolist() == [100] * 6
    train, val = split_rows(data, 0.34, seed=0)
    assert set(data.config_index[train]).isdisjoint(data.config_index[val])


def test_self_colliding_configurations_are_never_sampled(panda_arm):
    configs = sample_free_configurations(panda_arm, 20, seed=3)
    assert not any(panda_arm.self_collision(q) for q in configs)


def test_cli_generates_a_robot_dataset_and_refuses_bad_combinations(tmp_path, capsys, tiny_robot):
    urdf = str(tiny_robot.urdf_path)
    out = tmp_path / "tiny.h5"
    assert main(["generate", "--urdf", urdf, "--configs", "4", "-o", str(out), "--quiet",
                 "--surface", "10", "--near", "20", "--mid", "10", "--far", "5"]) == 0
    assert read_dataset(out).configs.shape == (4, tiny_robot.num_joints)
    capsys.readouterr()
    assert main(["generate", "builtin:table", "--urdf", urdf, "-o", str(tmp_path / "x.h5")]) == 2
    assert main(["generate", "-o", str(tmp_path / "x.h5")]) == 2
    assert main(["generate", "--robot", "nonexistent", "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("redsdf: error:") for line in err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.h5"]


