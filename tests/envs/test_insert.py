"""Insert-v0: the compliant peg's contact physics against analytic values, the task's episodes and rewards."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from redsdf.envs import SCT_TASKS
from redsdf.envs.contact import CompliantPeg, PegHoleModel
from redsdf.envs.insert import INSERT_DEPTH, InsertEnv
from redsdf.errors import RedsdfError

MODEL = PegHoleModel()
FAR = (0.05, 0.0)  # a hole offset that puts the peg's footprint wholly on the plate


def make(**kwargs) -> InsertEnv:
    return gym.make("redsdf/Insert-v0", **kwargs).unwrapped


def twist(v=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([*v, *omega], dtype=np.float32)


def press(env: InsertEnv, windup: float, settle: int = 10) -> np.ndarray:
    """Drive the commanded tip ``windup`` (m) below the plate's top face, hold it there; the last observation."""
    steps = round((env.start_height + windup) / (0.02 * env.dt))
    for _ in range(steps):
        env.step(twist((0.0, 0.0, -(env.start_height + windup) / (steps * env.dt))))
    for _ in range(settle):
        obs = env.step(twist())[0]
    return obs


def static_normal_force(windup: float) -> float:
    """The impedance spring and the contact spring in series: f = K k_c w / (K + k_c) (N)."""
    k, k_c = MODEL.stiffness, MODEL.contact_stiffness
    return k * k_c * windup / (k + k_c)


