"""The extrapolation benchmark: ReDSDF against the DeepSDF and ECoMaNN baselines.

For each object: one dataset (generated as by `redsdf generate`), every model of
:data:`redsdf.training.models.MODELS` trained on it with the same wall-clock budget through
`redsdf train`'s code path, saved and loaded back, then evaluated on the same fresh test
points in the shells of `redsdf eval` (near, mid, far, beyond) and timed for value + gradient
queries at a fixed batch. The result is one JSON document

    {OBJECT: {MODEL: {SHELL: {n, mae_mm, p95_mm, max_mm, over_1cm_frac},
                      "train_seconds": s, "steps": n, "throughput_pps": points/s}}}

written with a Markdown table and a plot of absolute error against true distance (log-log) to
an output folder as extrapolation.json, extrapolation.md and extrapolation.png.
"""

from __future__ import annotations

import json
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from redsdf._atomic import atomic_path, check_output_path
from redsdf.data.dataset import write_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.meshes import load_mesh
from redsdf.data.sampling import SamplingConfig
from redsdf.errors import RedsdfError
from redsdf.evaluation.shells import SHELLS, predict, sample_shell_points, shell_metrics

#: builtin objects the benchmark runs on
OBJECTS = ("table", "shelf")
#: objects of the issue that need articulated support here first
ARTICULATED = ("panda", "human")
RESULT_FILES = ("extrapolation.json", "extrapolation.md", "extrapolation.png")
#: the tiny datasets of ``--quick`` (26k points)
QUICK_SAMPLING = SamplingConfig(surface=2000, near=12_000, mid=6000, far=6000)


@dataclass(frozen=True)
class BenchSettings:
    """What the benchmark runs.

    minutes: training budget per model and object. n_per_shell: test points per shell.
    throughput_batch: points per value + gradient query; throughput_seconds: time spent timing
    them per model. quick: tiny datasets (``QUICK_SAMPLING``) instead of the default ones.
    threads: torch CPU threads for everything.
    """

    objects: tuple[str, ...] = OBJECTS
    minutes: float = 4.0
    quick: bool = False
    threads: int = 2
    n_per_shell: int = 20_000
    throughput_batch: int = 1024
    throughput_seconds: float = 2.0

    @classmethod
    def quick_run(cls, objects: tuple[str, ...] = OBJECTS, minutes: float | None = None, threads: int = 2) -> "BenchSettings":
        """Settings of a smoke run (about 20 s of training per model, 2000 test points per shell)."""
        return cls(objects=objects, minutes=1 / 3 if minutes is None else minutes, quick=True, threads=threads,
                   n_per_shell=2000, throughput_seconds=0.3)


def parse_objects(text: str) -> tuple[str, ...]:
    """``"table,shelf"`` -> ("table", "shelf"); raises :class:`RedsdfError` for an unsupported name."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise RedsdfError(f"--objects is empty: give a comma-separated list of {', '.join(OBJECTS)}")
    for name in names:
        if name in ARTICULATED:
            raise RedsdfError(f"object '{name}' is not supported by the extrapolation benchmark yet (articulated "
                              f"objects): choose from {', '.join(OBJECTS)}")
        if name not in OBJECTS:
            raise RedsdfError(f"unknown object '{name}': choose from {', '.join(OBJECTS)}")
    return names


def query_throughput(field: torch.nn.Module, centre, radius: float, batch: int, seconds: float) -> float:
    """Median points/s of ``field.distance_and_gradient`` on ``batch`` points about ``centre``
    (within about ``radius`` m), timed for at least 5 calls and ``seconds`` s (at most 200 calls)."""
    x = torch.as_tensor(centre, dtype=torch.float32) + radius * torch.randn(batch, 3)
    field.distance_and_gradient(x)
    times: list[float] = []
    while len(times) < 5 or (sum(times) < seconds and len(times) < 200):
        start = time.perf_counter()
        field.distance_and_gradient(x)
        times.append(time.perf_counter() - start)
    return batch / float(np.median(times))


def _make_dataset(name: str, settings: BenchSettings, path: Path):
    """Generate builtin:NAME's dataset as `redsdf generate` does, write it to ``path``; returns the mesh."""
    mesh = load_mesh(f"builtin:{name}")
    sampling = QUICK_SAMPLING if settings.quick else SamplingConfig()
    write_dataset(path, generate_mesh_dataset(mesh, sampling, source=f"builtin:{name}", progress=False))
    return mesh


