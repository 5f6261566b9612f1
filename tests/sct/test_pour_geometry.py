"""The built-in pour template's keep-outs hold the thermos of Pour-v0, not only points on it."""

import numpy as np

from redsdf.envs import pour
from redsdf.sct.builtin import THERMOS_CLEARANCE, THERMOS_LENGTH, THERMOS_POINTS, THERMOS_RADIUS


def test_the_template_thermos_is_the_task_thermos_and_its_spheres_contain_the_cylinder():
    assert (THERMOS_RADIUS, THERMOS_LENGTH) == (pour.THERMOS_RADIUS, pour.THERMOS_LENGTH)
    axis = np.array([p[2] for p in THERMOS_POINTS])
    assert axis[0] == 0.0 and np.isclose(axis[-1], -THERMOS_LENGTH)
    spacing = np.diff(-axis).max()
    assert np.hypot(THERMOS_RADIUS, spacing / 2) < THERMOS_RADIUS + THERMOS_CLEARANCE


def test_a_scripted_input_completes_the_builtin_pour_on_the_task():
    """Beside the mug, then towards its opening (the tilt follows the distance), then tilt: both balls in."""
    import gymnasium as gym

    from redsdf.wrappers import SCTWrapper

    env = SCTWrapper(gym.make("redsdf/Pour-v0"), "pour", reward="shaped")
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        for _ in range(200):
            if info["sct_phase"] == "pour":
                a = np.array([0.0, -1.0, 0.0])
            else:
                beside, over = np.array([0.0, 0.10, 0.20]), np.array([0.0, 0.0, 0.045])
                target = beside if info["sct_phase"] == "translational" else over
                d = target - env.unwrapped.tool_pose[:3, 3]
                a = d / np.abs(d).max() * min(1.0, np.linalg.norm(d) / 0.02)
            _, _, terminated, truncated, info = env.step(a.astype(np.float32))
            if terminated or truncated:
                break
        assert info["success"] and not info["collision"] and not info["spill"]
