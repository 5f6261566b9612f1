"""The shipped fields' certificates beside the accuracy targets of issue 28.

Reads the certificate each `builtin:` field file carries (written by `redsdf eval --certify`,
the last command of its recipe in redsdf/assets/fields/README.md: 10⁶ fresh points per shell,
robots on held-out configurations) and checks it against the targets: per shell MAE and p95
(mm), no point overestimated by more than 1 cm, and a 99.99th-percentile overestimate of at most
5 mm in the shells a margin acts in. Measures nothing itself, so it takes seconds.

    python -m benchmarks.certified

Prints one JSON document; writes benchmarks/results/certified.json and certified.png (the
99.99th-percentile and largest overestimate per shell and field), or ``--output``.
"""

from __future__ import annotations

import numpy as np

from benchmarks import _common
from redsdf._atomic import save_png
from redsdf.errors import RedsdfError
from redsdf.fields.io import BUILTIN_FIELDS, read_field_file

#: per field kind: the largest near MAE, near p95, mid MAE and far MAE (mm) the issue asks for
TARGETS_MM = {"rigid": {"near_mae": 1.0, "near_p95": 3.0, "mid_mae": 2.0, "far_mae": None},
              "robot": {"near_mae": 1.5, "near_p95": 5.0, "mid_mae": 5.0, "far_mae": 10.0}}
#: fields whose accuracy targets are this many times the robot ones (issue 28: TIAGo "within 2×")
RELAXED = {"tiago": 2.0}
#: the 99.99th-percentile overestimate every shipped field is to stay under (mm)
CERTIFIED_TARGET_MM = 5.0
#: no point may read more than this much too far, in any shell (mm)
LARGEST_TARGET_MM = 10.0


def field_row(name: str) -> dict:
    """The certificate of ``builtin:NAME`` and how it meets the targets."""
    meta = read_field_file(f"builtin:{name}")["metadata"]
    cert = meta.get("certified")
    if cert is None:
        raise RedsdfError(f"builtin:{name} has no certificate: remake it with `python -m benchmarks.pretrained "
                          f"--only {name}` (its last command certifies it)")
    shells = cert["shells"]
    kind = "robot" if str(cert["settings"]["against"]).startswith("robot:") else "rigid"
    factor = RELAXED.get(name, 1.0)
    wanted = {key: None if limit is None else limit * factor for key, limit in TARGETS_MM[kind].items()}
    measured = {"near_mae": shells["near"]["mae_mm"], "near_p95": shells["near"]["p95_mm"],
                "mid_mae": shells["mid"]["mae_mm"], "far_mae": shells["far"]["mae_mm"]}
    checks = {key: {"measured_mm": measured[key], "target_mm": limit, "met": measured[key] <= limit}
              for key, limit in wanted.items() if limit is not None}
    largest = max(s["max_overestimate_mm"] for s in shells.values())
    checks["largest_overestimate"] = {"measured_mm": largest, "target_mm": LARGEST_TARGET_MM,
                                      "met": largest <= LARGEST_TARGET_MM}
    checks["certified_overestimate"] = {"measured_mm": cert["overestimate_m"] * 1000.0,
                                        "target_mm": CERTIFIED_TARGET_MM,
                                        "met": cert["overestimate_m"] * 1000.0 <= CERTIFIED_TARGET_MM}
    return {"kind": kind, "target_factor": factor, "train_steps": meta.get("train", {}).get("steps"),
            "certificate": cert, "targets": checks, "all_met": all(c["met"] for c in checks.values())}


def plot(rows: dict, path) -> None:
    plt = _common.pyplot()
    shells = list(next(iter(rows.values()))["certificate"]["shells"])
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(rows)
    for i, (name, row) in enumerate(rows.items()):
        at = np.arange(len(shells)) + (i - (len(rows) - 1) / 2) * width
        stats = row["certificate"]["shells"]
        ax.bar(at, [stats[s]["p9999_overestimate_mm"] for s in shells], width, label=name)
        ax.scatter(at, [stats[s]["max_overestimate_mm"] for s in shells], color="black", marker="_", s=80,
                   zorder=3)
    ax.axhline(CERTIFIED_TARGET_MM, color="red", linestyle="--", linewidth=1, label="target (near, mid)")
    ax.set_xticks(np.arange(len(shells)), shells)
    ax.set_ylabel("overestimate (mm): bar p99.99, dash max")
    ax.set_title("Shipped fields: measured overestimate per shell (10⁶ points each)")
    ax.legend(fontsize=8)
    save_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    args = _common.parser(__doc__, "certified", threads=1).parse_args(argv)
    json_path, png_path = _common.output_paths(args.output)
    rows = {name: field_row(name) for name in BUILTIN_FIELDS}
    plot(rows, png_path)
    _common.write_json(json_path, {"fields": rows, "certified_target_mm": CERTIFIED_TARGET_MM,
                                   "largest_target_mm": LARGEST_TARGET_MM, "targets_mm": TARGETS_MM})
    return 0


if __name__ == "__main__":
    _common.run(main)