def bench_object(name: str, settings: BenchSettings, workdir: Path, log: Callable[[str], None]
                 ) -> tuple[dict, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Train and evaluate every model on builtin:NAME.

    Returns ``({MODEL: result}, {MODEL: (|true distance| (N,) m, |error| (N,) m)})``, the
    second for the error plot. Training code (Lightning) is imported here, not with the module.
    """
    from redsdf.fields.io import load_field
    from redsdf.training.config import TrainConfig
    from redsdf.training.fit import train_field
    from redsdf.training.models import MODELS

    log(f"{name}: generating the dataset")
    data_path = workdir / f"{name}.h5"
    mesh = _make_dataset(name, settings, data_path)
    log(f"{name}: sampling {settings.n_per_shell} exactly labelled test points per shell")
    shells = sample_shell_points(mesh, settings.n_per_shell)
    true = np.concatenate([dist for _, dist in shells.values()])
    results, errors = {}, {}
    for model in MODELS:
        log(f"{name}: training {model} for {settings.minutes:.3g} min")
        out = workdir / f"{name}_{model}.pt"
        started = time.perf_counter()
        meta = train_field(data_path, out, TrainConfig(model=model, max_minutes=settings.minutes, threads=settings.threads),
                           progress=False)
        train_seconds = time.perf_counter() - started
        field = load_field(out)
        preds = {shell: predict(field, points) for shell, (points, _) in shells.items()}
        result = {shell: shell_metrics(preds[shell], shells[shell][1]) for shell in SHELLS}
        result["train_seconds"] = train_seconds
        result["steps"] = int(meta["train"]["steps"])
        result["throughput_pps"] = query_throughput(field, field.centre.tolist(), field.radius,
                                                    settings.throughput_batch, settings.throughput_seconds)
        results[model] = result
        errors[model] = (np.abs(true), np.abs(np.concatenate(list(preds.values())) - true))
        log(f"{name}: {model}: {result['steps']} steps, far MAE {result['far']['mae_mm']:.1f} mm, "
            f"beyond MAE {result['beyond']['mae_mm']:.1f} mm")
    return results, errors


def markdown_table(results: dict, settings: BenchSettings) -> str:
    """The results as a Markdown table, headed by the settings that made them."""
    lines = [f"Extrapolation benchmark: {settings.minutes:.3g} min of training per model and object"
             f"{' (--quick: tiny datasets)' if settings.quick else ''}, {settings.threads} CPU threads, "
             f"torch {torch.__version__}, {settings.n_per_shell} test points per shell; "
             f"throughput = value + gradient points/s at batch {settings.throughput_batch}.", "",
             "| object | model | steps | train s | near MAE / p95 (mm) | mid MAE (mm) | far MAE (mm) | far over 1 cm "
             "| beyond MAE (mm) | beyond over 1 cm | value + grad points/s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for obj, models in results.items():
        for model, r in models.items():
            lines.append(f"| {obj} | {model} | {r['steps']} | {r['train_seconds']:.0f} | {r['near']['mae_mm']:.2f} / "
                         f"{r['near']['p95_mm']:.2f} | {r['mid']['mae_mm']:.2f} | {r['far']['mae_mm']:.1f} | "
                         f"{100 * r['far']['over_1cm_frac']:.2f} % | {r['beyond']['mae_mm']:.1f} | "
                         f"{100 * r['beyond']['over_1cm_frac']:.2f} % | {r['throughput_pps']:,.0f} |")
    return "\n".join(lines) + "\n"


def plot_errors(errors: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], path: Path) -> None:
    """One panel per object: per model, the median absolute error (mm) in log-spaced bins of
    the true |d| (m), with the 5-95 % band, floored at 1e-3 mm; log-log, shell limits dotted."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.logspace(-4, 1, 26)
    centres = np.sqrt(edges[:-1] * edges[1:])
    fig, axes = plt.subplots(1, len(errors), figsize=(6 * len(errors), 4.5), squeeze=False, constrained_layout=True)
    for ax, (obj, models) in zip(axes[0], errors.items()):
        for model, (dist, err) in models.items():
            which = np.digitize(dist, edges) - 1
            rows = [(c, np.percentile(err[which == i] * 1000, [5, 50, 95])) for i, c in enumerate(centres)
                    if (which == i).sum() >= 5]
            if not rows:
                continue
            xs, (lo, mid, hi) = np.array([c for c, _ in rows]), np.array([p for _, p in rows]).T
            (line,) = ax.plot(xs, np.maximum(mid, 1e-3), "o-", ms=3, label=model)
            ax.fill_between(xs, np.maximum(lo, 1e-3), np.maximum(hi, 1e-3), color=line.get_color(), alpha=0.15)
        for lo, _ in list(SHELLS.values())[1:]:
            ax.axvline(lo, color="grey", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("true distance |d| (m)")
        ax.set_ylabel("absolute error (mm): median, 5-95 %, floor 1e-3")
        ax.set_title(f"builtin:{obj}")
        ax.legend(fontsize=8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def run_extrapolation(settings: BenchSettings, output_dir: str | Path, progress: bool = True) -> dict:
    """Run the benchmark; write extrapolation.json, .md and .png to ``output_dir`` (which must
    exist); returns the JSON document. Progress lines go to stderr unless ``progress`` is False."""
    output_dir = Path(output_dir)
    for name in RESULT_FILES:
        check_output_path(output_dir / name)
    if not settings.minutes > 0:
        raise RedsdfError(f"--minutes must be positive, got {settings.minutes}")
    if settings.threads < 1:
        raise RedsdfError(f"--threads must be at least 1, got {settings.threads}")

    def log(message: str) -> None:
        if progress:
            print(f"[extrapolation] {message}", file=sys.stderr, flush=True)

    torch.set_num_threads(settings.threads)
    log(f"{', '.join(settings.objects)}; {settings.minutes:.3g} min per model; {settings.threads} threads on "
        f"{platform.processor() or platform.machine()}")
    results, errors = {}, {}
    with tempfile.TemporaryDirectory(prefix="redsdf_extrapolation_") as tmp:
        for name in settings.objects:
            results[name], errors[name] = bench_object(name, settings, Path(tmp), log)
    with atomic_path(output_dir / "extrapolation.json") as tmp:
        tmp.write_text(json.dumps(results, indent=2))
    with atomic_path(output_dir / "extrapolation.md") as tmp:
        tmp.write_text(markdown_table(results, settings))
    plot_errors(errors, output_dir / "extrapolation.png")
    log(f"wrote {', '.join(str(output_dir / n) for n in RESULT_FILES)}")
    return results
