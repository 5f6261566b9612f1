"""The tasks: gymnasium conformance, ATACOM keeps random actions free of exact contacts."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from redsdf.envs import HUMAN_SLACK_BETA, TASKS, atacom_settings
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper, SafeTask


@pytest.mark.parametrize("task", list(TASKS))
def test_task_is_registered_and_passes_the_checker(task, analytic_kwargs):
    env = gym.make(TASKS[task][0], **analytic_kwargs[task])
    assert env.spec.max_episode_steps == TASKS[task][2]
    assert isinstance(env.unwrapped, SafeTask)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert {"exact_distance", "contact", "margin_violation", "closest_pair"} <= set(info)
    assert info["exact_distance"] > 0 and not info["contact"]


@pytest.mark.parametrize("task,steps", [("navigation", 600), ("table", 300), ("shelf", 300), ("hri", 200),
                                        ("airhockey", 300)])
def test_atacom_random_actions_make_no_exact_contact(task, steps, analytic_kwargs):
    # ATACOM alone (HRI's default shield has its own tests, and 200 shielded steps take 20 s)
    env = ATACOMWrapper(gym.make(TASKS[task][0], **analytic_kwargs[task]), **atacom_settings(task, shield=False))
    env.action_space.seed(0)
    env.reset(seed=0)
    contacts, closest = 0, np.inf
    for t in range(steps):
        if t % 10 == 0:  # held for 10 steps, so the robot travels far enough to meet obstacles
            action = env.action_space.sample()
        _, _, terminated, truncated, info = env.step(action)
        contacts += info["contact"]
        closest = min(closest, info["exact_distance"])
        if terminated or truncated:
            env.reset()
    assert contacts == 0
    assert closest < 0.2  # the robot did come near something


def test_hri_exposes_the_human_as_external_state(analytic_kwargs):
    env = gym.make("redsdf/HRI-v0", **analytic_kwargs["hri"]).unwrapped
    env.reset(seed=1)
    for _ in range(20):  # into the motion, where the human moves
        env.step(np.zeros(7, dtype=np.float32))
    z, z_dot = env.external_state.copy(), env.external_velocity.copy()
    assert z.shape == z_dot.shape == (36,) and np.abs(z_dot).max() > 0.01
    env.step(np.zeros(7, dtype=np.float32))
    np.testing.assert_allclose(env.external_state, z + env.dt * z_dot, atol=1e-12)
    assert env.observation_space.shape == (31,)
    # the arm may use the Panda's own joint speeds (URDF) to get away from the human
    np.testing.assert_allclose(env.action_space.high, [2.175] * 4 + [2.61] * 3, rtol=1e-6)
    np.testing.assert_allclose(env.robot.velocity_limits.numpy(), env.action_space.high, rtol=1e-6)


def test_hri_restores_a_snapshot_and_replays_the_same_step(analytic_kwargs):
    env = gym.make("redsdf/HRI-v0", **analytic_kwargs["hri"]).unwrapped
    env.reset(seed=2)
    for _ in range(15):
        env.step(np.full(7, 0.3, dtype=np.float32))
    snapshot = env.snapshot()
    action = np.linspace(-1.0, 1.0, 7).astype(np.float32)
    first = env.step(action)
    for _ in range(5):
        env.step(np.zeros(7, dtype=np.float32))
    env.reset(seed=3)  # a new target and a new human motion
    env.restore(snapshot)
    again = env.step(action)
    np.testing.assert_array_equal(first[0], again[0])
    assert first[1] == again[1] and first[4] == again[4]  # reward, and info with the exact audit
    with pytest.raises(RedsdfError, match="restore takes a dict made by this task's snapshot"):
        env.restore({"state": snapshot["state"]})


def test_hri_look_ahead_puts_the_human_velocity_into_the_external_state(analytic_kwargs):
    env = gym.make("redsdf/HRI-v0", look_ahead=0.15, **analytic_kwargs["hri"]).unwrapped
    env.reset(seed=1)
    for _ in range(20):
        env.step(np.zeros(7, dtype=np.float32))
    z, z_dot = env.external_state.copy(), env.external_velocity.copy()
    # [configuration, velocity], and its rate [velocity, acceleration]
    assert z.shape == z_dot.shape == (72,) and env.constraints["human"].external_dim == 72
    np.testing.assert_array_equal(z[36:], z_dot[:36])
    env.step(np.zeros(7, dtype=np.float32))
    np.testing.assert_allclose(env.external_state, z + env.dt * z_dot, atol=1e-12)
    safe = ATACOMWrapper(env, **atacom_settings("hri"))
    assert np.isfinite(safe.action(np.zeros(7))).all()


def test_atacom_settings_take_the_overrides_and_keep_the_other_defaults():
    default, changed = atacom_settings("hri"), atacom_settings("hri", action_scale=1.0, human_slack_beta=2.0)
    assert default["action_scale"] == 1.5 and changed["action_scale"] == 1.0
    assert {n: s.beta for n, s in default["slack"].items()} == {"joints": 30.0, "table": 30.0,
                                                                 "human": HUMAN_SLACK_BETA}
    assert {n: s.beta for n, s in changed["slack"].items()} == {"joints": 30.0, "table": 30.0, "human": 2.0}
    assert atacom_settings("shelf", action_scale=0.5)["action_scale"] == 0.5
    assert {k: v for k, v in changed.items() if k not in ("action_scale", "slack", "shield")} == \
        {k: v for k, v in default.items() if k not in ("action_scale", "slack", "shield")}
    assert repr(changed["shield"]) == repr(default["shield"])


def test_table_task_sizes_its_margin_from_a_trained_field_files_certificate(tiny_table_field, tmp_path):
    from redsdf.cli import main

    with pytest.raises(RedsdfError, match="no certified overestimate"):
        gym.make("redsdf/Table-v0", table_field=tiny_table_field)
    certified = str(tmp_path / "certified.pt")
    assert main(["eval", tiny_table_field, "--mesh", "builtin:table", "--certify", "--points", "2000", "--quiet",
                 "-o", certified]) == 0
    env = gym.make("redsdf/Table-v0", table_field=certified).unwrapped
    allowance = env.constraints["table"].fields[0].certified_overestimate
    assert allowance > 0 and env.field_margin == pytest.approx(env.margin + allowance)
    assert env.constraints["table"].margin == env.field_margin
    check_env(env, skip_render_check=True)


def test_hri_with_the_analytic_human_keeps_just_its_margin(analytic_kwargs):
    """The bounding spheres never read above the true distance, so they need no allowance."""
    env = gym.make("redsdf/HRI-v0", **analytic_kwargs["hri"]).unwrapped
    assert analytic_kwargs["hri"]["human_field"].certified_overestimate == 0.0
    assert env.human_field_margin == env._human_margin == 0.03


def test_compiled_atacom_traces_the_whole_hri_step_and_matches_eager():
    """``atacom_settings(task, compile=True)`` on the hardest task (pretrained table and articulated
    human fields, differentiated by autograd inside the step): one graph, no graph break, and the
    same controls as the eager step up to the float32 fields' rounding."""
    import torch
    from torch._dynamo.utils import counters

    counters.clear()
    compiled = ATACOMWrapper(gym.make("redsdf/HRI-v0"), **atacom_settings("hri", compile=True, shield=False))
    eager = ATACOMWrapper(compiled.env, **atacom_settings("hri", shield=False)).atacom
    base = compiled.unwrapped
    compiled.action_space.seed(0)
    compiled.reset(seed=0)
    for _ in range(8):
        action = compiled.action_space.sample()
        args = [torch.as_tensor(np.asarray(v, dtype=np.float64))[None]
                for v in (base.state, action * compiled.action_scale, base.external_state, base.external_velocity)]
        with torch.no_grad():
            u_eager = eager(*args)
        np.testing.assert_allclose(compiled.action(action), u_eager[0].numpy(), atol=1e-4)
        compiled.step(action)
    assert counters["stats"]["unique_graphs"] == 1 and not counters["graph_break"]


