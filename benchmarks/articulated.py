"""Articulated fields: exact-label generation speed, accuracy on held-out configurations, kinematics.

For each robot (default: Panda arm with 10,000 configurations, the human with 2,000 walking /
reaching frames and random poses): sample collision-free configurations, label the default
points per configuration exactly (union of link SDFs), train a q-conditioned ReDSDF for the
given budget with `redsdf train`'s code path, and evaluate it on held-out random collision-free
configurations in the four shells of `redsdf eval`. The kinematics throughput (FK, collision
points and their Jacobian at batch 1, 1k and 100k) comes from :mod:`benchmarks.kinematics`, run
in the same process; it goes into articulated.json only (kinematics.json keeps its standalone run).

    python -m benchmarks.articulated [--minutes 10] [--panda-configs 10000] [--human-configs 2000] [--eval-configs 200]

2 torch threads by default. Prints one JSON document; writes benchmarks/results/articulated.json
and articulated.png (or ``--output``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks import _common, kinematics
from redsdf._atomic import save_png
from redsdf.data.articulated import generate_robot_dataset, human_configurations, sample_free_configurations
from redsdf.data.dataset import write_dataset
from redsdf.evaluation.shells import evaluate_articulated
from redsdf.fields.io import load_field
from redsdf.kinematics import load_robot


def bench_robot(name: str, n_configs: int, minutes: float, eval_configs: int, workdir: Path) -> dict:
    from redsdf.training.config import TrainConfig
    from redsdf.training.fit import train_field

    robot = load_robot(name)
    t = time.perf_counter()
    configs = (human_configurations(robot, n_configs, seed=0) if name == "human"
               else sample_free_configurations(robot, n_configs, seed=0))
    sample_seconds = time.perf_counter() - t
    t = time.perf_counter()
    data = generate_robot_dataset(robot, configs, source=name, progress=False)
    label_seconds = time.perf_counter() - t
    path = workdir / f"{name}.h5"
    write_dataset(path, data)
    t = time.perf_counter()
    meta = train_field(path, workdir / f"{name}.pt", TrainConfig(max_minutes=minutes), progress=False)
    train_seconds = time.perf_counter() - t
    field = load_field(workdir / f"{name}.pt")
    held_out = sample_free_configurations(robot, eval_configs, seed=98765)
    return {
        "configs": n_configs, "points": len(data), "joints": robot.num_joints,
        "generation": {"sampling_seconds": sample_seconds, "labelling_seconds": label_seconds,
                       "configs_per_s": n_configs / (sample_seconds + label_seconds),
                       "labelled_points_per_s": len(data) / label_seconds},
        "train_seconds": train_seconds, "steps": meta["train"]["steps"],
        "held_out": evaluate_articulated(field, robot, held_out, n_per_shell=20_000),
    }


def plot(results: dict, path: Path, threads: int) -> None:
    import numpy as np

    plt = _common.pyplot()
    shells = ["near", "mid", "far", "beyond"]
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    xs = np.arange(len(shells))
    names = list(results["robots"])
    for k, name in enumerate(names):
        r = results["robots"][name]["held_out"]
        ax.bar(xs + (k - (len(names) - 1) / 2) * 0.35, [r[s]["mae_mm"] for s in shells], 0.35, label=name)
    ax.set_yscale("log")
    ax.set_xticks(xs, shells)
    ax.set_ylabel("MAE on held-out configurations (mm)")
    ax.set_title(f"q-conditioned ReDSDF, {results['minutes']} min training, {threads} threads")
    ax.legend()
    save_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "articulated", threads=2)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--panda-configs", type=int, default=10_000)
    parser.add_argument("--human-configs", type=int, default=2_000)
    parser.add_argument("--eval-configs", type=int, default=200)
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    results = {"minutes": args.minutes, "robots": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, n in (("panda_arm", args.panda_configs), ("human", args.human_configs)):
            results["robots"][name] = bench_robot(name, n, args.minutes, args.eval_configs, Path(tmp))
    results["kinematics"] = kinematics.measure()  # its own files stay those of its standalone run
    plot(results, png_path, args.threads)
    _common.write_json(json_path, results)
    return 0


if __name__ == "__main__":
    _common.run(main)
