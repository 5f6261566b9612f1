"""Label backends: mesh-to-sdf against the exact igl labels, shell by shell, and their speed.

For each object (builtin:table, builtin:shelf and the Panda hand's visual mesh from
example-robot-data, 7k triangles and not watertight), fresh test points are drawn in the four
shells of `redsdf eval` (near < 5 cm, mid 5-50 cm, far 0.5-3 m, beyond 3-10 m, by the exact
distance) and labelled by both backends exactly as `redsdf generate --labels` calls them
(distance and normal target). mesh-to-sdf runs in three settings: its default (scan + normal:
100 rendered views, sign by a vote of the 11 nearest cloud points' normals; what
`--labels mesh-to-sdf` uses), scan + depth (seen by a scan means outside) and sample + normal
(10 million points on the triangles, no OpenGL). Per shell: MAE / p95 / max of
|mesh-to-sdf - exact| (mm), the share of flipped signs and the normal's angle to the exact one
(degrees); per backend: points/s over all the shell points, and for the default also the
seconds to label one point (building its cloud, the fixed cost of a call).

    python -m benchmarks.label_backends [--objects table,shelf,hand] [--points 5000]
        [--variants scan-normal,scan-depth,sample-normal]

One thread: torch, and igl through ``IGL_NUM_THREADS=1`` (run with ``OMP_NUM_THREADS=1`` for
NumPy); mesh-to-sdf's KD-tree queries and Mesa's software renderer run single-threaded here, the
recorded CPU seconds say whether a backend used more than one core. Needs ``pip install
'redsdf[mesh-to-sdf]'`` and, for the scans, EGL (``libegl1``). Prints one JSON document; writes
benchmarks/results/label_backends.json and .png (or ``--output``).
"""

from __future__ import annotations

import importlib.metadata
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.data.label_backends import (
    FINITE_DIFFERENCE_STEP,
    import_mesh_to_sdf,
    label_points,
    mesh_to_sdf_signed_distance,
)
from redsdf.data.meshes import load_mesh
from redsdf.evaluation.shells import SHELLS, sample_shell_points
from redsdf.kinematics.urdf_assets import source_dir

OBJECTS = ("table", "shelf", "hand")
#: mesh-to-sdf's settings by name: options of :func:`mesh_to_sdf_signed_distance` (empty: the library's defaults)
VARIANTS = {"scan-normal": {}, "scan-depth": {"sign_method": "depth"},
            "sample-normal": {"surface_point_method": "sample"}}
HAND = "robots/panda_description/meshes/visual/hand.dae"


def object_mesh(name: str) -> tuple[trimesh.Trimesh, str]:
    """The benchmark's mesh ``name`` and where it comes from."""
    if name == "hand":
        path = source_dir("example-robot-data", "panda") / HAND
        return load_mesh(str(path)), f"example-robot-data/{HAND}"
    return load_mesh(f"builtin:{name}"), f"builtin:{name}"


def timed(label: Callable[[], tuple[np.ndarray, np.ndarray]]) -> tuple[tuple[np.ndarray, np.ndarray], float, float]:
    """``label()``'s result, its wall seconds and this process's CPU seconds."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = label()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def compare(distance: np.ndarray, normal: np.ndarray, exact: np.ndarray, exact_normal: np.ndarray) -> dict:
    """Errors of one shell's labels against the exact ones: mm, sign-flip share, normal angle (degrees)."""
    err_mm = np.abs(distance - exact) * 1000.0
    angle = np.degrees(np.arccos(np.clip(np.sum(normal * exact_normal, axis=1), -1.0, 1.0)))
    return {"n": int(len(exact)), "mae_mm": float(err_mm.mean()), "p95_mm": float(np.percentile(err_mm, 95)),
            "max_mm": float(err_mm.max()), "sign_flip_frac": float(np.mean(np.sign(distance) != np.sign(exact))),
            "normal_angle_mean_deg": float(angle.mean()), "normal_angle_p95_deg": float(np.percentile(angle, 95))}