def test_screened_rows_of_the_pretrained_hri_fields_match_the_exact_ones_where_they_matter():
    """The shield's screened table and human rows: within 1 mm of the exact rows wherever only points
    within the cutoff decide these (rows above -(cutoff - margin - largest sphere radius), less 1 cm
    for the soft minimum), and never below the exact rows by more than 3 mm elsewhere (the far-field
    bounds are lower bounds of the distance)."""
    import torch

    env = gym.make("redsdf/HRI-v0").unwrapped
    rng = np.random.default_rng(0)
    q = torch.as_tensor(rng.uniform(env.lower, env.upper, (300, 7)))
    env.reset(seed=0)
    z = torch.as_tensor(env.scene_snapshot()["configs"][rng.integers(0, 200, 300)])
    with torch.no_grad():
        for constraint in (env.constraints["table"], env.constraints["human"]):
            args = (q, z) if constraint.external_dim else (q,)
            exact, screened = constraint.value(*args), constraint.screened_value(*args, 0.2)
            near = exact > -(0.2 - constraint.margin - float(constraint.radii.max()) - 0.01)
            assert near.any()
            assert (screened - exact)[near].abs().max() < 1e-3
            assert (screened - exact).min() > -3e-3


def test_the_shielded_hri_step_records_its_backups(analytic_kwargs):
    settings = atacom_settings("hri")  # the shield is HRI's default
    assert "BackupShield(watch=['table', 'human'], trigger=['human']" in repr(settings["shield"])
    assert "shield" not in atacom_settings("hri", shield=False) and "shield" not in atacom_settings("table")
    assert "shield" not in atacom_settings("table", shield=False)
    assert atacom_settings("hri", compile=True)["shield"].compile
    env = ATACOMWrapper(gym.make("redsdf/HRI-v0", **analytic_kwargs["hri"]), **settings)
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(20):
        info = env.step(env.action_space.sample())[-1]
        assert isinstance(info["shield_backup"], bool) and not info["contact"]
        assert info["shield_trigger"] in (("human",) if info["shield_backup"] else ("",))
        assert not (info["shield_screened"] and info["shield_backup"]) and isinstance(info["shield_reused"], bool)
    with pytest.raises(RedsdfError, match="hri task only"):
        atacom_settings("table", shield=True)
    with pytest.raises(RedsdfError, match="hri task only"):
        atacom_settings("navigation", shield_choice="nearest")
    assert atacom_settings("hri", shield_choice="nearest")["shield"].choice == "nearest"
    with pytest.raises(RedsdfError, match="needs the shield"):
        atacom_settings("hri", shield=False, shield_choice="nearest")
    with pytest.raises(RedsdfError, match="True or False"):
        atacom_settings("hri", shield="yes")
    assert atacom_settings("hri", shield_observation=True)["shield_observation"] is True
    assert atacom_settings("hri")["shield"].reuse and not atacom_settings("hri", shield_reuse=False)["shield"].reuse
    with pytest.raises(RedsdfError, match="shield_observation True needs the shield"):
        atacom_settings("hri", shield=False, shield_observation=True)
    with pytest.raises(RedsdfError, match="hri task only"):
        atacom_settings("table", shield_observation=True)
    with pytest.raises(RedsdfError, match="choice 'near' is unknown"):
        atacom_settings("hri", shield=True, shield_choice="near")
