"""Kinematics throughput: FK, collision points and their Jacobian on CPU.

Float32 on 2 torch threads by default; times the median and the fastest of several calls after
a warm-up. Prints one JSON document and writes ``benchmarks/results/kinematics.json`` and
``kinematics.png`` (or ``--output``). Needs the ``robots`` extra (Panda and the human from
example-robot-data).

    python -m benchmarks.kinematics            # about 1 minute on 2 idle cores
    python -m benchmarks.kinematics --quick    # without the 100k batch
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import torch

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.kinematics import load_robot

THREADS = 2
BATCHES = (1, 1_000, 100_000)
QUICK_BATCHES = (1, 1_000)  # --quick: leaves out the 100k batch, which takes most of the time
N_POINTS = 64
TARGET_MS = 5.0  # Panda arm, batch 1024: FK + 64 points + Jacobian


def _time_ms(fn, repeats: int) -> tuple[float, float]:
    """(median, min) wall time of ``fn`` in ms over ``repeats`` calls after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times), 1e3 * min(times)


def _row(robot_name: str, op: str, batch: int, times: tuple[float, float]) -> dict:
    median, fastest = times
    return {"robot": robot_name, "op": op, "batch": batch, "n_points": N_POINTS if op != "fk" else 0,
            "median_ms": round(median, 4), "min_ms": round(fastest, 4),
            "configs_per_s": round(batch / median * 1e3, 1), "configs_per_s_best": round(batch / fastest * 1e3, 1)}


def measure(batches: tuple[int, ...] = BATCHES) -> dict:
    """The report (as written to kinematics.json) for configuration batches ``batches``, on torch's
    current thread count, without writing anything."""
    load_before = os.getloadavg()[0]
    rows = []
    with torch.inference_mode():
        for name in ("panda", "human", "panda_arm"):
            robot = load_robot(name)
            generator = torch.Generator().manual_seed(0)
            for batch in batches:
                q = robot.sample_configurations(batch, generator)
                repeats = 5 if batch >= 100_000 else 50
                ops = {
                    "fk": lambda: robot.fk(q),
                    "points": lambda: robot.collision_points(q, N_POINTS),
                    "points+jacobian": lambda: robot.collision_points_and_jacobian(q, N_POINTS),
                }
                for op, fn in ops.items():
                    rows.append(_row(name, op, batch, _time_ms(fn, repeats)))
            if name == "panda_arm":
                q = robot.sample_configurations(1024, generator)
                times = _time_ms(lambda: robot.collision_points_and_jacobian(q, N_POINTS), 200)
                rows.append(_row(name, "points+jacobian", 1024, times))
    target = rows[-1]
    report = {
        "benchmark": "kinematics",
        "dtype": "float32",
        "device": "cpu",
        "batches": list(batches),
        "load_average_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2)},
        "notes": "median and min wall time per call after one warm-up (min is the least disturbed by other "
                 "processes on the machine; see load_average_1min); points = 64 collision points per "
                 "configuration; panda has Q=8 (finger mimic), panda_arm Q=7 (fingers fixed), human Q=36; "
                 "points+jacobian at 100k fits in memory (panda_arm: 100k x 64 x 3 x 7 float32 = 0.54 GB)",
        "target": {"case": "panda_arm FK + 64 points + Jacobian, batch 1024", "target_ms": TARGET_MS,
                   "median_ms": target["median_ms"], "min_ms": target["min_ms"],
                   "met_by_median": target["median_ms"] <= TARGET_MS, "met_by_min": target["min_ms"] <= TARGET_MS},
        "results": rows,
    }
    return report


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "kinematics", THREADS)
    parser.add_argument("--quick", action="store_true", help=f"batches {QUICK_BATCHES} only (a smoke run)")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    report = measure(QUICK_BATCHES if args.quick else BATCHES)
    _plot(report["results"], report["batches"], png_path, args.threads)
    _common.write_json(json_path, report)
    return 0


def _plot(rows: list[dict], batches: list[int], path: Path, threads: int) -> None:
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in ("panda", "human", "panda_arm"):
        for op, style in (("fk", "-o"), ("points", "--s"), ("points+jacobian", ":^")):
            sel = sorted((r["batch"], r["configs_per_s_best"]) for r in rows if r["robot"] == name and r["op"] == op
                         and r["batch"] in batches)
            ax.plot([b for b, _ in sel], [c for _, c in sel], style, label=f"{name} {op}")
    ax.set(xscale="log", yscale="log", xlabel="batch (configurations)", ylabel="configurations / s (fastest call)",
           title=f"redsdf.kinematics on CPU, {threads} threads, float32")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


if __name__ == "__main__":
    _common.run(main)
