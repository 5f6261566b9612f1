"""`redsdf train` on a robot dataset builds a kinematic field (per-link networks, link-box prior)."""

import torch

from redsdf import load_field
from redsdf.data.articulated import generate_robot_dataset, sample_free_configurations
from redsdf.data.dataset import write_dataset
from redsdf.data.sampling import ROBOT_SAMPLING
from redsdf.kinematics import load_robot
from redsdf.training.config import TrainConfig
from redsdf.training.fit import train_field


def test_robot_dataset_trains_a_kinematic_field(tmp_path):
    robot = load_robot("panda_arm")
    configs = sample_free_configurations(robot, 12, seed=0)
    data = generate_robot_dataset(robot, configs, ROBOT_SAMPLING, source="panda_arm", progress=False)
    write_dataset(tmp_path / "panda.h5", data)
    config = TrainConfig(max_minutes=None, epochs=6, batch_size=512, hidden=32, layers=2, val_every_epochs=3,
                         threads=1)
    meta = train_field(tmp_path / "panda.h5", tmp_path / "panda.pt", config, progress=False)
    field = load_field(tmp_path / "panda.pt")
    assert field.config["far_field"] == "links" and field.config["kinematics"]["robot"] == "panda_arm"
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
    assert field.config["kinematics"] is None and field.config["far_field"] == "box"
    # one epoch, validation every 5: the final field is validated once instead
    assert meta["train"]["best_val_mae_mm"] > 0
