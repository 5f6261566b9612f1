"""The cheaper BackupShield on HRI's pretrained fields: its screen is exact where it decides and
conservative everywhere, and it makes the exhaustive shield's decisions."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import redsdf.envs  # noqa: F401  (registers the tasks)
from redsdf.wrappers import BackupShield

STATES = 80


@pytest.fixture(scope="module")
def hri():
    """HRI with its pretrained fields, and random arm states beside the first episode's human: ``(env,
    configurations q (N, 7), human frames t (N,), proposals (N, 7) within the speed limits)``."""
    env = gym.make("redsdf/HRI-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    q = rng.uniform(env.lower, env.upper, (STATES, 7))
    frames = rng.integers(1, 180, STATES)
    limits = env.action_space.high.astype(np.float64)
    proposals = rng.uniform(-1.0, 1.0, (STATES, 7)) * limits
    return env, q, frames, proposals


def place(env, shield: BackupShield, q: np.ndarray, frame: int) -> None:
    """The arm at ``q``, the human at ``frame`` of the episode, the tracker having seen the frame before."""
    env.state = q.copy()
    env.restore_scene({**env.scene_snapshot(), "time": int(frame)})
    shield.reset(observed=env.scene_snapshot()["configs"][frame - 1])


def test_the_far_field_screen_equals_the_full_rows_where_it_decides_and_never_hides_a_trigger(hri):
    env, q, frames, proposals = hri
    shield = BackupShield(watch=["table", "human"], trigger=["human"])
    members = [env.constraints["table"], env.constraints["human"]]
    exact_states = open_states = triggered = 0
    for qi, t, u in zip(q, frames, proposals):
        place(env, shield, qi, t)
        s, u = torch.as_tensor(qi), torch.as_tensor(u)[None]
        z, checked = shield.predict(env, *shield._observe(env, torch.float64))
        with torch.no_grad():
            far, exact = shield.far_rows(env, s, u, z, int(checked[-1]), ["table", "human"])  # (2, H) each
            flat, zs = shield._rollout(env, s, u, z, int(checked[-1]))
            full = torch.stack([c.screened_value(flat, zs if c.external_dim else None, shield.cutoff).amax(-1)
                                for c in members])
        # where the screen is exact, its rows are the full check's, bit for bit; so a state the
        # full check finds inside a margin is never screened out
        assert torch.equal(far[exact], full[exact])
        assert not (exact & (far < 0) & (full >= 0)).any()
        exact_states, open_states = exact_states + int(exact.sum()), open_states + int((~exact).sum())
        triggered += bool((full[1] >= 0).any())
    assert exact_states > 0 and open_states > 0 and triggered > 0  # every kind of state was met


@pytest.mark.parametrize("choice", BackupShield.CHOICES)
def test_the_screened_shield_sends_what_the_exhaustive_one_sends(hri, choice):
    env, q, frames, proposals = hri
    screened = BackupShield(watch=["table", "human"], trigger=["human"], choice=choice, reuse=False)
    exhaustive = BackupShield(watch=["table", "human"], trigger=["human"], choice=choice, reuse=False, screen=False)
    limits = torch.as_tensor(env.action_space.high, dtype=torch.float64)
    kinds = set()
    for qi, t, u in zip(q[:40], frames[:40], proposals[:40]):
        sent = []
        for shield in (screened, exhaustive):
            place(env, shield, qi, t)
            sent.append(shield(env, torch.as_tensor(u), limits))
        (u_a, a), (u_b, b) = sent
        assert torch.equal(u_a, u_b)
        assert (a.backup, a.trigger, a.predicted, a.reused) == (b.backup, b.trigger, b.predicted, b.reused)
        assert not b.screened and not (a.screened and a.backup)
        kinds.add((a.screened, a.backup))
    assert {(True, False), (False, True)} <= kinds  # screened-out checks and backups both occurred