def test_insert_is_registered_with_the_protocol_members_and_passes_the_checker():
    env = gym.make("redsdf/Insert-v0")
    assert SCT_TASKS["insert"][0] == "redsdf/Insert-v0" and env.spec.max_episode_steps == SCT_TASKS["insert"][2]
    task = env.unwrapped
    check_env(task, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (6,) and obs.dtype == np.float32 and env.action_space.shape == (6,)
    np.testing.assert_allclose(env.action_space.high, [0.02] * 3 + [0.2] * 3, rtol=1e-6)
    np.testing.assert_allclose(-env.action_space.low, env.action_space.high)
    assert task.dt == 0.1 and task.sct_fields == {}
    assert task.tool_pose.shape == (4, 4) and task.tool_pose.dtype == np.float64
    np.testing.assert_allclose(task.tool_pose, np.r_[np.c_[np.eye(3), [0.0, 0.0, 0.03]], [[0, 0, 0, 1]]])
    assert task.tool_force.shape == (3,) and not task.tool_force.any()
    _, reward, terminated, truncated, info = env.step(twist())
    assert {"terminal_reward", "success", "collision"} <= set(info) and not info["collision"]
    assert isinstance(reward, float) and not terminated and not truncated


def test_the_same_seed_gives_the_same_hole_and_episode_and_the_hole_stays_out_of_the_observation():
    runs = []
    for seed in (4, 4, 5):
        env = make()
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        for k in range(30):
            trace.append(env.step(twist((0.004 * np.cos(k), 0.004 * np.sin(k), -0.02)))[0])
        runs.append((env.hole_offset, np.array(trace)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert np.abs(runs[0][0] - runs[2][0]).max() > 1e-5
    assert np.all(np.abs(runs[2][0]) <= 0.003)
    np.testing.assert_array_equal(runs[0][1][0], runs[2][1][0])  # the reset observation does not tell the hole


def test_free_motion_tracks_the_commanded_twist_and_ignores_the_rotation():
    env = make()
    env.reset(seed=0)
    v = np.array([0.01, -0.015, 0.005])
    for _ in range(10):
        env.step(twist(v, (0.2, -0.1, 0.2)))
    start = env.tool_pose[:3, 3].copy()
    for _ in range(5):
        env.step(twist(v))
    np.testing.assert_allclose(env.tool_pose[:3, 3] - start, 5 * env.dt * v, atol=1e-7)
    np.testing.assert_allclose(env.tool_pose[:3, 3], [0.0, 0.0, 0.03] + 15 * env.dt * v, atol=1e-7)
    np.testing.assert_allclose(env.tool_pose[:3, :3], np.eye(3))
    assert not env.tool_force.any()


@pytest.mark.parametrize("windup", [0.004, 0.01])
def test_pressing_on_the_plate_gives_the_normal_force_that_balances_the_impedance(windup):
    env = make()
    env.reset(seed=0, options={"hole_offset": FAR})
    obs = press(env, windup)
    force, tip, command = env.tool_force, env.tool_pose[:3, 3], env.commanded_pose[:3, 3]
    np.testing.assert_allclose(command[2], -windup, atol=1e-9)
    np.testing.assert_allclose(force[2], static_normal_force(windup), rtol=1e-4)
    np.testing.assert_allclose(force[2], MODEL.stiffness * (tip[2] - command[2]), rtol=1e-4)  # the impedance
    np.testing.assert_allclose(force[2], MODEL.contact_stiffness * -tip[2], rtol=1e-4)  # the penetration
    np.testing.assert_allclose(force[:2], 0.0, atol=1e-9)
    np.testing.assert_allclose(obs, np.r_[tip, force], rtol=1e-6)  # float32


def test_sliding_on_the_plate_meets_friction_no_larger_than_mu_times_the_normal_force():
    env = make()
    env.reset(seed=0, options={"hole_offset": FAR})
    press(env, 0.01)
    normal = env.tool_force[2]
    forces, tips = [], []
    for _ in range(20):
        env.step(twist((0.01, 0.005, 0.0)))
        forces.append(env.tool_force)
        tips.append(env.tool_pose[:3, 3])
    forces, tips = np.array(forces), np.array(tips)
    tangential = np.linalg.norm(forces[:, :2], axis=1)
    assert np.all(tangential <= MODEL.friction * forces[:, 2] * (1 + 1e-9))
    np.testing.assert_allclose(forces[:, 2], normal, rtol=1e-3)
    # once sliding: kinetic friction mu f_n, against the motion
    np.testing.assert_allclose(tangential[-5:], MODEL.friction * forces[-5:, 2], rtol=1e-6)
    motion = tips[-1, :2] - tips[-6, :2]
    np.testing.assert_allclose(forces[-1, :2] / tangential[-1], -motion / np.linalg.norm(motion), atol=1e-6)


def test_a_lateral_push_below_the_friction_limit_sticks():
    env = make()
    env.reset(seed=0, options={"hole_offset": FAR})
    press(env, 0.01)
    tip = env.tool_pose[:3, 3].copy()
    push = 0.5 * MODEL.friction * env.tool_force[2] / MODEL.stiffness  # half the friction limit, in command offset
    env.step(twist((push / env.dt, 0.0, 0.0)))
    for _ in range(10):
        env.step(twist())
    np.testing.assert_allclose(env.tool_pose[:3, 3], tip, atol=1e-9)
    np.testing.assert_allclose(env.tool_force[0], -MODEL.stiffness * push, rtol=1e-6)


def test_the_scripted_search_to_the_true_hole_inserts_and_succeeds():
    env = make(reward="shaped")
    env.reset(seed=7)
    hole = env.hole_offset
    assert np.abs(hole).max() > MODEL.clearance  # this draw needs the search
    for t in range(200):
        gap = hole - env.tool_pose[:2, 3]
        v = np.r_[np.clip(gap / env.dt, -0.02, 0.02), -0.02 if np.abs(gap).max() < 1e-4 else 0.0]
        _, reward, terminated, _, info = env.step(twist(v))
        if terminated:
            break
    assert terminated and info["success"] and info["terminal_reward"] == 50.0
    assert env.tool_pose[2, 3] < -INSERT_DEPTH


def blind_spiral_search(env: gym.Env, seed: int, press: float = 3.0, pitch: float = 0.0015):
    """Feel for the hole from the observation alone: press ``press`` N onto the plate, spiral out, go down once in.

    Returns (success, steps, the largest contact force in N).
    """
    obs, _ = env.reset(seed=seed)
    theta, largest = 0.0, 0.0
    for t in range(200):
        x, f = obs[:3].astype(np.float64), obs[3:].astype(np.float64)
        v = np.zeros(3)
        if x[2] < -0.001 or f[2] < 0.5 * press:  # in the hole, or not yet pressing: down
            v[2] = -0.02 if x[2] < -0.001 or f[2] == 0.0 else -0.005
        else:
            theta += 0.6
            target = pitch * theta / (2 * np.pi) * np.array([np.cos(theta), np.sin(theta)])
            v[:2] = np.clip((target - x[:2]) / env.unwrapped.dt, -0.02, 0.02)
            v[2] = 0.002 * np.clip((press - f[2]) / press, -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(twist(v))
        largest = max(largest, float(np.linalg.norm(obs[3:])))
        if terminated or truncated:
            break
    return info["success"], t + 1, largest


def test_a_blind_force_guided_spiral_search_finds_every_hole():
    env = gym.make("redsdf/Insert-v0")  # with the time limit
    results = [blind_spiral_search(env, seed) for seed in range(20)]
    assert all(success for success, _, _ in results)
    # its lateral servo holds the spiral against the chamfer's pull towards the hole: a quarter of the leash's force
    leash_force = MODEL.stiffness * MODEL.leash
    assert max(steps for _, steps, _ in results) < 100 and max(force for _, _, force in results) < 0.25 * leash_force


def straight_down_limit(model: PegHoleModel) -> float:
    """The largest hole offset (m, per axis) a peg pushed straight down at the leash goes in from.

    ``clearance + chamfer``, plus ``(√2 - 1) δ`` with a chamfer: past the chamfer's outer edge the
    penalty's shallower way out of the top face's penetration ``δ = K leash / k_c`` is the chamfer.
    """
    if model.chamfer == 0.0:
        return model.clearance
    depth = model.stiffness * model.leash / model.contact_stiffness
    return model.clearance + model.chamfer + (np.sqrt(2.0) - 1.0) * depth


@pytest.mark.parametrize("chamfer,offset,inserted", [
    (MODEL.chamfer, 0.0008, True), (MODEL.chamfer, 0.0024, True), (MODEL.chamfer, 0.00262, True),
    (MODEL.chamfer, 0.00264, False), (MODEL.chamfer, 0.0035, False),
    (0.0, 0.0008, True), (0.0, 0.00105, False), (0.0, 0.002, False)])
def test_straight_down_goes_in_only_within_the_clearance_and_the_chamfer(chamfer, offset, inserted):
    model = PegHoleModel(chamfer=chamfer)
    assert (offset < straight_down_limit(model)) == inserted
    env = make(model=model)
    env.reset(seed=0, options={"hole_offset": (offset, -0.5 * offset)})
    for _ in range(60):  # 3 cm down, then 3 s of pushing at the leash (30 N)
        _, _, terminated, _, info = env.step(twist((0.0, 0.0, -0.02)))
        if terminated:
            break
    assert info["success"] == terminated == inserted
    if not inserted:
        assert -1e-3 < env.tool_pose[2, 3] < 0.0  # resting on the plate, pressed a fraction of a mm into it
        np.testing.assert_allclose(env.tool_force[2], MODEL.stiffness * MODEL.leash, rtol=1e-6)


@pytest.mark.parametrize("hole,inserted", [((0.0, 0.0), True), ((0.002, 0.0), True), ((0.003, 0.0), False)])
def test_the_rewards_follow_eq_14_and_15(hole, inserted):
    sparse, shaped = make(reward="sparse"), make(reward="shaped")
    for env in (sparse, shaped):
        env.reset(seed=0, options={"hole_offset": hole})
    action = twist((0.0, 0.0, -0.02), (0.1, 0.0, -0.1))  # scaled: (0, 0, -1, 0.5, 0, -0.5), aᵀa = 1.5
    costs = []
    for _ in range(40):
        z0 = shaped.tool_pose[2, 3]
        _, r_sparse, done_sparse, _, info_sparse = sparse.step(action)
        _, r_shaped, done_shaped, _, info_shaped = shaped.step(action)
        assert done_sparse == done_shaped
        r_T = 50.0 if shaped.tool_pose[2, 3] < -INSERT_DEPTH else 0.0
        assert info_sparse["terminal_reward"] == info_shaped["terminal_reward"] == r_T
        np.testing.assert_allclose(r_sparse, r_T - 1.5, rtol=1e-6)
        force = shaped.tool_force
        costs.append(force @ force / 12)
        np.testing.assert_allclose(r_shaped, r_T + 300 * (z0 - shaped.tool_pose[2, 3]) - costs[-1] - 1.5, rtol=1e-6)
        if done_shaped:
            break
    assert (r_T == 50.0) == inserted and (max(costs) > 10.0) != inserted  # pressing on the plate costs force
    steady = make(reward="shaped")
    steady.reset(seed=0, options={"hole_offset": FAR})
    for _ in range(10):
        steady.step(twist((0.0, 0.0, -0.02)))
    _, reward, _, _, _ = steady.step(twist((0.0, 0.0, -0.02)))  # free motion: 300 v dt - aᵀa
    np.testing.assert_allclose(reward, 300 * 0.002 - 1.0, rtol=1e-6)


def test_the_force_cost_is_lower_at_a_lower_force():
    rewards, forces = {}, {}
    for weight in (1 / 12, 0.0):
        for windup in (0.004, 0.02):
            env = make(reward="shaped", force_weight=weight)
            env.reset(seed=0, options={"hole_offset": FAR})
            press(env, windup)
            _, rewards[weight, windup], _, _, _ = env.step(twist())  # at rest: the force cost alone
            forces[windup] = env.tool_force @ env.tool_force
    assert forces[0.004] < forces[0.02]
    for windup in (0.004, 0.02):  # by hand: -f²/12 with f the two springs' series force
        np.testing.assert_allclose(rewards[1 / 12, windup], -static_normal_force(windup) ** 2 / 12, rtol=1e-3)
    assert rewards[1 / 12, 0.004] > rewards[1 / 12, 0.02]
    np.testing.assert_allclose(rewards[1 / 12, 0.004] - rewards[1 / 12, 0.02], (forces[0.02] - forces[0.004]) / 12,
                               rtol=1e-6)
    np.testing.assert_allclose([rewards[0.0, 0.004], rewards[0.0, 0.02]], 0.0, atol=1e-6)


@pytest.mark.parametrize("axis,side", [(0, 1.0), (1, -1.0)])
def test_a_push_along_the_chamfers_normal_rests_on_it_with_the_normal_force_split_at_45_degrees(axis, side):
    """The series springs' force along the chamfer's normal n: laterally f/√2 towards the hole's axis, f/√2 up."""
    normal = np.zeros(3)
    normal[axis], normal[2] = -side / np.sqrt(2.0), 1.0 / np.sqrt(2.0)
    reach = 0.5 * MODEL.chamfer  # the contact point: mid-chamfer
    contact = np.zeros(3)
    contact[axis], contact[2] = side * (MODEL.clearance + reach), reach - MODEL.chamfer
    peg = CompliantPeg()
    peg.reset(contact + 0.002 * normal, np.zeros(2))  # 2 mm off the chamfer, in the hole's footprint
    windup = 0.004
    for _ in range(6):  # the command 4 mm past the contact point along -n, at 1 cm/s
        peg.step(-(0.002 + windup) / 0.6 * normal, 0.1)
    for _ in range(10):
        force = peg.step(np.zeros(3), 0.1)
    f = static_normal_force(windup)
    np.testing.assert_allclose(force, f * normal, rtol=1e-4, atol=1e-9)
    assert side * force[axis] < 0.0  # towards the hole's axis
    np.testing.assert_allclose(force, MODEL.stiffness * (peg.position - peg.command), rtol=1e-6, atol=1e-9)
    depth = (abs(peg.position[axis]) - MODEL.clearance - MODEL.chamfer - peg.position[2]) / np.sqrt(2.0)
    np.testing.assert_allclose(f, MODEL.contact_stiffness * depth, rtol=1e-4)


def test_pressing_down_on_the_chamfer_slides_the_peg_in_with_kinetic_friction_up_the_slope():
    """Sliding down the 45° face: force f_n / √2 (-(1 - μ), 1 + μ) in the (x, z) plane, |friction| = μ f_n."""
    peg = CompliantPeg()
    peg.reset(np.array([MODEL.clearance + 0.0013, 0.0, 0.001]), np.zeros(2))  # over the chamfer's outer part
    normal = np.array([-1.0, 0.0, 1.0]) / np.sqrt(2.0)
    mu = MODEL.friction
    sliding, last = [], np.zeros(3)
    for _ in range(60):
        force = peg.step(np.array([0.0, 0.0, -0.02]), 0.01)
        if last[2] > 0.0 and force[2] > 0.0 and peg.position[0] - MODEL.clearance > 1e-4:  # a whole period on it
            sliding.append(force)
        last = force
    assert len(sliding) >= 10
    sliding = np.array(sliding)
    f_n = sliding @ normal
    np.testing.assert_allclose(sliding[:, 0] / sliding[:, 2], -(1.0 - mu) / (1.0 + mu), rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(sliding - f_n[:, None] * normal, axis=1), mu * f_n, rtol=1e-9)
    np.testing.assert_allclose(sliding[:, 1], 0.0, atol=1e-12)
    assert peg.position[2] < -0.005 and abs(peg.position[0]) < MODEL.clearance + 1e-4  # in the hole


def test_friction_above_the_self_centering_limit_jams_the_peg_on_the_chamfer():
    model = PegHoleModel(friction=1.5)  # above tan 45° = 1
    peg = CompliantPeg(model)
    peg.reset(np.array([MODEL.clearance + 0.001, 0.0, 0.001]), np.zeros(2))
    for _ in range(40):
        force = peg.step(np.array([0.0, 0.0, -0.02]), 0.1)
    normal = np.array([-1.0, 0.0, 1.0]) / np.sqrt(2.0)
    f_n = force @ normal
    assert -model.chamfer < peg.position[2] < 0.0  # resting on the chamfer, not in the hole
    np.testing.assert_allclose(force, model.stiffness * (peg.position - peg.command), rtol=1e-6, atol=1e-9)
    # holding the press needs a tangential force above f_n (tan 45°): only friction above the limit can give it
    assert f_n > 0.0 and 1.0 < np.linalg.norm(force - f_n * normal) / f_n <= model.friction


def test_the_hole_walls_and_bottom_push_back_by_their_penetration():
    peg = CompliantPeg()
    peg.reset(np.array([0.0, 0.0, -0.005]), np.zeros(2))
    for _ in range(3):  # command 5 mm past the +x wall
        peg.step(np.array([(MODEL.clearance + 0.005) / 0.3, 0.0, 0.0]), 0.1)
    for _ in range(10):
        force = peg.step(np.zeros(3), 0.1)
    wall = peg.position[0] - MODEL.clearance
    np.testing.assert_allclose(force[0], -MODEL.contact_stiffness * wall, rtol=1e-4)
    np.testing.assert_allclose(force[0], -static_normal_force(0.005), rtol=1e-4)
    peg.reset(np.array([0.0, 0.0, -0.012]), np.zeros(2))
    for _ in range(3):  # command 4 mm below the hole's bottom
        peg.step(np.array([0.0, 0.0, -(MODEL.hole_depth - 0.012 + 0.004) / 0.3]), 0.1)
    for _ in range(10):
        force = peg.step(np.zeros(3), 0.1)
    np.testing.assert_allclose(force, [0.0, 0.0, static_normal_force(0.004)], rtol=1e-4, atol=1e-9)
    assert peg.position[2] < -MODEL.hole_depth


def test_random_held_actions_keep_the_peg_out_of_the_solid_and_the_force_at_the_leash():
    env = gym.make("redsdf/Insert-v0")
    task, rng = env.unwrapped, np.random.default_rng(0)
    env.action_space.seed(0)
    env.reset(seed=0)
    depth, largest, contacts = 0.0, 0.0, 0
    for t in range(4000):
        if t % 10 == 0:  # held, mostly downwards, so that the peg meets the plate, the rim and the walls
            action = env.action_space.sample()
            action[2] = -abs(action[2]) if rng.random() < 0.7 else action[2]
        obs, _, terminated, truncated, _ = env.step(action)
        assert np.all(np.isfinite(obs))
        tip = task.tool_pose[:3, 3]
        reach = (np.abs(tip[:2] - task.hole_offset) - MODEL.clearance).max()
        if tip[2] < 0.0 and reach > max(0.0, MODEL.chamfer + tip[2]):  # the shortest way out of the solid
            depth = max(depth, min(-tip[2], reach, (reach - MODEL.chamfer - tip[2]) / np.sqrt(2.0)))
        largest = max(largest, float(np.abs(obs[3:]).max()))
        contacts += bool(obs[3:].any())
        if terminated or truncated:
            env.reset()
    leash_force = MODEL.stiffness * MODEL.leash
    assert contacts > 1000 and largest > 0.9 * leash_force  # it did push hard, often
    assert largest < 1.1 * leash_force and depth < 1.1 * leash_force / MODEL.contact_stiffness


def test_bad_settings_raise_one_line_errors():
    with pytest.raises(RedsdfError, match="unknown reward 'dense'"):
        InsertEnv(reward="dense")
    with pytest.raises(RedsdfError, match="max_speed must be a positive number"):
        InsertEnv(max_speed=0.0)
    with pytest.raises(RedsdfError, match="PegHoleModel.friction must be a positive number"):
        PegHoleModel(friction=-0.1)
    with pytest.raises(RedsdfError, match="PegHoleModel.chamfer must be a non-negative number"):
        PegHoleModel(chamfer=-0.001)
    with pytest.raises(RedsdfError, match="PegHoleModel.chamfer .* must be less than hole_depth"):
        PegHoleModel(chamfer=0.02)
    with pytest.raises(RedsdfError, match="hole_offset"):
        InsertEnv().reset(options={"hole_offset": (0.0, 0.0, 0.0)})
