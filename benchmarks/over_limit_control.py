"""ATACOM's two controls for steps where the safety terms alone exceed the speed limits, compared
on the same states of an arm task (HRI by default, where such steps happen).

A policy that drives the arm's tool centre point at each target as a trained agent does (the
damped least-squares joint velocity towards it, plus Gaussian noise, as the agent's action)
runs ``--steps`` steps per seed through :class:`~redsdf.wrappers.ATACOMWrapper` with
:func:`redsdf.envs.atacom_settings`. Every state where ATACOM's safety terms exceed the limits
is kept (:meth:`~redsdf.envs.arm.ArmReachEnv.snapshot`); ``--collect-with`` chooses which of
the two controls drives this run, as each leads to different states. From each kept state, both
``over_limit`` controls of :class:`~redsdf.constraints.ATACOM` take one step: ``"barrier"``
(the default: ``k̇ ≤ -λ k`` on every row as far as the limits allow) and ``"pseudo-inverse"``
(the pseudo-inverse's own objective within the limits). Counted after the step: the steps
with some constraint row violated (learned fields, ``k > 0``: inside the declared margin), the
rows that were safe before the step and violated after it, the mean of the largest row value
where positive (m), and the exact audit's closest distance and margin violations.

    python -m benchmarks.over_limit_control                  # HRI, 2 seeds x 20000 steps, 1 thread
    python -m benchmarks.over_limit_control --collect-with pseudo-inverse \\
        --output benchmarks/results/over_limit_control_collected_with_pinv.json
    python -m benchmarks.over_limit_control --steps 2000 --seeds 1

Prints one JSON document (without the per-state row values) and writes
``benchmarks/results/over_limit_control.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.constraints import ATACOM
from redsdf.constraints.atacom import OVER_LIMIT_CONTROLS
from redsdf.envs import TASKS, atacom_settings
from redsdf.envs.arm import EE_LINK, ArmReachEnv
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper

ARM_TASKS = ("table", "shelf", "hri")
POLICY_GAIN = 8.0  # 1/s: joint velocity per m of TCP error, before the action scale
POLICY_NOISE = 0.3  # std of the Gaussian noise on the agent's action in [-1, 1]


def reaching_action(env: ArmReachEnv, action_scale: float, rng: np.random.Generator) -> np.ndarray:
    """Agent action ``(7,)`` in ``[-1, 1]``: the joint velocity that moves the TCP at the target
    (pseudo-inverse of the TCP's position Jacobian), over the tangent speed, plus noise."""
    q = torch.as_tensor(env.state)
    tcp_link = env.robot.link_names.index(EE_LINK)

    def tcp(x: torch.Tensor) -> torch.Tensor:
        return env.robot.fk(x)[tcp_link, :3, 3]

    jacobian = torch.autograd.functional.jacobian(tcp, q).numpy()
    velocity = np.linalg.pinv(jacobian) @ (env.target - tcp(q).detach().numpy()) * POLICY_GAIN
    return np.clip(velocity / action_scale + POLICY_NOISE * rng.standard_normal(len(velocity)), -1.0, 1.0)


def collect(task: str, steps: int, seed: int, compile: bool,
            over_limit: str) -> tuple[list[tuple[dict, np.ndarray]], dict]:
    """Run the reaching policy under ATACOM with the ``over_limit`` control; keep (snapshot,
    action) of every over-limit step, and count the run's own contacts, margin violations and
    over-limit steps."""
    env = ATACOMWrapper(gym.make(TASKS[task][0]), over_limit=over_limit, **atacom_settings(task, compile, shield=False))
    base = env.unwrapped
    if not isinstance(base, ArmReachEnv):
        raise RedsdfError(f"task {task!r} is not an arm task: choose table, shelf or hri")
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    kept, counts = [], {"steps": steps, "contacts": 0, "margin_violations": 0, "over_limit_steps": 0, "episodes": 1}
    for _ in tqdm(range(steps), desc=f"{task} seed {seed}: reaching under ATACOM", unit="step", mininterval=2.0):
        action = reaching_action(base, env.action_scale, rng)
        snapshot = base.snapshot()
        _, _, terminated, truncated, info = env.step(action)
        counts["contacts"] += info["contact"]
        counts["margin_violations"] += info["margin_violation"]
        if info["atacom_bounds_violated"]:
            counts["over_limit_steps"] += 1
            kept.append((snapshot, action))
        if terminated or truncated:
            env.reset()
            counts["episodes"] += 1
    return kept, counts


def state_tensors(env: ArmReachEnv) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """The task's state ``s``, external state ``z`` and its velocity as ``(1, ·)`` float64 tensors
    (``None`` where the task has no moving body)."""
    return tuple(None if v is None else torch.as_tensor(np.asarray(v, dtype=np.float64))[None]
                 for v in (env.state, getattr(env, "external_state", None), getattr(env, "external_velocity", None)))


def compare(task: str, kept: list[tuple[dict, np.ndarray]]) -> dict:
    """Step once from every kept state with each ``over_limit`` control; the outcomes per control."""
    env = gym.make(TASKS[task][0]).unwrapped
    env.reset(seed=0)
    settings = atacom_settings(task, shield=False)
    scale = settings.pop("action_scale")
    settings.pop("compile")
    limits = torch.as_tensor(env.action_space.high, dtype=torch.float64)
    controllers = {name: ATACOM(env.constraints, env.dynamics, control_limits=limits, over_limit=name, **settings)
                   for name in OVER_LIMIT_CONTROLS}
    constraints = env.constraints
    outcomes: dict[str, dict[str, list]] = {name: {"k_max": [], "newly": [], "exact": [], "margin": []}
                                            for name in controllers}
    for snapshot, action in tqdm(kept, desc="both controls from the kept states", unit="state", mininterval=2.0):
        for name, atacom in controllers.items():
            env.restore(snapshot)
            s, z, z_dot = state_tensors(env)
            with torch.no_grad():
                before = constraints.value(s, z)
                u = atacom(s, torch.as_tensor(action, dtype=torch.float64)[None] * scale, z, z_dot)
            _, _, _, _, info = env.step(u[0].numpy())
            with torch.no_grad():
                after = constraints.value(*state_tensors(env)[:2])
            out = outcomes[name]
            out["k_max"].append(float(after.max()))
            out["newly"].append(int(((after > 0) & (before <= 0)).sum()))
            out["exact"].append(float(info["exact_distance"]))
            out["margin"].append(bool(info["margin_violation"]))
    summary = {}
    for name, out in outcomes.items():
        k_max = np.array(out["k_max"])
        summary[name] = {"steps_with_a_violated_row": int((k_max > 0).sum()),
                         "rows_carried_across_their_boundary": int(sum(out["newly"])),
                         "mean_positive_k_max_m": float(np.maximum(k_max, 0).mean()) if len(k_max) else None,
                         "max_k_m": float(k_max.max()) if len(k_max) else None,
                         "exact_contacts": int(sum(d <= 0 for d in out["exact"])),
                         "exact_margin_violations": int(sum(out["margin"])),
                         "closest_exact_distance_m": float(min(out["exact"])) if out["exact"] else None}
    return {"controls": summary, "k_max_after_step": {name: out["k_max"] for name, out in outcomes.items()}}


def plot(k_max: dict[str, list[float]], path: Path) -> None:
    """Largest constraint row after the step from each kept state, sorted, per control."""
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, values in k_max.items():
        ax.plot(1e3 * np.sort(values)[::-1], label=name)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("kept over-limit states, sorted")
    ax.set_ylabel("largest row k after the step (mm)")
    ax.set_title("over-limit steps' controls (k > 0: inside the margin)", fontsize=10)
    ax.legend()
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "over_limit_control", threads=1)
    parser.add_argument("--task", default="hri", choices=ARM_TASKS, help="an arm task (default hri)")
    parser.add_argument("--steps", type=int, default=20_000, help="steps of the reaching policy per seed")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--compile", action="store_true", help="torch.compile the collecting run's ATACOM")
    parser.add_argument("--collect-with", choices=OVER_LIMIT_CONTROLS, default="barrier",
                        help="the over-limit control of the collecting run (default barrier)")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    started = time.perf_counter()
    kept, runs = [], []
    for seed in range(args.seeds):
        states, counts = collect(args.task, args.steps, seed, args.compile, args.collect_with)
        kept += states
        runs.append({"seed": seed, **counts})
    result = compare(args.task, kept)
    doc = {"task": args.task, "collected_with": args.collect_with,
           "policy": {"gain_per_s": POLICY_GAIN, "noise_std": POLICY_NOISE},
           "collecting_runs": runs, "kept_states": len(kept), **result, "wall_s": time.perf_counter() - started}
    plot(result["k_max_after_step"], png_path)
    doc = _common.write_json(json_path, doc, echo=False)
    print(json.dumps({k: v for k, v in doc.items() if k != "k_max_after_step"}, indent=2))
    return 0


if __name__ == "__main__":
    _common.run(main)
