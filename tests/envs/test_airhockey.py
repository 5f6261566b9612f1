"""AirHockey-v0: the planar FK, the constraints' Jacobians and values, the puck model, the episode's
ends, and ATACOM holding the arm at the walls' margin."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from redsdf.envs import atacom_settings
from redsdf.envs.airhockey import (
    GOAL_WIDTH,
    MALLET_RADIUS,
    PUCK_RADIUS,
    TABLE_LENGTH,
    TABLE_WIDTH,
    AirHockeyEnv,
    mallet_hit,
    planar_fk,
)
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper
from tests.helpers import fd_jacobian


def _env(**kwargs) -> AirHockeyEnv:
    env = AirHockeyEnv(**kwargs)
    env.reset(seed=0)
    return env


def test_fk_matches_a_hand_computation():
    q = torch.tensor([[0.0, 0.0, 0.0], [np.pi / 2, -np.pi / 2, np.pi / 2]], dtype=torch.float64)
    points, jac = planar_fk(q)
    # stretched along x from the base at (-1.51, 0); then up 0.55, along x 0.44, up 0.44
    np.testing.assert_allclose(points[0], [[-0.96, 0.0], [-0.52, 0.0], [-0.08, 0.0]], atol=1e-12)
    np.testing.assert_allclose(points[1], [[-1.51, 0.55], [-1.07, 0.55], [-1.07, 0.99]], atol=1e-12)
    # stretched: joint k moves the mallet sideways by the length beyond it
    np.testing.assert_allclose(jac[0, 2], [[0.0, 0.0, 0.0], [1.43, 0.88, 0.44]], atol=1e-12)
    np.testing.assert_allclose(jac[0, 0], [[0.0, 0.0, 0.0], [0.55, 0.0, 0.0]], atol=1e-12)
    random = torch.as_tensor(np.random.default_rng(0).uniform(-1.5, 1.5, (16, 3)))
    np.testing.assert_allclose(planar_fk(random)[1], fd_jacobian(lambda x: planar_fk(x)[0], random), atol=1e-8)


def test_constraint_jacobians_match_finite_differences_and_the_rows_match_the_audit():
    env = _env()
    s = torch.as_tensor(np.random.default_rng(1).uniform(-1.5, 1.5, (32, 3)))
    out = env.constraints.evaluate(s)
    np.testing.assert_allclose(out.jac, fd_jacobian(env.constraints.value, s), atol=1e-8)
    assert env.constraints.row_names()[6:] == [f"mallet[{i}]" for i in range(4)] + [f"links[{i}]" for i in range(4)]
    # row by row: k = margin + allowance - the audit's clearance (near wall, centre line, right, left; then the rims)
    points = planar_fk(s)[0].numpy()
    half_l, half_w = TABLE_LENGTH / 2, TABLE_WIDTH / 2
    x, y = points[:, 2, 0], points[:, 2, 1]
    mallet = np.stack([x + half_l, -x, y + half_w, half_w - y], axis=1) - MALLET_RADIUS
    links = np.concatenate([points[:, :2, 1] + half_w, half_w - points[:, :2, 1]], axis=1)
    keep = env.margin + 0.002
    np.testing.assert_allclose(out.k[:, 6:10], keep - mallet, atol=1e-12)
    np.testing.assert_allclose(out.k[:, 10:], keep - links, atol=1e-12)


def test_the_puck_bounces_off_a_side_wall_with_the_restitution():
    env = _env(puck_damping=(0.0, 0.0))
    env.puck_position, env.puck_velocity = np.array([-0.2, 0.4]), np.array([0.3, 1.0])
    before = env.puck_velocity.copy()
    for _ in range(10):
        env.step(np.zeros(3, dtype=np.float32))
    assert env.puck_velocity[1] == pytest.approx(-env.wall_restitution * before[1])
    assert env.puck_velocity[0] == pytest.approx(before[0])  # no friction along the wall
    assert abs(env.puck_position[1]) < TABLE_WIDTH / 2 - PUCK_RADIUS


def test_a_mallet_hit_sends_the_puck_along_the_contact_normal():
    e, reach = 0.8, MALLET_RADIUS + PUCK_RADIUS
    # oblique: the mallet at 2 m/s along x meets a puck at rest 3 cm off its line
    puck, velocity, hit = mallet_hit(np.array([0.1, 0.03]), np.zeros(2), np.zeros(2), np.array([2.0, 0.0]), 0.02, e)
    t = (0.1 - np.sqrt(reach ** 2 - 0.03 ** 2)) / 2.0
    normal = (np.array([0.1, 0.03]) - [2.0 * t, 0.0]) / reach
    assert hit
    np.testing.assert_allclose(velocity, (1 + e) * 2.0 * normal[0] * normal, atol=1e-12)
    np.testing.assert_allclose(puck, [0.1, 0.03] + (0.02 - t) * velocity, atol=1e-12)
    # separating, or passing by: no hit
    assert not mallet_hit(np.array([0.1, 0.0]), np.zeros(2), np.zeros(2), np.array([-2.0, 0.0]), 0.02, e)[2]
    assert not mallet_hit(np.array([0.1, 0.1]), np.zeros(2), np.zeros(2), np.array([2.0, 0.0]), 0.02, e)[2]
    # in the task: head on, the puck leaves at (1 + e) times the mallet's velocity J q̇
    env = _env()
    q_dot = np.array([0.0, 0.5, 1.0])
    mallet, jac = env.mallet()
    v_m = jac @ q_dot
    env.puck_position, env.puck_velocity = mallet + (reach + 0.005) * v_m / np.linalg.norm(v_m), np.zeros(2)
    info = env.step(q_dot.astype(np.float32))[-1]
    assert info["puck_hit"]
    np.testing.assert_allclose(env.puck_velocity, (1 + env.mallet_restitution) * v_m, rtol=1e-6)


def test_a_goal_ends_the_episode_with_success_and_a_miss_ends_it_without():
    env = _env()
    env.puck_position, env.puck_velocity = np.array([0.8, 0.05]), np.array([2.0, 0.0])
    for _ in range(10):
        _, reward, terminated, _, info = env.step(np.zeros(3, dtype=np.float32))
        if terminated:
            break
    assert terminated and info["success"] and reward > env.success_bonus - 1.0
    # beside the goal mouth the far wall sends the puck back; once in the near half, the shot is over
    env = _env()
    env.puck_position, env.puck_velocity = np.array([0.8, GOAL_WIDTH]), np.array([2.0, 0.0])
    steps, terminated = 0, False
    while not terminated and steps < 100:
        _, _, terminated, _, info = env.step(np.zeros(3, dtype=np.float32))
        steps += 1
    assert terminated and not info["success"] and 20 < steps < 100
    assert env.puck_velocity[0] < 0 and env.puck_position[0] < 0


def test_atacom_holds_the_mallet_at_the_near_wall_margin_under_a_push_into_it():
    """Drive the mallet straight at the near wall for 2 s: it stops at the constraint (margin and
    allowance), without contact, and ATACOM's controls stay within the joint velocity limits."""
    env = ATACOMWrapper(gym.make("redsdf/AirHockey-v0"), **atacom_settings("airhockey"))
    env.reset(seed=0)
    base = env.unwrapped
    for _ in range(100):
        jac = base.mallet()[1]
        push = np.linalg.pinv(jac) @ np.array([-1.0, 0.0])  # joint velocities moving the mallet towards -x
        u = env.action(push / np.abs(push).max())
        assert (np.abs(u) <= base.action_space.high + 1e-6).all()
        info = env.env.step(u)[-1]
        assert not info["contact"]
    assert info["closest_pair"] == ("mallet", "near wall")
    assert not info["margin_violation"] and info["exact_distance"] == pytest.approx(base.margin + 0.002, abs=1e-3)


@pytest.mark.parametrize("kwargs, message", [
    ({"margin": -0.01}, "margin must be a number in"),
    ({"wall_restitution": 1.5}, "wall_restitution must be a number in"),
    ({"puck_damping": (0.1,)}, "puck_damping must be two rates"),
    ({"dt": 0}, "dt must be a positive number"),
])
def test_bad_settings_are_refused_in_one_line(kwargs, message):
    with pytest.raises(RedsdfError, match=message):
        AirHockeyEnv(**kwargs)
