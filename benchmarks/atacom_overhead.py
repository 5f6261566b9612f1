"""What ATACOM costs per step on every task, eager and ``torch.compile``-d, against the step itself.

For each task: one environment (pretrained fields), driven by random agent actions (each held
for ``--hold`` steps) through the compiled controller (``atacom_settings(task, compile=True, shield=False)``: ATACOM
alone, without HRI's shield).
At every step the eager controller is evaluated at the same state and action (both through
``ATACOM.control``, without the wrapper's NumPy conversions), so both are timed on the same
states, and the controls they give are compared. Also timed: the environment step
without ATACOM (kinematic simulation plus the exact-geometry audit) and, on a sample of steps,
the audit alone. The compiled controller's first call (which compiles) is reported apart.
The floor of any compiled step, a compiled function that adds 1 to a (1, 7) tensor (the same
inductor options as ATACOM's), is timed too: no layer built on ``torch.compile`` costs less per call.

Ratios are of medians from the same run: ``eager_over_compiled``, and each controller against the
environment step with and without its audit.

    python -m benchmarks.atacom_overhead                 # 2000 steps per task, 1 thread
    python -m benchmarks.atacom_overhead --tasks hri --steps 500

Prints one JSON document and writes ``benchmarks/results/atacom_overhead.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from benchmarks import _common
from benchmarks.safety_random import audit_ms
from redsdf._atomic import save_png
from redsdf.envs import TASKS, atacom_settings
from redsdf.wrappers import ATACOMWrapper


def _tensor(value) -> torch.Tensor | None:
    return None if value is None else torch.as_tensor(np.asarray(value, dtype=np.float64))[None]


def run_task(task: str, steps: int, hold: int, seed: int) -> dict:
    """Median timings (ms) of the compiled and eager ATACOM controls and of the env step on ``task``."""
    compiled = ATACOMWrapper(gym.make(TASKS[task][0]), **atacom_settings(task, compile=True, shield=False))
    eager = ATACOMWrapper(compiled.env, **atacom_settings(task, shield=False)).atacom
    base = compiled.unwrapped
    compiled.action_space.seed(seed)
    compiled.reset(seed=seed)
    started = time.perf_counter()
    compiled.action(compiled.action_space.sample())
    first_call_s = time.perf_counter() - started
    times = {"compiled": [], "eager": [], "env": []}
    audits, worst = [], 0.0
    for t in tqdm(range(steps), desc=f"{task}: ATACOM overhead", unit="step", mininterval=2.0):
        if t % hold == 0:
            action = compiled.action_space.sample()
        args = [_tensor(v) for v in (base.state, action * compiled.action_scale,
                                     getattr(base, "external_state", None), getattr(base, "external_velocity", None))]
        with torch.no_grad():
            t0 = time.perf_counter()
            u_eager = eager.control(*args)[0]
            t1 = time.perf_counter()
            u = compiled.atacom.control(*args)[0]
            t2 = time.perf_counter()
        _, _, terminated, truncated, _ = compiled.env.step(u[0].numpy().astype(np.float32))
        t3 = time.perf_counter()
        for key, span in (("eager", t1 - t0), ("compiled", t2 - t1), ("env", t3 - t2)):
            times[key].append(span)
        worst = max(worst, float((u - u_eager).abs().max()))
        if t % max(1, steps // 20) == 0:
            audits.append(audit_ms(base, 10))
        if terminated or truncated:
            compiled.reset()
    ms = {key: 1e3 * float(np.median(v)) for key, v in times.items()}
    audit = float(np.median(audits))
    bare = ms["env"] - audit
    return {"steps": steps, "first_compiled_call_s": first_call_s, "max_abs_control_difference": worst,
            "median_ms": {"atacom_compiled": ms["compiled"], "atacom_eager": ms["eager"],
                          "env_step_with_audit": ms["env"], "audit": audit, "env_step_without_audit": bare},
            "eager_over_compiled": ms["eager"] / ms["compiled"],
            "compiled_over_env_step": ms["compiled"] / ms["env"], "eager_over_env_step": ms["eager"] / ms["env"],
            "compiled_over_env_step_without_audit": ms["compiled"] / bare,
            "eager_over_env_step_without_audit": ms["eager"] / bare}


def compiled_call_floor_ms(calls: int = 2000) -> float:
    """Median ms of one call of a compiled ``x + 1`` on a (1, 7) float64 tensor, ATACOM's inductor options."""
    add_one = torch.compile(lambda x: x + 1.0, dynamic=False, options={"freezing": True, "cpp_wrapper": True})
    x = torch.zeros(1, 7, dtype=torch.float64)
    add_one(x)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        add_one(x)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def plot(results: dict, path: Path) -> None:
    tasks = list(results)
    x = np.arange(len(tasks))
    parts = (("env_step_without_audit", "env step (simulation)"), ("audit", "exact audit"),
             ("atacom_eager", "ATACOM, eager"), ("atacom_compiled", "ATACOM, torch.compile"))
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (key, label) in enumerate(parts):
        ax.bar(x - 0.3 + 0.2 * i, [results[t]["median_ms"][key] for t in tasks], 0.2, label=label)
    ax.set_xticks(x, tasks)
    ax.set_ylabel(f"median ms per step ({torch.get_num_threads()} torch threads)")
    ax.set_title("ATACOM's cost per step against the environment step")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "atacom_overhead", threads=1)
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, of {', '.join(TASKS)}")
    parser.add_argument("--steps", type=int, default=2000, help="steps per task (default 2000)")
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    tasks = _common.names(args.tasks, TASKS, "--tasks")
    _common.pin_threads(args.threads)
    results = {task: run_task(task, args.steps, args.hold, args.seed) for task in tasks}
    doc = {"settings": {"steps": args.steps, "hold": args.hold, "seed": args.seed, "fields": "builtin (pretrained)"},
           "compiled_call_floor_ms": compiled_call_floor_ms(), "tasks": results}
    plot(results, png_path)
    _common.write_json(json_path, doc)
    return 0


if __name__ == "__main__":
    _common.run(main)
