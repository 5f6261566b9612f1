"""Generated human motions: shape, limits, smoothness, determinism, plausibility."""

from __future__ import annotations

import pytest
import torch

from redsdf.errors import RedsdfError
from redsdf.kinematics import HUMAN_MOTIONS, human_motion

FPS = 30.0


@pytest.mark.parametrize("kind", HUMAN_MOTIONS)
def test_motion_is_within_limits_smooth_and_seeded(kind, human):
    q = human_motion(kind, 450, seed=4, fps=FPS, robot=human)
    lower, upper = human.joint_limits
    assert q.shape == (450, human.num_joints) and q.dtype == torch.get_default_dtype()
    assert bool(((q >= lower) & (q <= upper)).all())
    velocity = (q[1:] - q[:-1]) * FPS
    acceleration = (velocity[1:] - velocity[:-1]) * FPS
    assert velocity.abs().max() < 8.0  # rad/s
    assert acceleration.abs().max() < 60.0  # rad/s^2: no jumps
    assert q.std(dim=0).max() > 0.05  # it moves
    torch.testing.assert_close(human_motion(kind, 450, seed=4, fps=FPS, robot=human), q)
    assert not torch.equal(human_motion(kind, 450, seed=5, fps=FPS, robot=human), q)
    human.fk(q)  # accepted without clipping


@pytest.mark.parametrize("kind", ["walk", "reach", "handover", "bend"])
def test_parametric_motions_do_not_self_collide(kind, human):
    q = human_motion(kind, 300, seed=1, robot=human)
    assert not any(human.self_collision(config) for config in q[::15])


def test_reach_moves_a_hand_forward(human):
    q = human_motion("reach", 300, seed=2, robot=human)
    poses = human.fk(q)
    hands = poses[:, [human.link_names.index("left_hand"), human.link_names.index("right_hand")], :3, 3]
    assert hands[..., 0].max() > 0.3  # metres in front of the pelvis


def test_unknown_motion_lists_the_valid_kinds(human):
    with pytest.raises(RedsdfError, match="use one of random, walk, reach, handover, bend") as info:
        human_motion("dance", 10, robot=human)
    assert "\n" not in str(info.value)


def test_motion_needs_the_human_model(tiny):
    with pytest.raises(RedsdfError, match="human"):
        human_motion("walk", 10, robot=tiny)
