"""Label backends of `redsdf generate`: what computes each point's signed distance and normal target.

- ``igl`` (the default): :func:`redsdf.data.labels.exact_signed_distance`, the exact distance to
  the closest triangle in float64 with the winding-number sign.
- ``mesh-to-sdf``: the mesh-to-sdf package (``pip install 'redsdf[mesh-to-sdf]'``), the
  labeller of the DeepSDF line of work. It builds a point cloud on the surface (virtual scans
  rendered with OpenGL, or points sampled on the triangles) and returns the distance to the
  nearest cloud point, signed by a vote of the nearest points' normals (or by the scans' depth
  buffers). Approximate: docs/labels.md measures it against the exact labels, shell by shell.

Both return ``(distance (N,), normal (N, 3))`` in metres, float64, positive outside, with
``normal`` the unit gradient of the backend's own signed distance.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any, Mapping

import numpy as np
import trimesh

from redsdf.data.labels import exact_signed_distance
from redsdf.data.sampling import bounding_sphere
from redsdf.errors import RedsdfError

LABEL_BACKENDS = ("igl", "mesh-to-sdf")
#: mesh-to-sdf's ways to build the surface cloud and to sign a distance (its own parameter values)
SURFACE_POINT_METHODS = ("scan", "sample")
SIGN_METHODS = ("normal", "depth")
#: the keyword arguments of ``mesh_to_sdf.mesh_to_sdf`` that :func:`mesh_to_sdf_signed_distance` passes on
MESH_TO_SDF_OPTIONS = ("surface_point_method", "sign_method", "bounding_radius", "scan_count", "scan_resolution",
                       "sample_point_count", "normal_sample_count")
#: step of the central differences that give mesh-to-sdf's normal target, m: 1000x its float32
#: round-off at 10 m (1e-6 m), below the near shell's 1 cm spread
FINITE_DIFFERENCE_STEP = 1e-3


def label_points(mesh: trimesh.Trimesh, points: np.ndarray, backend: str = "igl", progress: bool = False,
                 desc: str = "labelling") -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) and unit normal target (N, 3) at ``points`` (N, 3), m, by ``backend``.

    ``backend`` is one of :data:`LABEL_BACKENDS`; mesh-to-sdf runs with its own defaults
    (``surface_point_method="scan"``, ``sign_method="normal"``). ``progress`` shows a bar where
    the backend labels in chunks (igl; mesh-to-sdf labels in one call).
    """
    check_label_backend(backend)
    if backend == "igl":
        return exact_signed_distance(mesh, points, progress=progress, desc=desc)
    return mesh_to_sdf_signed_distance(mesh, points)


def check_label_backend(backend: str) -> str:
    """``backend`` if it is one of :data:`LABEL_BACKENDS`, else a one-line :class:`RedsdfError`."""
    if backend not in LABEL_BACKENDS:
        raise RedsdfError(f"unknown label backend '{backend}': choose from {', '.join(LABEL_BACKENDS)}")
    return backend


def import_mesh_to_sdf() -> ModuleType:
    """The ``mesh_to_sdf`` module, rendering headless through EGL unless ``PYOPENGL_PLATFORM`` says otherwise.

    pyrender picks its OpenGL platform when it is first imported; without a display only EGL
    (Debian/Ubuntu: ``libegl1``, with Mesa's software renderer when there is no GPU) or OSMesa
    can render the scans, so ``PYOPENGL_PLATFORM=egl`` is set for this process if unset.
    """
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import mesh_to_sdf
    except ModuleNotFoundError:
        raise RedsdfError("label backend 'mesh-to-sdf' needs the mesh-to-sdf package: "
                          "pip install 'redsdf[mesh-to-sdf]'") from None
    except ImportError as err:  # PyOpenGL found no library for the platform
        raise RedsdfError(f"mesh-to-sdf could not load OpenGL ({' '.join(map(str, err.args))}): install libegl1 "
                          "(apt-get install libegl1) or set PYOPENGL_PLATFORM, or use the igl labels") from None
    return mesh_to_sdf


def mesh_to_sdf_signed_distance(mesh: trimesh.Trimesh, points: np.ndarray, options: Mapping[str, Any] | None = None,
                                step: float = FINITE_DIFFERENCE_STEP) -> tuple[np.ndarray, np.ndarray]:
    """mesh-to-sdf's signed distance (N,) at ``points`` (N, 3) and the unit gradient (N, 3) of it, m, float64.

    One call of ``mesh_to_sdf.mesh_to_sdf`` labels the points and their six neighbours at
    ``step`` along each axis, so the central differences see the same surface cloud (``sample``
    draws a new one per call, unseeded): the library returns no gradient of its distance. That
    is 7x the queries of the distance alone; building the cloud, once per call, dominates up to
    a few 100k points. Mesh and points are shifted so the bounding sphere's centre is the origin,
    where mesh-to-sdf aims its scans (a shift leaves the signed distance unchanged).

    Args:
        mesh: triangle mesh in metres.
        points: ``(N, 3)`` query points in metres.
        options: keyword arguments of ``mesh_to_sdf.mesh_to_sdf`` (:data:`MESH_TO_SDF_OPTIONS`),
            default the library's: ``surface_point_method`` ``"scan"`` (100 views of 400 x 400
            pixels rendered with OpenGL) or ``"sample"`` (``sample_point_count`` = 10 million
            points on the triangles, about 2 GB, no OpenGL); ``sign_method`` ``"normal"`` (vote
            of the ``normal_sample_count`` = 11 nearest points' normals) or ``"depth"`` (seen by
            a scan means outside; ``"scan"`` only).
        step: central-difference step, m.
    """
    options = dict(options or {})
    unknown = sorted(set(options) - set(MESH_TO_SDF_OPTIONS))
    if unknown:
        raise RedsdfError(f"unknown mesh-to-sdf option(s) {', '.join(unknown)}: choose from "
                          f"{', '.join(MESH_TO_SDF_OPTIONS)}")
    surface, sign = options.get("surface_point_method", "scan"), options.get("sign_method", "normal")
    if surface not in SURFACE_POINT_METHODS:
        raise RedsdfError(f"unknown surface_point_method '{surface}': choose from {', '.join(SURFACE_POINT_METHODS)}")
    if sign not in SIGN_METHODS:
        raise RedsdfError(f"unknown sign_method '{sign}': choose from {', '.join(SIGN_METHODS)}")
    if sign == "depth" and surface != "scan":
        raise RedsdfError("sign_method 'depth' reads the scans' depth buffers: use surface_point_method 'scan'")
    mesh_to_sdf = import_mesh_to_sdf()
    centre, _ = bounding_sphere(mesh)
    shifted = mesh.copy()
    shifted.apply_translation(-centre)
    points = np.asarray(points, dtype=np.float64) - centre
    offsets = np.concatenate([np.zeros((1, 3)), step * np.eye(3), -step * np.eye(3)])  # (7, 3)
    queries = (points[None] + offsets[:, None]).reshape(-1, 3)
    signed = np.asarray(mesh_to_sdf.mesh_to_sdf(shifted, queries, **options), dtype=np.float64).reshape(7, -1)
    gradient = (signed[1:4] - signed[4:7]).T / (2 * step)
    return signed[0], gradient / np.maximum(np.linalg.norm(gradient, axis=1, keepdims=True), 1e-300)
