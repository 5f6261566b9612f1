"""Field benchmark: accuracy per shell, training time and query throughput on the builtin objects.

For each of builtin:table and builtin:shelf: generate the default dataset, train our default
ReDSDF with `redsdf train`'s code path for the given budget, and evaluate it in the four shells
of `redsdf eval`. In the same run, a network of the reference's size (512 x 4 with a 32-unit
switching head, the paper's point far field and unbounded gate, plain squared distance error,
no Fourier features; it takes x alone, where the
reference's has a fourth input for the configuration, a negligible cost difference) is trained on the
same data for its own budget and measured the same way. Query throughput (value, and value +
gradient) is timed for both at batch 1, 1024 and 100k.

    python -m benchmarks.fields [--minutes 10] [--reference-minutes 5] [--objects table,shelf]

2 torch threads by default. Prints one JSON document; writes benchmarks/results/fields.json and
fields.png (or ``--output``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.data.dataset import write_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.meshes import BUILTINS, load_mesh
from redsdf.data.sampling import SamplingConfig
from redsdf.evaluation.shells import evaluate_field
from redsdf.fields.io import load_field
from redsdf.training.losses import LossWeights

BATCHES = (1, 1024, 100_000)


def time_queries(field: torch.nn.Module, centre, radius: float) -> dict:
    """Median seconds per call and points/s, for value and value + gradient, at each batch size."""
    out = {}
    for batch in BATCHES:
        x = torch.tensor(centre, dtype=torch.float32) + radius * torch.randn(batch, 3)
        row = {}
        for mode in ("value", "value_and_gradient"):
            def call():
                if mode == "value":
                    with torch.no_grad():
                        field(x)
                else:
                    field.distance_and_gradient(x)
            call()
            times, spent = [], 0.0
            while len(times) < 5 or (spent < 2.0 and len(times) < 200):
                t = time.perf_counter()
                call()
                times.append(time.perf_counter() - t)
                spent += times[-1]
            median = float(np.median(times))
            row[mode] = {"ms": median * 1000, "points_per_s": batch / median}
        out[str(batch)] = row
    return out


def train(data_path: Path, out_path: Path, minutes: float, **model) -> tuple[torch.nn.Module, dict]:
    from redsdf.training.fit import TrainConfig, train_field
    config = TrainConfig(max_minutes=minutes, **model)
    started = time.perf_counter()
    meta = train_field(data_path, out_path, config, progress=False)
    return load_field(out_path), {"train_seconds": time.perf_counter() - started, "steps": meta["train"]["steps"]}


def bench_object(name: str, minutes: float, reference_minutes: float, workdir: Path) -> dict:
    mesh = load_mesh(f"builtin:{name}")
    t = time.perf_counter()
    data = generate_mesh_dataset(mesh, SamplingConfig(), f"builtin:{name}", progress=False)
    generate_seconds = time.perf_counter() - t
    data_path = workdir / f"{name}.h5"
    write_dataset(data_path, data)
    centre, radius = data.attrs["centre"], data.attrs["bounding_radius"]
    ours, ours_train = train(data_path, workdir / f"{name}_ours.pt", minutes)
    result = {"dataset": {"points": len(data), "generate_seconds": generate_seconds},
              "ours": {"model": ours.config, **ours_train, "shells": evaluate_field(ours, mesh),
                       "throughput": time_queries(ours, centre, radius)}}
    reference, ref_train = train(data_path, workdir / f"{name}_ref.pt", reference_minutes, hidden=512, layers=4,
                                 fourier_frequencies=0, far_field="point", alpha_min=0.0, rho_min=0.0, rho_max=None,
                                 loss=LossWeights(overestimate_weight=1.0))
    result["reference_size"] = {"model": reference.config, **ref_train,
                                "shells": evaluate_field(reference, mesh),
                                "throughput": time_queries(reference, centre, radius)}
    ours_vg = result["ours"]["throughput"]["100000"]["value_and_gradient"]["points_per_s"]
    ref_vg = result["reference_size"]["throughput"]["100000"]["value_and_gradient"]["points_per_s"]
    result["value_and_gradient_speedup_at_100k"] = ours_vg / ref_vg
    return result


def plot(results: dict, path: Path, threads: int) -> None:
    plt = _common.pyplot()
    shells = ["near", "mid", "far", "beyond"]
    objects = list(results["objects"])
    fig, axes = plt.subplots(1, len(objects) + 1, figsize=(5 * (len(objects) + 1), 4), constrained_layout=True)
    for ax, name in zip(axes, objects):
        r = results["objects"][name]
        xs = np.arange(len(shells))
        models = (("ours", "ours (default)"), ("reference_size", "reference size, point far field"))
        for k, (model, label) in enumerate(models):
            ax.bar(xs + 0.4 * k - 0.2, [r[model]["shells"][s]["mae_mm"] for s in shells], 0.4, label=label)
        ax.set_yscale("log")
        ax.set_xticks(xs, shells)
        ax.set_ylabel("MAE (mm)")
        ax.set_title(f"builtin:{name}")
        ax.legend(fontsize=8)
    ax = axes[-1]
    for model, label in (("ours", "ours"), ("reference_size", "reference size")):
        r = results["objects"][objects[0]][model]["throughput"]
        ax.plot(BATCHES, [r[str(b)]["value_and_gradient"]["points_per_s"] for b in BATCHES], "o-",
                label=f"{label}, value+grad")
        ax.plot(BATCHES, [r[str(b)]["value"]["points_per_s"] for b in BATCHES], "s--", label=f"{label}, value")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("batch size")
    ax.set_ylabel("points / s")
    ax.set_title(f"query throughput, {threads} CPU threads")
    ax.legend(fontsize=8)
    save_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "fields", threads=2)
    parser.add_argument("--minutes", type=float, default=10.0, help="training budget of our field per object")
    parser.add_argument("--reference-minutes", type=float, default=5.0,
                        help="training budget of the reference-size net")
    parser.add_argument("--objects", default="table,shelf", help=f"comma-separated, of {', '.join(BUILTINS)}")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    objects = _common.names(args.objects, list(BUILTINS), "--objects")
    _common.pin_threads(args.threads)
    results = {"minutes": args.minutes, "reference_minutes": args.reference_minutes, "objects": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name in objects:
            results["objects"][name] = bench_object(name, args.minutes, args.reference_minutes, Path(tmp))
    plot(results, png_path, args.threads)
    _common.write_json(json_path, results)
    return 0


if __name__ == "__main__":
    _common.run(main)
