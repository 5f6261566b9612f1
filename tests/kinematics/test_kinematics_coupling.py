"""Coupled joints (a transmission with a dead band and saturation) and TIAGo's Hey5 hand sampled through them."""

import numpy as np
import pytest
import torch

from redsdf.errors import RedsdfError
from redsdf.kinematics import Robot
from redsdf.kinematics.chain import Coupling
from redsdf.kinematics.collision import enclosing_sphere
from redsdf.kinematics.urdf_assets import MODELS
from tests.conftest import named_robot

# slide (prismatic, limits [0, 0.2] m) driven by swing (revolute, [-2, 2] rad)
SLIDE = Coupling("swing", 0.2, dead_band=0.5, lower=0.0, upper=0.15)


@pytest.fixture(scope="module")
def tiago() -> Robot:
    return named_robot("tiago")


def test_coupled_joint_follows_its_leader_through_dead_band_and_saturation(tiny_urdf):
    robot = Robot.from_urdf(tiny_urdf, coupled_joints={"slide": SLIDE})
    q = robot.sample_configurations(500, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    swing, slide = (robot.joint_names.index(n) for n in ("swing", "slide"))
    np.testing.assert_allclose(q[:, slide].numpy(), np.clip(0.2 * (q[:, swing].numpy() - 0.5), 0.0, 0.15), atol=1e-15)
    assert (q[:, slide] == 0.0).any() and (q[:, slide] == 0.15).any()  # both ends reached
    assert float(robot.home[slide]) == 0.0  # home swing = 0 lies in the dead band
    others = [i for i in range(robot.num_joints) if i != slide]
    free = Robot.from_urdf(tiny_urdf).sample_configurations(500, generator=torch.Generator().manual_seed(0),
                                                            dtype=torch.float64)
    torch.testing.assert_close(q[:, others], free[:, others], rtol=0, atol=0)  # the same draws otherwise


def test_couple_clips_into_the_followers_own_limits(tiny_urdf):
    robot = Robot.from_urdf(tiny_urdf, coupled_joints={"slide": Coupling("swing", 1.0)})
    q = robot.couple(torch.tensor([2.0, 0.0, 0.0]))
    assert float(q[robot.joint_names.index("slide")]) == pytest.approx(0.2)  # the joint's upper limit


@pytest.mark.parametrize("couplings, message", [
    ({"slide": Coupling("nowhere", 1.0)}, "not actuated joints"),
    ({"slide": Coupling("swing", 1.0), "swing": Coupling("slide", 1.0)}, "itself follows"),
    ({"slide": Coupling("swing", 1.0, lower=0.5, upper=0.6)}, "misses the joint's limits"),
])
def test_bad_couplings_are_refused(tiny_urdf, couplings, message):
    with pytest.raises(RedsdfError, match=message):
        Robot.from_urdf(tiny_urdf, coupled_joints=couplings)


def test_tiago_fingers_follow_their_three_motors(tiago):
    q = tiago.sample_configurations(400, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    lower, upper = (limit.double() for limit in tiago.joint_limits)
    assert bool(((q >= lower - 1e-12) & (q <= upper + 1e-12)).all())
    torch.testing.assert_close(tiago.couple(q), q, rtol=0, atol=0)
    column = {n: q[:, tiago.joint_names.index(n)] for n in tiago.joint_names}
    for finger, motor in (("thumb", "hand_thumb_joint"), ("index", "hand_index_joint"),
                          ("middle", "hand_mrl_joint"), ("ring", "hand_mrl_joint"), ("little", "hand_mrl_joint")):
        flexion = [column[n] for n in tiago.joint_names
                   if n.startswith((f"hand_{finger}_virtual_", f"hand_{finger}_flex_"))]
        for joint in flexion[1:]:  # one finger's phalanges flex together
            torch.testing.assert_close(joint, flexion[0], rtol=0, atol=0)
        closed = column[motor] <= 0
        assert bool((flexion[0][closed] == 0).all()) and bool((column[f"hand_{finger}_abd_joint"][closed] == 0).all())
        order = torch.argsort(column[motor])
        assert bool((torch.diff(flexion[0][order]) >= 0).all())  # flexion never decreases with its motor
    assert len(tiago.coupled_joints) == 33 and tiago.num_joints == 46


def test_most_random_tiago_configurations_are_free_with_coupled_fingers(tiago):
    path, spec = MODELS["tiago"].relpath, MODELS["tiago"]
    assert path.endswith("tiago.urdf") and spec.fixed_joints
    as_is = Robot.from_urdf(tiago.urdf_path)
    shares = []
    for robot in (tiago, as_is):
        q = robot.sample_configurations(150, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
        shares.append(np.mean([not robot.collision_checker.colliding_pairs(p) for p in robot.fk(q).numpy()]))
    assert shares[0] > 0.6 and shares[0] > 2 * shares[1]


def test_each_allowed_tiago_pair_touches_when_one_motor_closes_its_finger(tiago):
    unfiltered = Robot.from_urdf(tiago.urdf_path, fixed_joints=MODELS["tiago"].fixed_joints,
                                 coupled_joints=MODELS["tiago"].coupled_joints)
    lower, upper = unfiltered.joint_limits
    touching = set()
    for motor in ("hand_thumb_joint", "hand_index_joint", "hand_mrl_joint"):
        i = unfiltered.joint_names.index(motor)
        for value in np.linspace(float(lower[i]), float(upper[i]), 40):
            q = unfiltered.home.double().clone()
            q[i] = value
            touching |= {frozenset(p) for p in unfiltered.self_collision_pairs(unfiltered.couple(q))}
    assert {frozenset(p) for p in MODELS["tiago"].allowed_pairs} == touching


def test_enclosing_spheres_contain_every_shape(tiago):
    for name, parts in tiago.shapes.items():
        centre, radius = enclosing_sphere(parts)
        vertices = tiago.collision_meshes[name].vertices
        assert np.linalg.norm(vertices - centre, axis=1).max() <= radius + 1e-12


def test_sphere_screening_keeps_every_colliding_pair(tiago):
    checker = tiago.collision_checker
    q = tiago.sample_configurations(60, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    poses = tiago.fk(q).numpy()
    screened = [checker.colliding_pairs(p) for p in poses]
    reach = checker._pair_reach.copy()
    try:
        checker._pair_reach[:] = np.inf  # every pair goes to python-fcl
        assert [checker.colliding_pairs(p) for p in poses] == screened
    finally:
        checker._pair_reach[:] = reach
    assert any(screened)


def test_fixing_a_follower_drops_its_coupling(tiny_urdf):
    robot = Robot.from_urdf(tiny_urdf, coupled_joints={"slide": SLIDE}, fixed_joints={"slide": 0.1})
    assert not robot.coupled_joints and robot.joint_names == ["swing"]


@pytest.mark.parametrize("thumb", [0.0, 6.0])
def test_fixing_tiagos_motors_fixes_the_fingers_at_their_coupled_values(tiago, thumb):
    motors = {"hand_thumb_joint": thumb, "hand_index_joint": 0.0, "hand_mrl_joint": 0.0}
    robot = Robot.from_urdf(tiago.urdf_path, fixed_joints={**MODELS["tiago"].fixed_joints, **motors},
                            coupled_joints=MODELS["tiago"].coupled_joints)
    assert robot.num_joints == 10 and not robot.coupled_joints  # torso lift, head, arm
    q = tiago.home.double().clone()
    q[tiago.joint_names.index("hand_thumb_joint")] = thumb
    q = tiago.couple(q)
    torch.testing.assert_close(robot.fk(q[[tiago.joint_names.index(n) for n in robot.joint_names]]), tiago.fk(q))
