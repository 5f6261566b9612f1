"""Accuracy of a field against exact distances, in four shells around the object.

Shells by the exact unsigned distance |d|: near (< 5 cm), mid (5-50 cm), far (0.5-3 m) and
beyond (3-10 m, pure extrapolation: training data stop at a few metres). Test points are
drawn fresh (a seed unlike the generator's) and labelled exactly.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import trimesh

from redsdf.data.labels import exact_signed_distance
from redsdf.data.sampling import bounding_sphere
from redsdf.errors import RedsdfError

SHELLS = {"near": (0.0, 0.05), "mid": (0.05, 0.5), "far": (0.5, 3.0), "beyond": (3.0, 10.0)}
UNSAFE_OVERESTIMATE_M = 0.01
#: per shell, ``(test points (n, 3) or predicted distances (n,), exact signed distances (n,))``, in metres
ShellPairs = dict[str, tuple[np.ndarray, np.ndarray]]


def sample_shell_points(mesh: trimesh.Trimesh, n_per_shell: int = 20_000, seed: int = 12345,
                        label: Callable[[np.ndarray], np.ndarray] | None = None
                        ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Fresh test points per shell: ``{shell: (points (n, 3), exact distance (n,))}`` in metres.

    Points are drawn about ``mesh``; ``label(points) -> distance`` gives the exact signed
    distance (default: to ``mesh``; an articulated object passes the union of its links).
    """
    label = label or (lambda p: exact_signed_distance(mesh, p)[0])
    rng = np.random.default_rng(seed)
    centre, radius = bounding_sphere(mesh)
    out = {}
    for name, (lo, hi) in SHELLS.items():
        kept_points, kept_dist, have = [], [], 0
        for _ in range(50):
            m = 4 * n_per_shell
            if name in ("near", "mid"):
                base, face = trimesh.sample.sample_surface(mesh, m, seed=int(rng.integers(2**31)))
                scale = 0.02 if name == "near" else rng.uniform(lo, hi, (m, 1))
                offset = (rng.normal(0.0, 1.0, (m, 1)) * scale if name == "near"
                          else scale * rng.choice([-1.0, 1.0], (m, 1)))
                points = base + mesh.face_normals[face] * offset
            else:
                direction = rng.normal(size=(m, 3))
                direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                points = centre + direction * rng.uniform(lo, hi + radius, (m, 1))
            dist = label(points)
            keep = (np.abs(dist) >= lo) & (np.abs(dist) < hi)
            kept_points.append(points[keep])
            kept_dist.append(dist[keep])
            have += int(keep.sum())
            if have >= n_per_shell:
                break
        out[name] = (np.concatenate(kept_points)[:n_per_shell], np.concatenate(kept_dist)[:n_per_shell])
    return out


def shell_metrics(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """n, MAE, p95 and max absolute error (mm), and the share of points over-estimated by > 1 cm."""
    err = pred - true
    abs_mm = np.abs(err) * 1000.0
    return {"n": int(len(true)), "mae_mm": float(abs_mm.mean()), "p95_mm": float(np.percentile(abs_mm, 95)),
            "max_mm": float(abs_mm.max()), "over_1cm_frac": float((err > UNSAFE_OVERESTIMATE_M).mean())}


@torch.no_grad()
def predict(field: torch.nn.Module, points: np.ndarray, q: torch.Tensor | None = None,
            batch: int = 65536) -> np.ndarray:
    """Evaluate ``field`` at ``points`` (N, 3) in batches; returns distances (N,) as float64."""
    param = next(iter(field.buffers()), None)
    device = param.device if param is not None else torch.device("cpu")
    chunks = [field(torch.as_tensor(points[i:i + batch], dtype=torch.float32, device=device), q).cpu().numpy()
              for i in range(0, len(points), batch)]
    return np.concatenate(chunks).astype(np.float64)


def predict_shells(field: torch.nn.Module, shells: ShellPairs, q: torch.Tensor | None = None) -> ShellPairs:
    """``{shell: (predicted (n,), exact (n,))}`` signed distances (m) of ``field`` at the points of
    ``shells`` (as from :func:`sample_shell_points`), at configuration ``q`` (1, Q) if articulated."""
    return {name: (predict(field, points, q), dist) for name, (points, dist) in shells.items()}


def metrics_per_shell(pairs: ShellPairs) -> dict[str, dict[str, float]]:
    """:func:`shell_metrics` of each shell's ``(predicted, exact)`` pair; a field that predicts NaN or inf
    anywhere is refused (its error statistics would read as safe)."""
    for name, (pred, _) in pairs.items():
        bad = int((~np.isfinite(pred)).sum())
        if bad:
            raise RedsdfError(f"the field gives NaN or inf at {bad} of {len(pred)} {name} points: it is broken "
                              "(diverged training or a damaged file): retrain it")
    return {name: shell_metrics(pred, true) for name, (pred, true) in pairs.items()}


def evaluate_field(field: torch.nn.Module, mesh: trimesh.Trimesh, n_per_shell: int = 20_000,
                   seed: int = 12345) -> dict[str, dict[str, float]]:
    """Per-shell metrics of ``field`` against ``mesh``'s exact signed distance."""
    return metrics_per_shell(predict_shells(field, sample_shell_points(mesh, n_per_shell, seed)))


def sample_articulated_shells(robot, configs: torch.Tensor, n_per_shell: int = 20_000, seed: int = 12345
                              ) -> list[tuple[torch.Tensor, ShellPairs]]:
    """Fresh test points per shell for each of the held-out ``configs`` (C, Q) of ``robot``.

    Returns ``[(q (1, Q) float32, {shell: (points (n, 3), exact distance (n,))})]``, one entry
    per configuration, with ``n = max(10, n_per_shell // C)`` points per shell, labelled with the
    exact signed distance (m) to the union of its posed links.
    """
    from redsdf.data.articulated import PosedRobot, union_signed_distance

    posed = PosedRobot.of(robot)
    per_config = max(10, n_per_shell // len(configs))
    samples = []
    for c, q in enumerate(configs):
        poses = posed.poses(robot, q)
        shells = sample_shell_points(posed.union_mesh(robot, poses), per_config, seed + c,
                                     label=lambda p: union_signed_distance(posed.links, poses, p)[0])
        samples.append((torch.as_tensor(q, dtype=torch.float32)[None], shells))
    return samples


def predict_articulated(field: torch.nn.Module, samples: list[tuple[torch.Tensor, ShellPairs]]) -> ShellPairs:
    """``{shell: (predicted (N,), exact (N,))}`` signed distances (m) of a q-conditioned ``field``
    at the points of ``samples`` (from :func:`sample_articulated_shells`), all configurations
    concatenated in order."""
    per_config = [predict_shells(field, shells, q) for q, shells in samples]
    return {name: (np.concatenate([pairs[name][0] for pairs in per_config]),
                   np.concatenate([pairs[name][1] for pairs in per_config])) for name in SHELLS}


def evaluate_articulated(field: torch.nn.Module, robot, configs: torch.Tensor, n_per_shell: int = 20_000,
                         seed: int = 12345) -> dict[str, dict[str, float]]:
    """Per-shell metrics of a q-conditioned ``field`` over held-out ``configs`` (C, Q) of ``robot``
    (test points as in :func:`sample_articulated_shells`)."""
    return metrics_per_shell(predict_articulated(field, sample_articulated_shells(robot, configs, n_per_shell, seed)))
