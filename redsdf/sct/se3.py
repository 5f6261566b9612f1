"""SE(3) helpers for shared control templates: poses as 4x4 float64 matrices, displacements as 6-vectors.

A pose ``H`` ``(4, 4)`` maps tool coordinates to task coordinates: ``H[:3, :3]`` is the tool's
orientation and ``H[:3, 3]`` its origin (m), both in the task frame. A displacement ``ξ`` ``(6,)``
is ``[Δp (3) m, Δθ (3) rad]``, both expressed in the task frame, with the rotation vector ``Δθ``
turning the tool about its own origin: :func:`displace` gives ``p' = p + Δp`` and
``R' = exp(Δθ) R``. Divided by the control period it is the tool twist of the SCT task protocol
(``[v, ω]``, task frame, ω about the tool origin). Rotations go through
:class:`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from redsdf.errors import RedsdfError

#: the last row of a homogeneous transform and the identity its rotation block's R Rᵀ must equal
_BOTTOM_ROW, _EYE3 = np.array([0.0, 0.0, 0.0, 1.0]), np.eye(3)


def _valid_matrix_option() -> dict:
    """``{"assume_valid": True}`` where scipy's ``Rotation.from_matrix`` takes it (scipy >= 1.17), else ``{}``."""
    try:
        Rotation.from_matrix(_EYE3, assume_valid=True)
    except TypeError:
        return {}
    return {"assume_valid": True}


_VALID_MATRIX = _valid_matrix_option()


def rotation_of(matrix: np.ndarray) -> Rotation:
    """The rotation of a matrix ``(..., 3, 3)`` that is already orthonormal with determinant 1.

    scipy >= 1.17 then skips its re-orthonormalisation (6x faster on one matrix, which is what a
    per-step controller converts); older scipy re-orthonormalises, with the same result.
    """
    return Rotation.from_matrix(matrix, **_VALID_MATRIX)


def as_pose(pose: np.ndarray | Sequence, name: str = "pose") -> np.ndarray:
    """``pose`` as a float64 ``(4, 4)`` homogeneous transform (a copy), checked.

    Raises:
        RedsdfError: not ``(4, 4)``, not finite, last row not ``[0, 0, 0, 1]`` or the rotation not orthonormal.
    """
    h = np.array(pose, dtype=np.float64)
    if h.shape != (4, 4) or not np.isfinite(h).all():
        raise RedsdfError(f"{name} must be a finite (4, 4) homogeneous transform, got shape {h.shape}")
    bottom_off = np.abs(h[3] - _BOTTOM_ROW).max()
    if bottom_off > 1e-8 or np.abs(h[:3, :3] @ h[:3, :3].T - _EYE3).max() > 1e-6:
        raise RedsdfError(f"{name} must have the last row [0, 0, 0, 1] and an orthonormal rotation block")
    return h


def make_pose(position: Sequence[float] = (0.0, 0.0, 0.0), rotvec: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The pose ``(4, 4)`` at ``position`` (3,) m with the orientation of rotation vector ``rotvec`` (3,) rad."""
    h = np.eye(4)
    h[:3, :3] = Rotation.from_rotvec(np.asarray(rotvec, dtype=np.float64)).as_matrix()
    h[:3, 3] = np.asarray(position, dtype=np.float64)
    return h


def displace(pose: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``pose`` ``(4, 4)`` moved by the displacement ``xi`` ``(6,)``: ``p + Δp``, ``exp(Δθ) R`` (task frame)."""
    out = np.array(pose, dtype=np.float64)
    out[:3, 3] += xi[:3]
    if xi[3:].any():
        out[:3, :3] = Rotation.from_rotvec(xi[3:]).as_matrix() @ out[:3, :3]
    return out


def displacement(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The displacement ``(6,)`` that takes ``start`` to ``end`` (both ``(4, 4)``): ``[p' - p, rotvec(R' Rᵀ)]``.

    The inverse of :func:`displace` for rotations below π. Both rotation blocks must be orthonormal
    (rigid poses, as :func:`as_pose` checks).
    """
    rot = rotation_of(end[:3, :3] @ start[:3, :3].T).as_rotvec()
    return np.concatenate([end[:3, 3] - start[:3, 3], rot])


def rotate(pose: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """``pose`` turned about its own origin by the task-frame rotation vector ``rotvec`` (3,) rad."""
    return displace(pose, np.concatenate([np.zeros(3), rotvec]))


def z_cross(v: np.ndarray | Sequence[float]) -> np.ndarray:
    """``ẑ × v`` ``(3,)`` of a 3-vector: ``[-v_y, v_x, 0]`` (``np.cross`` takes tens of µs on one pair)."""
    return np.array([-v[1], v[0], 0.0])


def tilt_angle(pose: np.ndarray) -> float:
    """The tilt ``α = arccos(z_tool · z_task)`` in ``[0, π]`` (rad), computed as an atan2 (exact near 0 and π)."""
    z = pose[:3, 2]
    return float(np.arctan2(np.hypot(z[0], z[1]), z[2]))


def tilt_axis(pose: np.ndarray) -> np.ndarray:
    """The unit task-frame axis ``(3,)`` about which a positive rotation increases the tilt.

    ``z_task × z_tool`` normalised; upright (or upside-down) tools, where it vanishes, tilt about
    their own x axis, which is the pouring convention (positive roll).
    """
    axis = z_cross(pose[:3, 2])
    norm = math.hypot(axis[0], axis[1])
    if norm < 1e-12:
        return pose[:3, 0] / np.linalg.norm(pose[:3, 0])
    return axis / norm
