"""`redsdf train` on a robot dataset builds a kinematic field (per-link networks, link-box prior)."""

import pytest
import torch

from redsdf import KinematicReDSDF, ReDSDF, RedsdfError, load_field
from redsdf.data.articulated import generate_robot_dataset, sample_free_configurations
from redsdf.data.dataset import read_dataset, write_dataset
from redsdf.data.sampling import ROBOT_SAMPLING
from redsdf.kinematics import load_robot
from redsdf.training.config import TrainConfig
from redsdf.training.fit import build_field, train_field


def test_robot_dataset_trains_a_kinematic_field(tmp_path):
    robot = load_robot("panda_arm")
    configs = sample_free_configurations(robot, 12, seed=0)
    data = generate_robot_dataset(robot, configs, ROBOT_SAMPLING, source="panda_arm", progress=False)
    write_dataset(tmp_path / "panda.h5", data)
    config = TrainConfig(max_minutes=None, epochs=6, batch_size=512, hidden=32, layers=2, val_every_epochs=3,
                         threads=1)
    meta = train_field(tmp_path / "panda.h5", tmp_path / "panda.pt", config, progress=False)
    field = load_field(tmp_path / "panda.pt")
    assert isinstance(field, KinematicReDSDF) and field.config["kinematics"]["robot"] == "panda_arm"
    assert meta["train"]["steps"] > 0
    q = configs[:2].float()
    x = torch.rand(2, 100, 3) * 2 - 1
    d = field(x, q[:, None])
    # the link-box prior bounds the field from below far away: beyond 2 m it is the prior
    far = torch.tensor([[3.0, 0.0, 0.5]])
    d_far = field.components(far, q[:1])
    assert d.shape == (2, 100) and torch.isfinite(d).all()
    assert torch.allclose(d_far["d"], d_far["g"], atol=1e-3)


def test_no_kinematics_keeps_the_raw_q_input(tmp_path):
    robot = load_robot("panda_arm")
    configs = sample_free_configurations(robot, 4, seed=1)
    data = generate_robot_dataset(robot, configs, ROBOT_SAMPLING, source="panda_arm", progress=False)
    write_dataset(tmp_path / "panda.h5", data)
    config = TrainConfig(max_minutes=None, epochs=1, batch_size=512, hidden=16, layers=1, kinematics=False, threads=1)
    meta = train_field(tmp_path / "panda.h5", tmp_path / "panda.pt", config, progress=False)
    field = load_field(tmp_path / "panda.pt")
    assert isinstance(field, ReDSDF) and field.config["far_field"] == "box" and field.q_dim == robot.num_joints
    # one epoch, validation every 5: the final field is validated once instead
    assert meta["train"]["best_val_mae_mm"] > 0


def test_a_kinematic_field_refuses_a_rigid_prior_and_grids(tmp_path):
    robot = load_robot("panda_arm")
    data = generate_robot_dataset(robot, sample_free_configurations(robot, 2, seed=2), ROBOT_SAMPLING,
                                  source="panda_arm", progress=False)
    write_dataset(tmp_path / "panda.h5", data)
    data = read_dataset(tmp_path / "panda.h5")
    with pytest.raises(RedsdfError, match="prior is its links' boxes, not far_field='box'") as err:
        build_field(data, TrainConfig(far_field="box"))
    assert set(err.value.params) == {"far_field", "kinematics"}
    with pytest.raises(RedsdfError, match="feature grids"):
        build_field(data, TrainConfig(grid_levels=2))
    with pytest.raises(RedsdfError, match="needs the kinematics"):
        build_field(data, TrainConfig(far_field="links", kinematics=False))
