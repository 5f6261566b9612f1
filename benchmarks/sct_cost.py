"""What a shared control template costs per step, against the task's own step (issue 26's target: at most 10 %).

For each task the RL-SCT-Shaped stack of ``redsdf bench sct`` (:func:`redsdf.rl.sct_bench.make_sct_env`:
the task, timed, inside :class:`~redsdf.wrappers.SCTWrapper` with the built-in template, timed)
runs random template inputs, each held for ``--hold`` steps, with the episodes' resets between.
``sct_ms`` is the wrapper's time less the task's, per step, as in the training runs'
``ms_per_step``; ``overhead_frac`` = sct_ms / env_ms. The steps per phase say where the time
was spent: random inputs stay mostly in the first phases.

    python -m benchmarks.sct_cost                         # pour and insert, 2,000 steps each, 1 thread
    python -m benchmarks.sct_cost --tasks pour --steps 500

Prints one JSON document and writes ``benchmarks/results/sct_cost.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.envs import SCT_TASKS

#: the issue's bound on the SCT's share of the task's step
TARGET_OVERHEAD_FRAC = 0.10


def run_task(task: str, steps: int, hold: int, seed: int) -> dict:
    """Mean ms per step of ``task``'s own step and of the SCT on top, over ``steps`` random-input steps."""
    from redsdf.rl.sct_bench import make_sct_env

    inner, outer = make_sct_env(task, "rl-sct-shaped")
    rng = np.random.default_rng(seed)
    outer.reset(seed=seed)
    phases: Counter[str] = Counter()
    episodes = 0
    for t in tqdm(range(steps + 1), desc=f"{task}: random template inputs", unit="step", mininterval=2.0):
        if t % hold == 0:
            action = rng.uniform(-1.0, 1.0, outer.action_space.shape)
        _, _, terminated, truncated, info = outer.step(action)
        phases[info["sct_phase"]] += 1
        if terminated or truncated:
            episodes += 1
            outer.reset()
    outer.close()
    env_ms, total_ms = inner.mean_ms(), outer.mean_ms()
    return {"steps": steps, "episodes_ended": episodes, "steps_per_phase": dict(phases),
            "ms_per_step": {"env": env_ms, "sct": total_ms - env_ms},
            "overhead_frac": (total_ms - env_ms) / env_ms}


def plot(results: dict, path: Path) -> None:
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    tasks = list(results)
    env = [results[t]["ms_per_step"]["env"] for t in tasks]
    sct = [results[t]["ms_per_step"]["sct"] for t in tasks]
    x = np.arange(len(tasks))
    ax.bar(x, env, label="the task's step")
    ax.bar(x, sct, bottom=env, label="the SCT on top")
    for i, task in enumerate(tasks):
        ax.text(i, env[i] + sct[i], f"+{100 * results[task]['overhead_frac']:.0f} %", ha="center", va="bottom")
    ax.set_xticks(x, tasks)
    ax.set_ylabel(f"mean ms per step ({torch.get_num_threads()} torch thread(s))")
    ax.set_title(f"Shared control templates: the cost per step (target +{100 * TARGET_OVERHEAD_FRAC:.0f} %)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "sct_cost", threads=1)
    parser.add_argument("--tasks", default="pour,insert", help=f"comma-separated, of {', '.join(SCT_TASKS)}")
    parser.add_argument("--steps", type=int, default=2000, help="steps per task (default 2000)")
    parser.add_argument("--hold", type=int, default=5, help="steps each random input is held (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    tasks = _common.names(args.tasks, SCT_TASKS, "--tasks")
    _common.pin_threads(args.threads)
    results = {task: run_task(task, args.steps, args.hold, args.seed) for task in tasks}
    doc = {"settings": {"steps": args.steps, "hold": args.hold, "seed": args.seed, "setting": "rl-sct-shaped",
                        "target_overhead_frac": TARGET_OVERHEAD_FRAC}, "tasks": results}
    plot(results, png_path)
    _common.write_json(json_path, doc)
    return 0


if __name__ == "__main__":
    _common.run(main)
