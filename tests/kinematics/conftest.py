"""Shared robots for the kinematics tests.

Named models need the optional wheels (extras ``robots`` and ``pybullet``); tests using them
are skipped with the install hint when those are missing. ``tiny`` is a primitive-only URDF
written here, so part of the suite always runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from redsdf.kinematics import Robot
from tests.conftest import named_robot

TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="post"><collision><origin xyz="0 0 0.3"/>
    <geometry><box size="0.05 0.05 0.6"/></geometry></collision></link>
  <joint name="post_fix" type="fixed"><parent link="base"/><child link="post"/><origin xyz="0.5 0 0"/></joint>
  <link name="arm"><collision><origin xyz="0 0 0.25"/>
    <geometry><cylinder radius="0.03" length="0.5"/></geometry></collision></link>
  <joint name="swing" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.05" rpy="0.1 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <link name="slider"><collision><geometry><sphere radius="0.04"/></geometry></collision></link>
  <joint name="slide" type="prismatic"><parent link="arm"/><child link="slider"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.2" effort="1" velocity="0.5"/></joint>
  <link name="twin"><collision><geometry><box size="0.02 0.03 0.04"/></geometry></collision></link>
  <joint name="twin_joint" type="revolute"><parent link="slider"/><child link="twin"/>
    <origin xyz="0.05 0 0" rpy="0 0.3 0"/><axis xyz="1 0 0"/><limit lower="-1" upper="1.5" effort="1" velocity="1"/>
    <mimic joint="swing" multiplier="-0.5" offset="0.1"/></joint>
</robot>
"""


@pytest.fixture(scope="session")
def tiny_urdf(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tiny") / "tiny.urdf"
    path.write_text(TINY_URDF)
    return path


@pytest.fixture(scope="session")
def tiny(tiny_urdf) -> Robot:
    return Robot.from_urdf(tiny_urdf)


@pytest.fixture(scope="session")
def panda() -> Robot:
    return named_robot("panda")


@pytest.fixture(scope="session")
def human() -> Robot:
    return named_robot("human")
