"""Generated motions for the 36-joint example-robot-data human (in place of SMPL/AMASS data).

The licence-gated motion-capture data of the reference cannot be shipped, so plausible poses
are synthesised in the human model's own joints. Conventions of that model (all checked with
its FK): at q = 0 it stands upright with the arms hanging; on both sides ``*_Z`` is flexion
(positive = forward; the knees bend positively backward), ``*_X`` on hips and shoulders is
abduction, ``*_Y`` is axial rotation, ``middle_*_Z`` bends the spine / head forward and
``middle_thoracic_Y`` twists the chest to the left. The pelvis is the fixed root, so leg
motions lift the feet (walking is marching in place).

Motions (``kind``):

- ``"random"``: key poses uniform within the joint limits every 0.8-1.5 s, joined by
  minimum-jerk transitions.
- ``"walk"``: marching in place, alternating hip/knee/ankle lifts with counter-swinging arms.
- ``"reach"``: repeated reaches of one arm (random side) to random targets and back.
- ``"handover"``: one arm offers an object forward at chest height, palm up, holds, withdraws.
- ``"bend"``: repeated forward bends of the spine with the arms hanging down.

Every trajectory is C2-smooth in time (sums of sines and minimum-jerk segments that start and
end at rest) and is built inside the joint limits; a final clamp to the limits only guards
against rounding.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from redsdf.errors import RedsdfError

HUMAN_MOTIONS = ("random", "walk", "reach", "handover", "bend")
_REST_ELBOW = 0.2  # rad, elbow flexion between episodes


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 10τ³ - 15τ⁴ + 6τ⁵ on τ clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _episode_profile(t: np.ndarray, start: float, duration: float, hold: float) -> np.ndarray:
    """0 -> 1 -> 0 over [start, start + duration]; the middle fraction ``hold`` stays at 1."""
    ramp = duration * (1.0 - hold) / 2.0
    rise = _min_jerk((t - start) / ramp)
    fall = _min_jerk((t - start - duration + ramp) / ramp)
    return rise - fall


class _Pose:
    """A (T, Q) trajectory addressed by joint name; ``side`` fills the ``{side}`` placeholder."""

    def __init__(self, names: list[str], frames: int):
        self.index = {n: i for i, n in enumerate(names)}
        self.q = np.zeros((frames, len(names)))

    def add(self, joint: str, values: np.ndarray | float, side: str = "") -> None:
        self.q[:, self.index[joint.format(side=side)]] += values


def _walk(pose: _Pose, t: np.ndarray, rng: np.random.Generator) -> None:
    omega = 2.0 * np.pi / rng.uniform(0.9, 1.3)
    hip, arm = rng.uniform(0.35, 0.7), rng.uniform(0.2, 0.5)
    phase = omega * t + rng.uniform(0.0, 2.0 * np.pi)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        lift = ((1.0 + sign * np.sin(phase)) / 2.0) ** 2
        pose.add("{side}_hip_Z", hip * lift, side)
        pose.add("{side}_knee_Z", 2.0 * hip * lift, side)
        pose.add("{side}_ankle_Z", -0.4 * hip * lift, side)
        pose.add("{side}_shoulder_Z", -sign * arm * np.sin(phase), side)
        pose.add("{side}_shoulder_X", 0.08, side)
        pose.add("{side}_elbow_Z", 0.3 + 0.3 * lift, side)
    pose.add("middle_lumbar_X", 0.05 * np.sin(phase))
    pose.add("middle_thoracic_Y", 0.08 * np.sin(phase))


def _episodes(pose: _Pose, t: np.ndarray, rng: np.random.Generator, hold: float,
              one: Callable[[_Pose, np.ndarray, np.random.Generator, str], None]) -> None:
    """Rest pose (elbows slightly bent) plus episodes of 2.5-4 s separated by 0.2-0.8 s of rest."""
    for side in ("left", "right"):
        pose.add("{side}_elbow_Z", _REST_ELBOW, side)
    start = rng.uniform(0.0, 0.5)
    while start < t[-1]:
        duration = rng.uniform(2.5, 4.0)
        profile = _episode_profile(t, start, duration, hold)
        one(pose, profile, rng, str(rng.choice(["left", "right"])))
        start += duration + rng.uniform(0.2, 0.8)


def _reach_once(pose: _Pose, p: np.ndarray, rng: np.random.Generator, side: str) -> None:
    toward = 1.0 if side == "left" else -1.0
    pose.add("{side}_shoulder_Z", rng.uniform(0.5, 1.8) * p, side)
    pose.add("{side}_shoulder_X", rng.uniform(0.0, 0.6) * p, side)
    pose.add("{side}_shoulder_Y", rng.uniform(-0.3, 0.5) * p, side)
    pose.add("{side}_elbow_Z", rng.uniform(-_REST_ELBOW, 0.6) * p, side)
    pose.add("middle_lumbar_Z", rng.uniform(0.0, 0.3) * p)
    pose.add("middle_thoracic_Y", toward * rng.uniform(0.0, 0.3) * p)
    pose.add("middle_cervical_Z", rng.uniform(0.0, 0.3) * p)
    pose.add("middle_cervical_Y", toward * rng.uniform(0.0, 0.5) * p)


def _handover_once(pose: _Pose, p: np.ndarray, rng: np.random.Generator, side: str) -> None:
    pose.add("{side}_shoulder_Z", rng.uniform(0.9, 1.4) * p, side)
    pose.add("{side}_shoulder_X", rng.uniform(0.0, 0.3) * p, side)
    pose.add("{side}_elbow_Z", rng.uniform(0.2, 0.7) * p, side)
    pose.add("{side}_elbow_Y", rng.uniform(0.5, 1.5) * p, side)
    pose.add("{side}_wrist_Z", rng.uniform(-0.3, 0.3) * p, side)
    pose.add("middle_lumbar_Z", rng.uniform(0.0, 0.2) * p)
    pose.add("middle_cervical_Z", rng.uniform(0.1, 0.4) * p)


def _bend_once(pose: _Pose, p: np.ndarray, rng: np.random.Generator, side: str) -> None:
    lumbar, thoracic = rng.uniform(0.4, 0.9), rng.uniform(0.2, 0.6)
    hang = rng.uniform(0.6, 1.0) * (lumbar + thoracic)
    pose.add("middle_lumbar_Z", lumbar * p)
    pose.add("middle_thoracic_Z", thoracic * p)
    pose.add("middle_cervical_Z", -rng.uniform(0.0, 0.4) * p)
    for arm in ("left", "right"):
        pose.add("{side}_shoulder_Z", hang * p, arm)
        pose.add("{side}_elbow_Z", rng.uniform(0.0, 0.4) * p, arm)


def _random(pose: _Pose, t: np.ndarray, rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray) -> None:
    key_time, current = 0.0, rng.uniform(lower, upper)
    while key_time <= t[-1]:
        span = rng.uniform(0.8, 1.5)
        target = rng.uniform(lower, upper)
        first, stop = np.searchsorted(t, [key_time, key_time + span])
        blend = _min_jerk((t[first:stop] - key_time) / span)[:, None]
        pose.q[first:stop] = current + blend * (target - current)
        key_time, current = key_time + span, target


def human_motion(kind: str, T: int, seed: int = 0, fps: float = 30.0, robot=None) -> torch.Tensor:
    """A generated motion of the human model.

    Args:
        kind: one of :data:`HUMAN_MOTIONS`.
        T: number of frames.
        seed: random seed; the same arguments give the same motion.
        fps: frames per second (the motions' speeds are in real time).
        robot: the human :class:`~redsdf.kinematics.Robot` (default ``load_robot("human")``,
            which needs the ``robots`` extra).

    Returns:
        (T, Q) configurations in rad, in ``robot.joint_names`` order (default dtype, CPU),
        within the joint limits.
    """
    if kind not in HUMAN_MOTIONS:
        raise RedsdfError(f"unknown human motion '{kind}': use one of {', '.join(HUMAN_MOTIONS)}")
    if T < 1 or fps <= 0:
        raise RedsdfError(f"human_motion needs T >= 1 and fps > 0, got T={T}, fps={fps}")
    if robot is None:
        from redsdf.kinematics.robot import load_robot

        robot = load_robot("human")
    missing = sorted({"middle_lumbar_Z", "left_shoulder_Z", "right_knee_Z"} - set(robot.joint_names))
    if missing:
        raise RedsdfError("human_motion needs the example-robot-data human model, but the robot lacks "
                          f"joints {missing}: pass load_robot('human')")
    lower, upper = (v.double().numpy() for v in robot.joint_limits)
    rng = np.random.default_rng(seed)
    t = np.arange(T) / fps
    pose = _Pose(robot.joint_names, T)
    if kind == "random":
        _random(pose, t, rng, lower, upper)
    elif kind == "walk":
        _walk(pose, t, rng)
    else:
        once = {"reach": _reach_once, "handover": _handover_once, "bend": _bend_once}[kind]
        _episodes(pose, t, rng, 0.4 if kind == "handover" else 0.2, once)
    return torch.as_tensor(np.clip(pose.q, lower, upper), dtype=torch.get_default_dtype())