def bench_object(name: str, points_per_shell: int, variants: list[str], seed: int) -> tuple[dict, dict]:
    """``(report, arrays)``: this object's comparison and, for the plot, per variant the exact and
    the mesh-to-sdf distances of all its shell points."""
    mesh, source = object_mesh(name)
    shells = sample_shell_points(mesh, points_per_shell, seed=seed)
    points = np.concatenate([p for p, _ in shells.values()])
    bounds = np.cumsum([0] + [len(p) for p, _ in shells.values()])
    (exact, exact_normal), wall, cpu = timed(lambda: label_points(mesh, points, "igl"))
    report = {"source": source, "faces": len(mesh.faces), "watertight": bool(mesh.is_watertight),
              "points": len(points), "igl": {"seconds": wall, "cpu_seconds": cpu, "points_per_s": len(points) / wall}}
    arrays = {"exact": exact}
    for variant in variants:
        options = VARIANTS[variant]
        (distance, normal), wall, cpu = timed(lambda: mesh_to_sdf_signed_distance(mesh, points, options))
        entry = {"options": options, "seconds": wall, "cpu_seconds": cpu, "points_per_s": len(points) / wall,
                 "zero_gradient": int((np.linalg.norm(normal, axis=1) == 0).sum()), "shells": {}}
        for i, shell in enumerate(shells):
            rows = slice(bounds[i], bounds[i + 1])
            entry["shells"][shell] = compare(distance[rows], normal[rows], exact[rows], exact_normal[rows])
        entry["all"] = compare(distance, normal, exact, exact_normal)
        if variant == "scan-normal":
            _, wall, _ = timed(lambda: mesh_to_sdf_signed_distance(mesh, points[:1], options))
            entry["one_point_seconds"] = wall
        report[variant] = entry
        arrays[variant] = distance
    return report, arrays


def plot(arrays: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    """Per object: the binned median and largest |mesh-to-sdf - exact| against the exact |d|, per variant."""
    plt = _common.pyplot()
    fig, axes = plt.subplots(1, len(arrays), figsize=(4.5 * len(arrays), 3.8), squeeze=False)
    edges = np.logspace(-4, 1, 26)
    for ax, (name, data) in zip(axes[0], arrays.items()):
        exact = np.abs(data["exact"])
        which = np.digitize(exact, edges)
        for colour, variant in zip(("C0", "C1", "C2"), (v for v in data if v != "exact")):
            err = np.abs(data[variant] - data["exact"]) * 1000.0
            bins = [b for b in range(1, len(edges)) if (which == b).any()]
            mid = np.sqrt(edges[np.array(bins) - 1] * edges[bins])
            ax.plot(mid, [np.median(err[which == b]) for b in bins], color=colour, label=f"{variant} median")
            ax.plot(mid, [err[which == b].max() for b in bins], color=colour, ls=":", label=f"{variant} max")
        for lo, _ in SHELLS.values():
            if lo > 0:
                ax.axvline(lo, color="0.8", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("exact |d| (m)")
        ax.set_title(name)
    axes[0][0].set_ylabel("|mesh-to-sdf - exact| (mm)")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle("mesh-to-sdf against the exact labels (shell edges in grey)")
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "label_backends", threads=1)
    parser.add_argument("--objects", default=",".join(OBJECTS), help="comma-separated, from %(default)s")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="mesh-to-sdf settings, from %(default)s")
    parser.add_argument("--points", type=int, default=5000, help="test points per shell (default %(default)s)")
    parser.add_argument("--seed", type=int, default=12345, help="seed of the shell points (default %(default)s)")
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    objects = _common.names(args.objects, OBJECTS, "--objects")
    variants = _common.names(args.variants, tuple(VARIANTS), "--variants")
    _common.pin_threads(args.threads)
    os.environ["IGL_NUM_THREADS"] = str(args.threads)  # read by libigl at its first parallel loop
    import_mesh_to_sdf()
    started = time.perf_counter()
    report = {"settings": {"objects": objects, "variants": variants, "points_per_shell": args.points,
                           "seed": args.seed, "finite_difference_step_m": FINITE_DIFFERENCE_STEP, "shells_m": SHELLS,
                           "versions": {d: importlib.metadata.version(d)
                                        for d in ("mesh-to-sdf", "pyrender", "PyOpenGL", "scikit-learn", "libigl")},
                           "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM")},
              "objects": {}}
    arrays = {}
    for name in objects:
        report["objects"][name], arrays[name] = bench_object(name, args.points, variants, args.seed)
    report["wall_seconds"] = time.perf_counter() - started
    plot(arrays, png_path)
    _common.write_json(json_path, report)
    return 0


if __name__ == "__main__":
    _common.run(main)
