"""Batched robot labelling gives the labels of the per-configuration reference recipe, with any number of workers."""

import numpy as np
import pytest
import trimesh

from redsdf.data.articulated import (
    LinkDistance,
    generate_robot_dataset,
    reference_labels,
    sample_free_configurations,
)
from redsdf.data.sampling import SamplingConfig
from tests.conftest import named_robot
from tests.kinematics.conftest import TINY_URDF

FEW_POINTS = SamplingConfig(surface=20, near=60, mid=20, far=5, seed=3)


@pytest.fixture(scope="module")
def tiny_robot(tmp_path_factory):
    from redsdf.kinematics import Robot
    path = tmp_path_factory.mktemp("tiny") / "tiny.urdf"
    path.write_text(TINY_URDF)
    return Robot.from_urdf(path)


def assert_same_labels(robot, configs, sampling, workers=1):
    data = generate_robot_dataset(robot, configs, sampling, progress=False, workers=workers)
    ref = reference_labels(robot, configs, sampling)
    np.testing.assert_array_equal(data.points, ref["points"])
    np.testing.assert_array_equal(data.region, ref["region"])
    np.testing.assert_array_equal(data.config_index, ref["config_index"])
    np.testing.assert_allclose(data.distance, ref["distance"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data.normal, ref["normal"], rtol=0, atol=1e-12)
    return data


def test_labels_equal_the_reference_recipe_across_batches(tiny_robot):
    configs = sample_free_configurations(tiny_robot, 70, seed=0)  # three batches, the last one short
    assert_same_labels(tiny_robot, configs, FEW_POINTS)


@pytest.mark.parametrize("name", ["panda_arm", "tiago"])
def test_labels_equal_the_reference_recipe_on_named_robots(name):
    robot = named_robot(name)
    assert_same_labels(robot, sample_free_configurations(robot, 6, seed=1), SamplingConfig(
        surface=100, near=300, mid=100, far=20, seed=7))


def test_two_workers_give_the_same_dataset_and_configurations(tiny_robot):
    configs = sample_free_configurations(tiny_robot, 70, seed=4)
    np.testing.assert_array_equal(configs, sample_free_configurations(tiny_robot, 70, seed=4, workers=2))
    one = generate_robot_dataset(tiny_robot, configs, FEW_POINTS, progress=False)
    two = assert_same_labels(tiny_robot, configs, FEW_POINTS, workers=2)
    for key in ("points", "distance", "normal", "region", "config_index"):
        np.testing.assert_array_equal(getattr(one, key), getattr(two, key))
    assert one.attrs == two.attrs


def test_box_sign_and_box_bound_of_a_closed_link():
    link = LinkDistance(trimesh.creation.box(extents=(0.2, 0.1, 0.4)))
    assert link.closed
    local = np.random.default_rng(0).uniform(-0.4, 0.4, (4000, 3))
    full, full_normal = link.signed_distance(local)
    boxed, boxed_normal = link.signed_distance(local, box_sign=True)
    np.testing.assert_array_equal(boxed, full)
    np.testing.assert_array_equal(boxed_normal, full_normal)
    np.testing.assert_allclose(link.box_bound(local), full, atol=1e-12)  # the mesh is its own box


def test_box_bound_is_a_lower_bound_inside_and_out():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    link = LinkDistance(mesh)
    local = np.random.default_rng(1).uniform(-0.3, 0.3, (4000, 3))
    distance, _ = link.signed_distance(local)
    assert (link.box_bound(local) <= distance + 1e-12).all()
    assert (distance < 0).any()


def test_workers_must_be_positive(tiny_robot):
    from redsdf.errors import RedsdfError
    configs = sample_free_configurations(tiny_robot, 2, seed=0)
    with pytest.raises(RedsdfError, match="workers"):
        generate_robot_dataset(tiny_robot, configs, FEW_POINTS, progress=False, workers=0)
    with pytest.raises(RedsdfError, match="workers"):
        sample_free_configurations(tiny_robot, 2, seed=0, workers=0)
