"""Bad input gives one clear line (RedsdfError), and the import stays light."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import subprocess
import sys

import pytest
import torch

from redsdf.errors import RedsdfError
from redsdf.kinematics import Robot, load_robot, urdf_assets


def _one_line(info) -> str:
    message = str(info.value)
    assert "\n" not in message and message
    return message


def test_unparsable_urdf(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(RedsdfError, match="cannot parse URDF") as info:
        Robot.from_urdf(path)
    _one_line(info)


def test_missing_urdf(tmp_path):
    with pytest.raises(RedsdfError, match="not found") as info:
        Robot.from_urdf(tmp_path / "nothing.urdf")
    _one_line(info)


def test_missing_mesh_file_names_the_file_and_link(tmp_path):
    path = tmp_path / "robot.urdf"
    path.write_text(
        "<robot name='m'><link name='body'><collision><geometry><mesh filename='meshes/body.stl'/>"
        "</geometry></collision></link></robot>"
    )
    with pytest.raises(RedsdfError, match=r"mesh file '.*body\.stl' of link 'body'") as info:
        Robot.from_urdf(path)
    _one_line(info)


def test_unknown_package_suggests_package_dirs(tmp_path):
    path = tmp_path / "robot.urdf"
    path.write_text(
        "<robot name='m'><link name='body'><visual><geometry><mesh filename='package://nowhere/body.stl'/>"
        "</geometry></visual></link></robot>"
    )
    with pytest.raises(RedsdfError, match="package_dirs") as info:
        Robot.from_urdf(path)
    _one_line(info)


def test_package_dirs_resolve_meshes(tmp_path):
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.1, 0.2, 0.3)).export(tmp_path / "meshes" / "box.stl")
    path = tmp_path / "elsewhere.urdf"
    path.write_text(
        "<robot name='m'><link name='body'><collision><geometry><mesh filename='package://mine/meshes/box.stl' "
        "scale='2 1 1'/></geometry></collision></link></robot>"
    )
    robot = Robot.from_urdf(path, package_dirs={"mine": tmp_path})
    assert robot.collision_meshes["body"].extents == pytest.approx((0.2, 0.2, 0.3))


def test_wrong_joint_count(tiny):
    with pytest.raises(RedsdfError, match=r"shape \(3,\) but robot 'tiny' has 2 joints") as info:
        tiny.fk(torch.zeros(3))
    _one_line(info)


def test_nan_joint_is_refused(tiny):
    q = torch.zeros(4, 2)
    q[2, 1] = float("nan")
    with pytest.raises(RedsdfError, match="NaN or inf .joint 'slide'") as info:
        tiny.collision_points(q)
    _one_line(info)


def test_out_of_limits_is_refused_and_clip_fixes_it(tiny):
    q = torch.tensor([2.5, 0.1])
    with pytest.raises(RedsdfError, match=r"joint 'swing' = 2.5 is outside its limits \[-2, 2\]: clip") as info:
        tiny.fk(q)
    _one_line(info)
    torch.testing.assert_close(tiny.clip(q), torch.tensor([2.0, 0.1]))
    tiny.fk(tiny.clip(q))
    tiny.fk(torch.tensor([2.0 + 0.5e-5, 0.1]))  # within the tolerance


def test_limit_check_is_off_for_callers_that_checked_their_state(tiny):
    """Inside ``inputs_checked`` (ATACOM's core, whose joint-limit rows pull q back) FK runs on
    an outlying q instead of refusing it, as it does for a q at the limit."""
    from redsdf._checks import inputs_checked

    with inputs_checked():
        outside = tiny.fk(torch.tensor([2.5, 0.1]))
    assert torch.isfinite(outside).all()
    assert not torch.allclose(outside, tiny.fk(torch.tensor([2.0, 0.1])))


def test_batched_self_collision_is_refused(tiny):
    with pytest.raises(RedsdfError, match="one configuration"):
        tiny.self_collision(torch.zeros(3, 2))


def test_unknown_model_lists_names():
    with pytest.raises(RedsdfError, match="use one of .*human.*panda") as info:
        load_robot("r2d2")
    _one_line(info)


def test_missing_extras_name_the_pip_extra(monkeypatch):
    def no_dist(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(urdf_assets.importlib.metadata, "distribution", no_dist)
    with pytest.raises(RedsdfError, match=r"pip install 'redsdf\[robots\]'") as info:
        load_robot("panda")
    _one_line(info)
    monkeypatch.setattr(urdf_assets.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(RedsdfError, match=r"pip install 'redsdf\[pybullet\]'"):
        load_robot("iiwa")


def test_import_is_light():
    code = (
        "import sys, redsdf.kinematics; "
        "heavy = [m for m in ('lightning', 'pytorch_lightning', 'pybullet', 'pybullet_data', 'pytorch_kinematics') "
        "if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
