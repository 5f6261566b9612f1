"""The extrapolation benchmark: ReDSDF against the DeepSDF and ECoMaNN baselines.

For each object: one dataset (for the builtin meshes table and shelf, generated as by
`redsdf generate`; for the robots panda and human, collision-free configurations labelled
exactly as in the articulated-fields benchmark), every model of :data:`redsdf.training.models.MODELS`
trained on it with the same wall-clock budget through `redsdf train`'s code path, saved and
loaded back, then evaluated on the same fresh test points in the shells of `redsdf eval`
(near, mid, far, beyond; for a robot, posed at held-out random collision-free configurations)
and timed for value + gradient queries at a fixed batch. The result is one JSON document

    {"provenance": {...}, OBJECT: {MODEL: {SHELL: {n, mae_mm, p95_mm, max_mm, over_1cm_frac},
                                           "train_seconds": s, "steps": n, "throughput_pps": points/s}}}

written with a Markdown table and a plot of absolute error against true distance (log-log) to
an output folder as extrapolation.json, extrapolation.md and extrapolation.png.
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch

from redsdf._atomic import atomic_path, check_output_path, save_png
from redsdf.data.articulated import generate_robot_dataset, human_configurations, sample_free_configurations
from redsdf.data.dataset import write_dataset
from redsdf.data.generate import generate_mesh_dataset
from redsdf.data.meshes import load_mesh
from redsdf.data.sampling import SamplingConfig
from redsdf.errors import RedsdfError
from redsdf.evaluation.shells import (
    SHELLS,
    ShellPairs,
    metrics_per_shell,
    predict_articulated,
    predict_shells,
    sample_articulated_shells,
    sample_shell_points,
)
from redsdf.kinematics import load_robot
from redsdf.provenance import started, write_result_json

#: builtin meshes the benchmark runs on
MESHES = ("table", "shelf")
#: robots: object name -> (its load_robot name, its training configurations (robot, n, seed) -> (n, Q))
ARTICULATED: dict[str, tuple[str, Callable[..., torch.Tensor]]] = {
    "panda": ("panda_arm", sample_free_configurations), "human": ("human", human_configurations)}
OBJECTS = (*MESHES, *ARTICULATED)
#: seeds of the robots' training and held-out configurations
TRAIN_SEED, HELD_OUT_SEED = 0, 98765
RESULT_FILES = ("extrapolation.json", "extrapolation.md", "extrapolation.png")
#: the tiny datasets of ``--quick`` (26k points)
QUICK_SAMPLING = SamplingConfig(surface=2000, near=12_000, mid=6000, far=6000)


@dataclass(frozen=True)
class BenchSettings:
    """What the benchmark runs.

    minutes: training budget per model and object. n_per_shell: test points per shell.
    throughput_batch: points per value + gradient query; throughput_seconds: time spent timing
    them per model. quick: tiny datasets (``QUICK_SAMPLING``) instead of the default ones.
    threads: torch CPU threads for everything. panda_configs, human_configs: the robots'
    training configurations (each labelled at ``ROBOT_SAMPLING``'s 520 points); eval_configs:
    the held-out configurations a robot's ``n_per_shell`` test points per shell are spread over.
    """

    objects: tuple[str, ...] = OBJECTS
    minutes: float = 1.5
    quick: bool = False
    threads: int = 2
    n_per_shell: int = 20_000
    throughput_batch: int = 1024
    throughput_seconds: float = 2.0
    panda_configs: int = 2000
    human_configs: int = 400
    eval_configs: int = 200

    @classmethod
    def quick_run(cls, objects: tuple[str, ...] = OBJECTS, minutes: float | None = None,
                  threads: int = 2) -> "BenchSettings":
        """Settings of a smoke run (about 10 s of training per model, 2000 test points per shell,
        40 / 20 panda / human configurations, 10 held-out ones)."""
        return cls(objects=objects, minutes=1 / 6 if minutes is None else minutes, quick=True, threads=threads,
                   n_per_shell=2000, throughput_seconds=0.3, panda_configs=40, human_configs=20, eval_configs=10)

    def train_configs(self, name: str) -> int:
        """How many training configurations robot ``name`` (a key of :data:`ARTICULATED`) gets."""
        return {"panda": self.panda_configs, "human": self.human_configs}[name]


def parse_objects(text: str) -> tuple[str, ...]:
    """``"table,shelf"`` -> ("table", "shelf"); raises :class:`RedsdfError` for an unsupported name."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise RedsdfError(f"objects is empty: give a comma-separated list of {', '.join(OBJECTS)}", params=("objects",))
    for name in names:
        if name not in OBJECTS:
            raise RedsdfError(f"unknown object '{name}': choose from {', '.join(OBJECTS)}")
    return names


def query_throughput(field: torch.nn.Module, centre, radius: float, batch: int, seconds: float,
                     q: torch.Tensor | None = None) -> float:
    """Median points/s of ``field.distance_and_gradient(x, q)`` on ``batch`` points ``x`` about
    ``centre`` (within about ``radius`` m), timed for at least 5 calls and ``seconds`` s (at
    most 200 calls). An articulated field gets one configuration ``q`` (1, Q), broadcast over
    the batch; a rigid one None."""
    x = torch.as_tensor(centre, dtype=torch.float32) + radius * torch.randn(batch, 3)
    field.distance_and_gradient(x, q)
    times: list[float] = []
    while len(times) < 5 or (sum(times) < seconds and len(times) < 200):
        start = time.perf_counter()
        field.distance_and_gradient(x, q)
        times.append(time.perf_counter() - start)
    return batch / float(np.median(times))


def object_title(name: str, settings: BenchSettings) -> str:
    """How the plot names object ``name``: its mesh, or its robot and held-out configurations."""
    if name in ARTICULATED:
        return f'{name}: load_robot("{ARTICULATED[name][0]}"), {settings.eval_configs} held-out configurations'
    return f"builtin:{name}"


@dataclass(frozen=True)
class EvalSet:
    """The fixed test points of one object: ``predictions(field)`` gives ``{shell: (predicted
    (n,), exact (n,))}`` signed distances (m); ``q`` (1, Q) is the configuration throughput is
    timed at (None for a rigid object)."""

    predictions: Callable[[torch.nn.Module], ShellPairs]
    q: torch.Tensor | None = None


def _mesh_eval_set(name: str, settings: BenchSettings, path: Path, log: Callable[[str], None]) -> EvalSet:
    """Generate builtin:NAME's dataset as `redsdf generate` does, write it to ``path``; sample its test points."""
    mesh = load_mesh(f"builtin:{name}")
    sampling = QUICK_SAMPLING if settings.quick else SamplingConfig()
    write_dataset(path, generate_mesh_dataset(mesh, sampling, source=f"builtin:{name}", progress=False))
    log(f"{name}: sampling {settings.n_per_shell} exactly labelled test points per shell")
    shells = sample_shell_points(mesh, settings.n_per_shell)
    return EvalSet(lambda field: predict_shells(field, shells))


def _robot_eval_set(name: str, settings: BenchSettings, path: Path, log: Callable[[str], None]) -> EvalSet:
    """Label robot NAME's training configurations as benchmarks/articulated.py does (source: its
    load_robot name, for the kinematic ReDSDF), write them to ``path``; sample test points on
    held-out random collision-free configurations."""
    robot_name, configurations = ARTICULATED[name]
    robot = load_robot(robot_name)
    configs = configurations(robot, settings.train_configs(name), seed=TRAIN_SEED)
    write_dataset(path, generate_robot_dataset(robot, configs, source=robot_name, progress=False))
    log(f"{name}: sampling {settings.n_per_shell} exactly labelled test points per shell on "
        f"{settings.eval_configs} held-out configurations")
    held_out = sample_free_configurations(robot, settings.eval_configs, seed=HELD_OUT_SEED)
    samples = sample_articulated_shells(robot, held_out, settings.n_per_shell)
    return EvalSet(lambda field: predict_articulated(field, samples), samples[0][0])


def bench_object(name: str, settings: BenchSettings, workdir: Path, log: Callable[[str], None]
                 ) -> tuple[dict, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Train and evaluate every model on object NAME (a builtin mesh or a robot).

    Returns ``({MODEL: result}, {MODEL: (|true distance| (N,) m, |error| (N,) m)})``, the
    second for the error plot. Training code (Lightning) is imported here, not with the module.
    """
    from redsdf.fields.io import load_field
    from redsdf.training.config import TrainConfig
    from redsdf.training.fit import train_field
    from redsdf.training.models import MODELS

    log(f"{name}: generating the dataset")
    data_path = workdir / f"{name}.h5"
    test = (_robot_eval_set if name in ARTICULATED else _mesh_eval_set)(name, settings, data_path, log)
    results, errors = {}, {}
    for model in MODELS:
        log(f"{name}: training {model} for {settings.minutes:.3g} min")
        out = workdir / f"{name}_{model}.pt"
        started = time.perf_counter()
        config = TrainConfig(model=model, max_minutes=settings.minutes, threads=settings.threads)
        meta = train_field(data_path, out, config, progress=False)
        train_seconds = time.perf_counter() - started
        field = load_field(out)
        pairs = test.predictions(field)
        result = metrics_per_shell(pairs)
        result["train_seconds"] = train_seconds
        result["steps"] = int(meta["train"]["steps"])
        result["throughput_pps"] = query_throughput(field, field.centre.tolist(), field.radius,
                                                    settings.throughput_batch, settings.throughput_seconds, test.q)
        results[model] = result
        pred, true = (np.concatenate(parts) for parts in zip(*pairs.values()))
        errors[model] = (np.abs(true), np.abs(pred - true))
        log(f"{name}: {model}: {result['steps']} steps, far MAE {result['far']['mae_mm']:.1f} mm, "
            f"beyond MAE {result['beyond']['mae_mm']:.1f} mm")
    return results, errors


def _robot_note(objects: Iterable[str], settings: BenchSettings) -> str:
    """The robots' configuration counts for the table's heading ("" without robots)."""
    robots = [name for name in objects if name in ARTICULATED]
    if not robots:
        return ""
    counts = ", ".join(f"{name} {settings.train_configs(name)}" for name in robots)
    return (f" Robots: training configurations {counts}; test points on {settings.eval_configs} held-out "
            "configurations; throughput at one configuration.")


def markdown_table(results: dict, settings: BenchSettings) -> str:
    """The results as a Markdown table, headed by the settings that made them."""
    lines = [f"Extrapolation benchmark: {settings.minutes:.3g} min of training per model and object"
             f"{' (--quick: tiny datasets)' if settings.quick else ''}, {settings.threads} CPU threads, "
             f"torch {torch.__version__}, {settings.n_per_shell} test points per shell; "
             f"throughput = value + gradient points/s at batch {settings.throughput_batch}."
             f"{_robot_note(results, settings)}", "",
             "| object | model | steps | train s | near MAE / p95 (mm) | mid MAE (mm) | far MAE (mm) | far over 1 cm "
             "| beyond MAE (mm) | beyond over 1 cm | value + grad points/s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for obj, models in results.items():
        if obj == "provenance":
            continue
        for model, r in models.items():
            lines.append(f"| {obj} | {model} | {r['steps']} | {r['train_seconds']:.0f} | {r['near']['mae_mm']:.2f} / "
                         f"{r['near']['p95_mm']:.2f} | {r['mid']['mae_mm']:.2f} | {r['far']['mae_mm']:.1f} | "
                         f"{100 * r['far']['over_1cm_frac']:.2f} % | {r['beyond']['mae_mm']:.1f} | "
                         f"{100 * r['beyond']['over_1cm_frac']:.2f} % | {r['throughput_pps']:,.0f} |")
    return "\n".join(lines) + "\n"


def plot_errors(errors: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], path: Path) -> None:
    """One panel per object, titled by its key of ``errors`` ({title: {MODEL: (|true d| (N,),
    |error| (N,))}}, m): per model, the median absolute error (mm) in log-spaced bins of the
    true |d| (m), with the 5-95 % band, floored at 1e-3 mm; log-log, shell limits dotted."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.logspace(-4, 1, 26)
    centres = np.sqrt(edges[:-1] * edges[1:])
    fig, axes = plt.subplots(1, len(errors), figsize=(6 * len(errors), 4.5), squeeze=False, constrained_layout=True)
    for ax, (title, models) in zip(axes[0], errors.items()):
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
        ax.set_title(title)
        ax.legend(fontsize=8)
    save_png(fig, path)


def run_extrapolation(settings: BenchSettings, output_dir: str | Path, progress: bool = True) -> dict:
    """Run the benchmark; write extrapolation.json, .md and .png to ``output_dir`` (created when the
    results are written, if missing, so the default ``benchmarks/results`` works outside a clone
    too); returns the JSON document. Progress lines go to stderr unless ``progress`` is False."""
    started()
    output_dir = Path(output_dir)
    if output_dir.exists() and not output_dir.is_dir():
        raise RedsdfError(f"output_dir '{output_dir}' is a file: name a folder", params=("output_dir",))
    for name in RESULT_FILES if output_dir.is_dir() else ():
        check_output_path(output_dir / name)
    if not settings.minutes > 0:
        raise RedsdfError(f"minutes must be positive, got {settings.minutes}", params=("minutes",))
    if settings.threads < 1:
        raise RedsdfError(f"threads must be at least 1, got {settings.threads}", params=("threads",))

    def log(message: str) -> None:
        if progress:
            print(f"[extrapolation] {message}", file=sys.stderr, flush=True)

    torch.set_num_threads(settings.threads)
    log(f"{', '.join(settings.objects)}; {settings.minutes:.3g} min per model; {settings.threads} threads on "
        f"{platform.processor() or platform.machine()}")
    results, errors = {}, {}
    with tempfile.TemporaryDirectory(prefix="redsdf_extrapolation_") as tmp:
        for name in settings.objects:
            results[name], errors[object_title(name, settings)] = bench_object(name, settings, Path(tmp), log)
    output_dir.mkdir(parents=True, exist_ok=True)
    results = write_result_json(output_dir / "extrapolation.json", results)
    with atomic_path(output_dir / "extrapolation.md") as tmp:
        tmp.write_text(markdown_table(results, settings))
    plot_errors(errors, output_dir / "extrapolation.png")
    log(f"wrote {', '.join(str(output_dir / n) for n in RESULT_FILES)}")
    return results
