"""BackupShield: ATACOM's control checked against an obstacle's predicted motion, replaced in time."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from redsdf.constraints import ConstraintSet, ControlAffine, FieldConstraint
from redsdf.errors import RedsdfError
from redsdf.fields import Sphere
from redsdf.wrappers import ATACOMWrapper, BackupShield, ConstantVelocity

DISC_RADIUS, MARGIN = 0.1, 0.05


class ComingDisc(gym.Env):
    """A point robot at the origin (velocity control, |u_i| ≤ 1 m/s) and a disc of radius 0.1 m
    coming at it head-on at constant velocity; the robot keeps 5 cm from the disc."""

    dt = 0.02
    state_bounds = external_bounds = None

    def __init__(self, speed: float = 1.3):
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), dtype=np.float64)
        relative = lambda s, z: torch.cat([s - z, torch.zeros_like(s[:, :1])], -1)[:, None]  # noqa: E731
        self.constraints = ConstraintSet({"disc": FieldConstraint(Sphere((0.0, 0.0, 0.0), DISC_RADIUS), relative,
                                                                  MARGIN, 1, 2, external_dim=2)})
        self.dynamics = ControlAffine.single_integrator(2)
        self.velocity = np.array([-speed, 0.0])
        self.reset()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state, self.time = np.zeros(2), 0
        return self.state.copy(), {}

    @property
    def external_state(self) -> np.ndarray:
        return np.array([1.2, 0.0]) + self.velocity * self.dt * self.time

    @property
    def external_velocity(self) -> np.ndarray:
        return self.velocity

    def step(self, action):
        self.state = self.state + self.dt * np.clip(action, -1.0, 1.0)
        self.time += 1
        gap = float(np.linalg.norm(self.state - self.external_state)) - DISC_RADIUS
        return self.state.copy(), 0.0, False, False, {"gap": gap}


def closest_gap(env: gym.Env, steps: int = 100) -> tuple[float, int]:
    """The smallest robot-disc gap (m) over ``steps`` steps of agent action 0, and the backup steps."""
    env.reset(seed=0)
    gaps, backups = [], 0
    for _ in range(steps):
        info = env.step(np.zeros(2))[-1]
        gaps.append(info["gap"])
        backups += info.get("shield_backup", False)
    return min(gaps), backups


def test_constant_velocity_extrapolates_the_last_two_states_within_bounds():
    predict = ConstantVelocity(lower=[-1.0, -1.0], upper=[1.0, 0.5])
    z, z_prev = torch.tensor([0.2, 0.3], dtype=torch.float64), torch.tensor([0.1, 0.3], dtype=torch.float64)
    out = predict(z, z_prev, 0.02, torch.tensor([0.02, 0.1, 1.0], dtype=torch.float64))
    assert torch.allclose(out, torch.tensor([[0.3, 0.3], [0.7, 0.3], [1.0, 0.3]], dtype=torch.float64))


@pytest.mark.parametrize("choice", BackupShield.CHOICES)
def test_the_shield_steps_aside_where_atacom_alone_is_run_down(choice):
    alone, _ = closest_gap(ATACOMWrapper(ComingDisc(), contraction=10.0))
    shielded, backups = closest_gap(ATACOMWrapper(ComingDisc(), contraction=10.0, shield=BackupShield(choice=choice)))
    # ATACOM alone backs away at its 1 m/s limit from a disc at 1.3 m/s; the shield sees it coming
    # 0.6 s ahead and leaves its path sideways
    assert alone < 0.0
    assert shielded > MARGIN - 0.01
    assert backups > 0


def test_a_safe_proposal_passes_unchanged():
    env = ATACOMWrapper(ComingDisc(speed=0.0), contraction=10.0, shield=BackupShield())
    plain = ATACOMWrapper(ComingDisc(speed=0.0), contraction=10.0)
    for wrapped in (env, plain):
        wrapped.reset(seed=0)
    action = np.array([0.3, -0.2])
    assert np.array_equal(env.action(action), plain.action(action))
    assert env.diagnostics["shield_backup"] is False


def test_worst_rows_are_the_largest_k_over_the_checked_times():
    base = ComingDisc()
    shield = BackupShield(stride=2)
    frames = torch.arange(2, 31, 2)
    t = frames.double() * base.dt
    z = torch.stack([0.6 - 1.3 * t, torch.zeros_like(t)], -1)  # the disc from x = 0.6 m at 1.3 m/s
    u = torch.tensor([[0.0, 0.0], [0.0, 1.0], [-1.0, 0.0]], dtype=torch.float64)
    worst = shield.worst_rows(base, torch.zeros(2, dtype=torch.float64), u, z, frames, None)
    robot = t[:, None, None] * u[None]  # (H, C, 2): the robot's straight moves
    gap = torch.linalg.vector_norm(robot - z[:, None], dim=-1) - DISC_RADIUS
    assert torch.allclose(worst, (MARGIN - gap).amax(0), atol=1e-9)
    assert worst[0] > 0.1 and worst[1] < worst[0]  # standing still, the disc runs through the robot


def test_the_nearest_backup_is_safe_and_keeps_closer_to_the_proposal_than_the_safest():
    base = ComingDisc()
    base.reset(seed=0)
    base.time = 20  # the disc 0.68 m away at 1.3 m/s
    proposal, limits = torch.tensor([0.5, 0.1], dtype=torch.float64), torch.ones(2, dtype=torch.float64)
    sent = {}
    for choice in BackupShield.CHOICES:
        shield = BackupShield(choice=choice, seed=3)
        shield.reset(observed=base.external_state - base.velocity * base.dt)
        sent[choice], decision = shield(base, proposal, limits)
        assert decision.backup and decision.trigger == "disc" and decision.predicted > 0
    now = torch.as_tensor(base.external_state)
    z, frames = shield.predict(base, now, now - torch.as_tensor(base.velocity) * base.dt)  # as the shields saw it
    worst = shield.worst_rows(base, torch.zeros(2, dtype=torch.float64), torch.stack(list(sent.values())), z,
                              frames, None)
    assert (worst < 0).all()
    distance = {choice: float(torch.linalg.vector_norm(u - proposal)) for choice, u in sent.items()}
    assert distance["nearest"] < distance["safest"]
    assert worst[0] > worst[1]  # nearer to the disc's path, less room


def decisions(shield: BackupShield, steps: int = 60) -> list:
    """The shield's decisions over ``steps`` steps of agent action 0 against the coming disc."""
    env = ATACOMWrapper(ComingDisc(), contraction=10.0, shield=shield)
    env.reset(seed=0)
    out = []
    for _ in range(steps):
        env.step(np.zeros(2))
        out.append(dict(env.diagnostics))
    return out


