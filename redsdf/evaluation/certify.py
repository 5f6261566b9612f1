"""A measured safety margin for a field: how far it overestimates the true distance.

A field used as a safety constraint ``d(x) ≥ m`` is safe wherever its overestimate
``d - d_true`` stays below the margin ``m``. For a margin ``m ≥ 0`` (every constraint's) a point
inside the object is unsafe however deep it is, so the overestimate is measured against
``max(d_true, 0)``: reading a point 24 mm deep in a table leg as 2 mm deep is no overestimate,
reading it as outside is (by its positive reading). Certification measures that overestimate on
:data:`CERTIFY_POINTS` fresh points per shell (:mod:`redsdf.evaluation.shells`; for a robot,
spread over held-out configurations), labelled exactly, and records per shell the largest
overestimate and its :data:`PERCENTILE`-th percentile.

The margin a constraint adds, :attr:`~redsdf.fields.DistanceField.certified_overestimate`,
is the larger percentile of the near and mid shells: a margin of a few centimetres acts only
where the field reads a few centimetres, which is where the true distance is within the
margin plus the overestimate, inside those two shells. The far shells' numbers are recorded
too. The percentile is an empirical bound, not a proof: one point in 10⁴ of its shell may
exceed it (the largest overestimate seen says by how much).
"""

from __future__ import annotations

import datetime

import numpy as np
import torch
import trimesh
from tqdm.auto import tqdm

from redsdf.evaluation.shells import (
    SHELLS,
    ShellPairs,
    metrics_per_shell,
    predict_articulated,
    predict_shells,
    sample_articulated_shells,
    sample_shell_points,
)

#: fresh test points per shell a certificate is measured on by default
CERTIFY_POINTS = 1_000_000
#: the percentile of the overestimate a certificate's margin is
PERCENTILE = 99.99
#: the shells whose overestimate a constraint's margin absorbs (module docstring)
MARGIN_SHELLS = ("near", "mid")
#: test points labelled per call, so that progress shows and memory stays bounded
CHUNK = 100_000
#: held-out configurations labelled per call (the links' distance trees are built once a call)
CONFIGS_PER_CALL = 25


def overestimate_stats(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """The largest and the :data:`PERCENTILE`-th percentile overestimate ``pred - max(true, 0)``
    (mm; 0 where the field never overestimates; the module docstring says why inside depths do
    not count), with the shell metrics of :func:`~redsdf.evaluation.shells.shell_metrics` (of
    the plain errors, inside points included)."""
    over = np.clip(pred - np.maximum(true, 0.0), 0.0, None) * 1000.0
    return {**metrics_per_shell({"_": (pred, true)})["_"], "max_overestimate_mm": float(over.max()),
            "p9999_overestimate_mm": float(np.percentile(over, PERCENTILE))}


def certificate(pairs: ShellPairs, settings: dict) -> dict:
    """The certificate a field file stores, from ``{shell: (predicted (n,), exact (n,))}`` (m).

    Returns ``{"overestimate_m", "percentile", "margin_shells", "shells": {shell: stats},
    "settings", "date"}``: ``overestimate_m`` is the margin a constraint adds (module
    docstring), ``settings`` how the points were drawn (plain data)."""
    shells = {name: overestimate_stats(*pairs[name]) for name in SHELLS if name in pairs}
    margin = max(shells[name]["p9999_overestimate_mm"] for name in MARGIN_SHELLS) / 1000.0
    return {"overestimate_m": margin, "percentile": PERCENTILE, "margin_shells": list(MARGIN_SHELLS),
            "shells": shells, "settings": settings,
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def _pooled(parts: list[ShellPairs]) -> ShellPairs:
    """One ``{shell: (predicted, exact)}`` from several, concatenated in order."""
    return {name: (np.concatenate([p[name][0] for p in parts]), np.concatenate([p[name][1] for p in parts]))
            for name in SHELLS}


def certify_mesh_field(field: torch.nn.Module, mesh: trimesh.Trimesh, n_per_shell: int = CERTIFY_POINTS,
                       seed: int = 2024, progress: bool = True) -> dict:
    """The :func:`certificate` of a rigid ``field`` against ``mesh``'s exact signed distance, on
    ``n_per_shell`` fresh points per shell drawn in chunks of :data:`CHUNK` (each its own seed)."""
    chunks = [min(CHUNK, n_per_shell - start) for start in range(0, n_per_shell, CHUNK)]
    parts = [predict_shells(field, sample_shell_points(mesh, n, seed + i))
             for i, n in enumerate(tqdm(chunks, desc="certifying", unit="chunk", disable=not progress))]
    return certificate(_pooled(parts), {"points_per_shell": n_per_shell, "seed": seed, "against": "mesh"})


def certify_robot_field(field: torch.nn.Module, robot, configs: dict[str, torch.Tensor],
                        n_per_shell: int = CERTIFY_POINTS, seed: int = 2024, progress: bool = True,
                        source: str | None = None) -> dict:
    """The :func:`certificate` of an articulated ``field`` over held-out configurations of ``robot``.

    Args:
        configs: ``{name: (C, Q) configurations}`` (rad), e.g. ``{"random": ..., "motion:reach": ...}``;
            each set gets ``n_per_shell`` points per shell spread evenly over its configurations
            (:func:`~redsdf.evaluation.shells.sample_articulated_shells`), and the certificate
            pools all sets.
        n_per_shell, seed, progress: as in :func:`certify_mesh_field`.
        source: how the robot was loaded (a model name or URDF path), recorded in the settings;
            default its URDF's robot name.
    """
    parts = []
    total = sum(len(c) for c in configs.values())
    with tqdm(total=total, desc="certifying", unit="config", disable=not progress) as bar:
        for offset, q_set in enumerate(configs.values()):
            per_config = max(1, n_per_shell // len(q_set))
            for start in range(0, len(q_set), CONFIGS_PER_CALL):
                chunk = q_set[start:start + CONFIGS_PER_CALL]
                samples = sample_articulated_shells(robot, chunk, per_config * len(chunk),
                                                    seed + 100_003 * offset + start)
                parts.append(predict_articulated(field, samples))
                bar.update(len(chunk))
    settings = {"points_per_shell": n_per_shell, "seed": seed, "against": f"robot:{source or robot.name}",
                "configurations": {name: len(c) for name, c in configs.items()}}
    return certificate(_pooled(parts), settings)


def describe(cert: dict) -> list[str]:
    """Lines that show a certificate to a person (``redsdf show``, ``redsdf eval --certify``)."""
    s = cert["settings"]
    lines = [f"certified overestimate {cert['overestimate_m'] * 1000:.2f} mm (the {cert['percentile']}th percentile "
             f"of {' and '.join(cert['margin_shells'])}), {s['points_per_shell']} points per shell against "
             f"{s['against']}{_configs(s)}, {cert['date']}",
             f"{'shell':<8}{'n':>9}{'MAE mm':>9}{'p95 mm':>9}{'p99.99 over':>13}{'max over':>10}"]
    lines += [f"{name:<8}{m['n']:>9}{m['mae_mm']:>9.2f}{m['p95_mm']:>9.2f}{m['p9999_overestimate_mm']:>13.2f}"
              f"{m['max_overestimate_mm']:>10.2f}" for name, m in cert["shells"].items()]
    return lines


def _configs(settings: dict) -> str:
    configs: dict | None = settings.get("configurations")
    return "" if not configs else " over " + ", ".join(f"{n} {name}" for name, n in configs.items()) + " configurations"
