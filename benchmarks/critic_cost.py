"""What D-ATACOM's learned constraint adds to ATACOM's step, per critic size, against the known constraints alone.

For each task one environment runs under ATACOM with its known constraints, driven by random
agent actions (each held for ``--hold`` steps). At every visited state the control is computed
twice, by ATACOM with the known constraints and by ATACOM with the known constraints plus the
learned :class:`~redsdf.critics.CVaRConstraint` of a feasibility critic
(:class:`~redsdf.wrappers.FeasibilityLearner`, one Gaussian per task constraint), in
alternating order, and each is timed. The cost of a critic does not depend on its weights, so
the critics are untrained. One critic training step (a batch of 256 transitions) is timed apart:
D-ATACOM takes one per environment step. ``--compile`` also times both controllers through
``torch.compile`` (each compiles on its first call, up to a minute on 2 cores).

``added_frac`` = (with the critic − known only) / known only, medians of the same run; the
issue's target is at most 0.25.

    python -m benchmarks.critic_cost                          # navigation, airhockey; 3 widths; 1 thread
    python -m benchmarks.critic_cost --tasks navigation --widths 256 --compile

Prints one JSON document and writes ``benchmarks/results/critic_cost.{json,png}`` (or ``--output``).
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.envs import TASKS, atacom_settings
from redsdf.errors import RedsdfError
from redsdf.wrappers import ATACOMWrapper, FeasibilityLearner, FeasibilitySettings


def _tensor(value) -> torch.Tensor | None:
    return None if value is None else torch.as_tensor(np.asarray(value, dtype=np.float64))[None]


def _median_ms(times: list[float]) -> float:
    return 1e3 * float(np.median(times))


def run_width(task: str, width: int, steps: int, hold: int, seed: int, compile: bool) -> dict:
    """Median ms of ATACOM's control with and without the learned constraint of a ``width`` x ``width`` critic."""
    learner = FeasibilityLearner(gym.make(TASKS[task][0]), FeasibilitySettings(hidden=(width, width)), seed=seed)
    known = ATACOMWrapper(learner, **atacom_settings(task, compile=compile))
    learned = ATACOMWrapper(learner, extra_constraints={"feasibility": learner.constraint},
                            **atacom_settings(task, compile=compile))
    base = known.unwrapped
    known.action_space.seed(seed)
    known.reset(seed=seed)
    times: dict[str, list[float]] = {"known": [], "learned": []}
    first_s: dict[str, float] = {}
    for t in tqdm(range(steps + 1), desc=f"{task}: {width}x{width} critic", unit="step", mininterval=2.0):
        if t % hold == 0:
            action = known.action_space.sample()
        args = [_tensor(v) for v in (base.state, action * known.action_scale, base.external_state,
                                     base.external_velocity)]
        order = (("known", known), ("learned", learned)) if t % 2 else (("learned", learned), ("known", known))
        with torch.no_grad():
            for name, wrapper in order:
                t0 = time.perf_counter()
                u = wrapper.atacom.control(*args)[0]
                elapsed = time.perf_counter() - t0
                if t == 0:
                    first_s[name] = elapsed
                else:
                    times[name].append(elapsed)
                if name == "known":
                    control = u
        _, _, terminated, truncated, _ = learner.step(control[0].numpy().astype(np.float32))
        if terminated or truncated:
            known.reset()
    batch, update = learner.sample_batch(), []
    for _ in range(50):
        t0 = time.perf_counter()
        learner.critic.update(batch)
        update.append(time.perf_counter() - t0)
    ms = {name: _median_ms(v) for name, v in times.items()}
    return {"width": width, "steps": steps, "compiled": compile, "first_call_s": first_s,
            "median_ms": {"atacom_known": ms["known"], "atacom_with_critic": ms["learned"],
                          "critic_update_batch_256": _median_ms(update)},
            "added_frac": (ms["learned"] - ms["known"]) / ms["known"]}


def plot(results: dict, path: Path) -> None:
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    labels, known, added = [], [], []
    for task, rows in results.items():
        for row in rows:
            labels.append(f"{task}\n{row['width']}x{row['width']}{' compiled' if row['compiled'] else ''}")
            known.append(row["median_ms"]["atacom_known"])
            added.append(row["median_ms"]["atacom_with_critic"] - row["median_ms"]["atacom_known"])
    x = np.arange(len(labels))
    ax.bar(x, known, label="ATACOM, known constraints")
    ax.bar(x, added, bottom=known, label="added by the learned CVaR constraint")
    for i, row in enumerate(r for rows in results.values() for r in rows):
        ax.text(i, known[i] + added[i], f"+{100 * row['added_frac']:.0f} %", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel(f"median ms per control ({torch.get_num_threads()} torch thread(s))")
    ax.set_title("D-ATACOM: the learned constraint's cost per ATACOM step")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "critic_cost", threads=1)
    parser.add_argument("--tasks", default="navigation,airhockey", help=f"comma-separated, of {', '.join(TASKS)}")
    parser.add_argument("--widths", default="256,128,64", help="hidden widths of the two-layer critics")
    parser.add_argument("--steps", type=int, default=1000, help="states per task and width (default 1000)")
    parser.add_argument("--hold", type=int, default=10, help="steps each random action is held (default 10)")
    parser.add_argument("--compile", action="store_true", help="also time the torch.compile-d controllers")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    tasks = _common.names(args.tasks, TASKS, "--tasks")
    try:
        widths = [int(w) for w in args.widths.split(",")]
    except ValueError:
        raise RedsdfError(f"--widths takes comma-separated whole numbers, e.g. 256,64; got {args.widths!r}") from None
    _common.pin_threads(args.threads)
    modes = (False, True) if args.compile else (False,)
    results = {task: [run_width(task, w, args.steps, args.hold, args.seed, mode) for mode in modes for w in widths]
               for task in tasks}
    doc = {"settings": {"steps": args.steps, "hold": args.hold, "seed": args.seed, "widths": widths,
                        "critic": "FeasibilitySettings defaults but hidden, untrained", "target_added_frac": 0.25},
           "tasks": results}
    plot(results, png_path)
    _common.write_json(json_path, doc)
    return 0


if __name__ == "__main__":
    _common.run(main)