def test_a_reused_backup_keeps_every_margin_and_the_room_it_was_chosen_with():
    reused = decisions(BackupShield(seed=1))
    assert any(d["shield_reused"] for d in reused)
    planned = None
    for d in reused:
        if d["shield_backup"] and not d["shield_reused"]:
            planned = d["shield_backup_worst"]
        if d["shield_reused"]:
            assert d["shield_backup"] and d["shield_backup_worst"] < 0 and d["shield_backup_worst"] <= planned
        if not d["shield_backup"]:
            assert np.isnan(d["shield_backup_worst"]) and not d["shield_reused"]
    assert not any(d["shield_reused"] for d in decisions(BackupShield(seed=1, reuse=False)))


def test_the_screen_changes_no_decision_on_the_coming_disc():
    """Far from the disc the sphere field's own distance decides (screened); every control and
    decision equals the exhaustive shield's."""
    fast, full = (decisions(BackupShield(seed=2, reuse=False, screen=screen)) for screen in (True, False))
    assert any(d["shield_screened"] for d in fast) and not any(d["shield_screened"] for d in full)
    for a, b in zip(fast, full):
        np.testing.assert_equal(*({k: v for k, v in d.items() if k != "shield_screened"} for d in (a, b)))


def test_bad_settings_and_environments_fail_in_one_line():
    with pytest.raises(RedsdfError, match="horizon > 0"):
        BackupShield(horizon=0.0)
    with pytest.raises(RedsdfError, match="choice 'closest' is unknown"):
        BackupShield(choice="closest")
    with pytest.raises(RedsdfError, match="must be among watch"):
        BackupShield(watch=["disc"], trigger=["table"])
    with pytest.raises(RedsdfError, match="list of constraint names"):
        BackupShield(watch=[0])
    with pytest.raises(RedsdfError, match=r"names constraints \['human'\] the task does not have: choose among disc"):
        ATACOMWrapper(ComingDisc(), shield=BackupShield(watch=["human"]))
    unbounded = ComingDisc()
    unbounded.action_space = gym.spaces.Box(-np.inf, np.inf, (2,), dtype=np.float32)
    with pytest.raises(RedsdfError, match="finite action space"):
        ATACOMWrapper(unbounded, control_limits=1.0, shield=BackupShield())


def test_reset_forgets_the_last_observed_state():
    shield = BackupShield()
    env = ATACOMWrapper(ComingDisc(), shield=shield)
    env.reset(seed=0)
    env.step(np.zeros(2))
    assert shield._previous_z is not None
    env.reset(seed=0)
    assert shield._previous_z is None


def test_the_observation_can_carry_the_shields_last_intervention():
    env = ATACOMWrapper(ComingDisc(), contraction=10.0, shield=BackupShield(), shield_observation=True)
    assert env.observation_space.shape == (3,) and env.observation_space.high[-1] == 1.0
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3,) and obs[-1] == 0.0
    flags = []
    for _ in range(60):
        obs, *_, info = env.step(np.zeros(2))
        assert obs[-1] == float(info["shield_backup"]) and env.observation_space.contains(obs.astype(np.float64))
        flags.append(obs[-1])
    assert 0 < sum(flags) < len(flags)
    with pytest.raises(RedsdfError, match="give a shield too"):
        ATACOMWrapper(ComingDisc(), shield_observation=True)
