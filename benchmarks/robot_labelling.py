"""Robot labelling speed: collision-free configurations and exact labels per second, and the share of
random configurations free of self-collision.

For each robot (default: TIAGo with the Hey5 hand, and the Panda arm for comparison): the share of
uniformly random configurations free of self-collision (for TIAGo also with the URDF as is:
fingers sampled independently, wheels free, no allowed pairs); then ``redsdf generate``'s code path
on ``--configs`` configurations with ``--workers`` processes (collision-free sampling, then the
default points per configuration labelled exactly), timed; then the per-configuration reference
recipe (:func:`redsdf.data.articulated.reference_labels`) on the first ``--reference-configs``
of them, timed and compared label by label, and the batched path on the same configurations in one
process, timed (the speedup of the batching alone). The load average before and after is recorded:
the 2-core development machine is shared, so timings are upper bounds.

    python -m benchmarks.robot_labelling [--robots tiago,panda_arm] [--configs 1000] [--workers 2]

Labelling is NumPy / libigl work in one process per worker (torch only for FK); 1 torch thread by
default. The reference ReDSDF's figure (its README: 10,000 TIAGo configurations in about 2.5 h on an
AMD Ryzen 9 3900X, 12 cores; its examples/tiago_manifold/generate_dataset.py runs one process) is
recorded beside ours. Prints one JSON document; writes benchmarks/results/robot_labelling.json (or
``--output``).
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch

from benchmarks import _common
from redsdf.data.articulated import generate_robot_dataset, reference_labels, sample_free_configurations
from redsdf.kinematics import load_robot

ROBOTS = ("tiago", "panda_arm", "panda", "iiwa", "human")

REFERENCE = {
    "configs": 10_000, "seconds": 2.5 * 3600, "processes": 1, "cores": 12,
    "cpu": "AMD Ryzen 9 3900X", "joints": "torso lift + 7 arm joints; head, wheels and gripper fixed",
    "labels": "offsets along estimated normals of a rendered point cloud (14 depth views), not exact",
    "source": "ReDSDF README and examples/tiago_manifold/generate_dataset.py (github.com/souljaboy764/redsdf, "
              "a copy of the authors' code)",
}


def free_share(robot, samples: int, seed: int = 0) -> float:
    """Share of ``samples`` configurations from ``robot.sample_configurations`` free of self-collision."""
    q = robot.sample_configurations(samples, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    checker = robot.collision_checker
    return float(np.mean([not checker.colliding_pairs(p) for p in robot.fk(q).numpy()]))


def bench_robot(name: str, configs: int, workers: int, share_samples: int, reference_configs: int) -> dict:
    robot = load_robot(name)
    result = {"joints": robot.num_joints, "coupled_joints": len(robot.coupled_joints),
              "free_share": free_share(robot, share_samples)}
    if name == "tiago":
        as_is = load_robot(name, fixed_joints={}, coupled_joints={}, allowed_pairs=())
        result["free_share_urdf_as_is"] = free_share(as_is, share_samples)
    load_before = os.getloadavg()
    t = time.perf_counter()
    q = sample_free_configurations(robot, configs, seed=0, workers=workers)
    sampling = time.perf_counter() - t
    t = time.perf_counter()
    data = generate_robot_dataset(robot, q, source=name, progress=False, workers=workers)
    labelling = time.perf_counter() - t
    load_after = os.getloadavg()
    t = time.perf_counter()
    ref = reference_labels(robot, q[:reference_configs])
    reference = time.perf_counter() - t
    t = time.perf_counter()
    generate_robot_dataset(robot, q[:reference_configs], source=name, progress=False)
    one_process = time.perf_counter() - t
    rows = len(ref["points"])
    diff = {k: float(np.abs(ref[k] - getattr(data, k)[:rows]).max()) for k in ("points", "distance", "normal")}
    total = sampling + labelling
    result.update({
        "configs": configs, "points": len(data), "workers": workers,
        "sampling_seconds": sampling, "labelling_seconds": labelling,
        "configs_per_s": configs / total, "labelling_configs_per_s": configs / labelling,
        "labelled_points_per_s": len(data) / labelling,
        "seconds_for_10000_configs": 10_000 * total / configs,
        "reference_recipe": {"configs": reference_configs, "configs_per_s": reference_configs / reference,
                             "one_process_configs_per_s": reference_configs / one_process,
                             "one_process_speedup": reference / one_process,
                             "max_abs_difference": diff,
                             "regions_equal": bool(np.array_equal(ref["region"], data.region[:rows]))},
        "load_average_1min": {"before": load_before[0], "after": load_after[0]},
    })
    return result


def main(argv: list[str] | None = None) -> int:
    parser = _common.parser(__doc__, "robot_labelling", threads=1)
    parser.add_argument("--robots", default="tiago,panda_arm", help="comma-separated, of: " + ", ".join(ROBOTS))
    parser.add_argument("--configs", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2, the machine's cores)")
    parser.add_argument("--share-samples", type=int, default=2000,
                        help="random configurations for the collision-free share (default 2000)")
    parser.add_argument("--reference-configs", type=int, default=100)
    args = parser.parse_args(argv)
    json_path, _ = _common.output_paths(args.output)
    _common.pin_threads(args.threads)
    robots = _common.names(args.robots, ROBOTS, "--robots")
    results = {"robots": {name: bench_robot(name, args.configs, args.workers, args.share_samples,
                                            args.reference_configs) for name in robots}}
    reference_rate = REFERENCE["configs"] / REFERENCE["seconds"]
    results["reference_redsdf_tiago"] = {**REFERENCE, "configs_per_s": reference_rate}
    if "tiago" in results["robots"]:
        ours = results["robots"]["tiago"]
        results["tiago_vs_reference"] = {
            "configs_per_s_ratio": ours["configs_per_s"] / reference_rate,
            "per_process_ratio": (ours["configs_per_s"] / args.workers) / reference_rate,
        }
    _common.write_json(json_path, results)
    return 0


if __name__ == "__main__":
    _common.run(main)
