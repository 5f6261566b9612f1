"""What HRI's backup shield costs per step, beside ATACOM's compiled control, under random actions.

One HRI environment (pretrained fields) under ``ATACOMWrapper`` with
``atacom_settings("hri", compile=True)`` (its default shield, its screen compiled too), driven
by random agent actions (each held for ``--hold`` steps). Each step the wrapper's control is
timed, and within it the shield's call (the proposal's check and, when it calls for a backup,
the plan or the reused backup's check). Reported: the shield's median and 95th percentile on
check-only and on backup steps, its mean per step, the shares of backup steps, of checks the
far-field screen decided alone and of backups reused, and ATACOM's own part (the control less
the shield) for scale. The first call (which compiles) is left out and timed apart.

    python -m benchmarks.shield_cost                 # 2000 steps, 1 thread, about 2 minutes

Prints one JSON document and writes ``benchmarks/results/shield_cost.json`` (or ``--output``).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from benchmarks import _common
from redsdf.envs import atacom_settings
from redsdf.errors import RedsdfError
from redsdf.rl.safety_cost import TimedShield
from redsdf.wrappers import ATACOMWrapper


def _ms(values: list[float]) -> dict:
    values = 1e3 * np.asarray(values)
    return {"n": len(values), "median": float(np.median(values)) if len(values) else None,
            "p95": float(np.percentile(values, 95)) if len(values) else None}


def run(steps: int, hold: int, seed: int) -> dict:
    """Time ``steps`` shielded HRI controls under random actions held ``hold`` steps; the timings in ms."""
    settings = atacom_settings("hri", compile=True)
    shield = TimedShield(settings.pop("shield"))
    env = ATACOMWrapper(gym.make("redsdf/HRI-v0"), shield=shield, **settings)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    started = time.perf_counter()
    env.action(env.action_space.sample())  # compiles
    first_call_s = time.perf_counter() - started
    shield.calls.clear()
    controls = []
    for t in tqdm(range(steps), desc="hri: shield cost", unit="step", mininterval=2.0):
        if t % hold == 0:
            action = env.action_space.sample()
        started = time.perf_counter()
        u = env.action(action)
        controls.append(time.perf_counter() - started)
        _, _, terminated, truncated, _ = env.env.step(u)
        if terminated or truncated:
            env.reset()
    spans, backup, screened, reused = (np.asarray(column) for column in zip(*shield.calls))
    return {"steps": steps, "hold": hold, "seed": seed, "shield_settings": repr(shield.shield),
            "first_call_s": first_call_s, "backup_share": float(backup.mean()),
            "screened_share": float(screened.mean()),
            "reused_share_of_backups": float(reused[backup].mean()) if backup.any() else None,
            "shield_ms": {"check_only_steps": _ms(list(spans[~backup])), "backup_steps": _ms(list(spans[backup])),
                          "mean_per_step": 1e3 * float(spans.mean())},
            "atacom_ms": {"median": 1e3 * float(np.median(np.asarray(controls) - spans))}}


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "shield_cost", threads=1)
    parser.add_argument("--steps", type=int, default=2000, help="steps (default 2000)")
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    json_path, _ = _common.output_paths(args.output)
    if args.steps < 1 or args.hold < 1:
        raise RedsdfError(f"--steps and --hold must be at least 1, got {args.steps} and {args.hold}")
    _common.pin_threads(args.threads)
    started = time.perf_counter()
    doc = {"task": "hri", **run(args.steps, args.hold, args.seed)}
    doc["wall_s"] = time.perf_counter() - started
    _common.write_json(json_path, doc)
    return 0


if __name__ == "__main__":
    _common.run(main)
