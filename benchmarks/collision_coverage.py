"""How well the arm's collision geometry covers its links: surface points against covering spheres.

For every moving Panda link, a dense area-weighted sample of its collision mesh (``--samples``
per link, a seed other than the one the geometry was built from) is checked against

* surface points (16 per link of 512, :class:`RobotPoints` with ``spheres=None``, the
  alternative to spheres): the largest distance from a surface sample to the nearest point, which an
  obstacle's edge can reach into without any point seeing it;
* the covering spheres (:meth:`Robot.collision_spheres` for each ``--protrusion``): the largest
  distance by which a surface sample lies outside every sphere, and the spheres' count.

Prints one JSON document and writes ``benchmarks/results/collision_coverage.{json,png}`` (or ``--output``).

    python -m benchmarks.collision_coverage
    python -m benchmarks.collision_coverage --protrusion 0.01,0.02,0.03 --samples 100000
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.errors import RedsdfError
from redsdf.kinematics import RobotPoints, load_robot
from redsdf.kinematics.spheres import uncovered_distance

FIXED_LINKS = ("panda_link0",)


def _link_members(points: RobotPoints) -> dict[str, np.ndarray]:
    """Each group's member rows (duplicates from padding removed), by link name."""
    return {name: np.unique(points.index[g].numpy()) for g, name in enumerate(points.group_links)}


def coverage(protrusions: list[float], samples: int, seed: int) -> dict:
    robot = load_robot("panda_arm")
    meshes = robot.collision_meshes
    dense = {name: trimesh.sample.sample_surface(meshes[name], samples, seed=seed)[0]
             for name in robot.shapes if name not in FIXED_LINKS}
    surface = RobotPoints(robot, spheres=None, exclude=FIXED_LINKS)
    local = robot.surface_points(surface.n_points, surface.seed)[1]
    rows = _link_members(surface)
    report = {"links": list(dense), "surface_points": {}, "spheres": {}}
    for name, members in rows.items():
        gap = torch.cdist(torch.as_tensor(dense[name]), local[members]).min(dim=1).values
        report["surface_points"][name] = {"count": len(members), "max_gap_mm": 1e3 * float(gap.max())}
    for protrusion in protrusions:
        started = time.perf_counter()
        link, centre, radius = (v.numpy() for v in robot.collision_spheres(protrusion))
        build_s = time.perf_counter() - started
        per_link = {}
        for name in dense:
            mine = link == robot.link_names.index(name)
            outside = uncovered_distance(dense[name], centre[mine], radius[mine])
            per_link[name] = {"count": int(mine.sum()), "max_uncovered_mm": 1e3 * float(outside.max())}
        report["spheres"][f"{protrusion:g}"] = {"build_s": build_s, "total": sum(v["count"] for v in per_link.values()),
                                                "links": per_link}
    return report


def plot(report: dict, path: Path) -> None:
    links = report["links"]
    x = np.arange(len(links))
    plt = _common.pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.bar(x - 0.3, [report["surface_points"][n]["max_gap_mm"] for n in links], 0.2,
           label="16 surface points: largest gap")
    for i, (protrusion, entry) in enumerate(report["spheres"].items()):
        ax.bar(x - 0.1 + 0.2 * i, [entry["links"][n]["max_uncovered_mm"] for n in links], 0.2,
               label=f"spheres, protrusion {float(protrusion) * 100:g} cm: largest uncovered")
    ax.set_xticks(x, [n.removeprefix("panda_") for n in links], rotation=30)
    ax.set_ylabel("mm")
    ax.set_title("Panda link surfaces: what the collision geometry misses")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=120)


def _protrusions(text: str) -> list[float]:
    """``--protrusion``'s comma-separated positive lengths (m)."""
    try:
        values = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        values = []
    if not values or min(values) <= 0:
        raise RedsdfError(f"--protrusion takes positive lengths in metres, comma-separated (e.g. 0.02,0.03), "
                          f"not {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "collision_coverage", threads=1)
    parser.add_argument("--protrusion", default="0.015,0.02,0.03", help="comma-separated sphere protrusions (m)")
    parser.add_argument("--samples", type=int, default=50_000, help="dense surface samples per link")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    protrusions = _protrusions(args.protrusion)
    _common.pin_threads(args.threads)
    report = coverage(protrusions, args.samples, args.seed)
    report["settings"] = {"samples": args.samples, "seed": args.seed}
    plot(report, png_path)
    _common.write_json(json_path, report)
    return 0


if __name__ == "__main__":
    _common.run(main)
