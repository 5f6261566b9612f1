"""Active constraints ``project_q: SE(3) → SE(3)`` (paper eq. 3): each maps a pose ``(4, 4)`` onto its set.

A constraint leaves a pose that satisfies it unchanged, so every projection is idempotent. A
phase applies its constraints in order; where two act on the same coordinates the later one
wins (put keep-outs last). Angles are the tilt ``α = arccos(z_tool · z_task)`` of the SCT task
protocol (:func:`redsdf.sct.se3.tilt_angle`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import ClassVar, Mapping

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.primitives import AnalyticField
from redsdf.sct.mappings import floats, horizontal_unit, positive
from redsdf.sct.se3 import rotate, tilt_angle, tilt_axis, z_cross


class ActiveConstraint:
    """Base of the active constraints: :meth:`project` a pose onto the constraint's set."""

    #: the name a TOML template gives this constraint's ``type``
    kind: ClassVar[str] = ""

    def project(self, pose: np.ndarray) -> np.ndarray:
        """The pose ``(4, 4)`` closest (in this constraint's sense) to ``pose`` that satisfies it; a new array."""
        raise NotImplementedError

    def resolved(self, fields: Mapping[str, DistanceField]) -> ActiveConstraint:
        """This constraint with its named distance fields looked up in ``fields`` (only :class:`KeepOut` has any)."""
        return self


@dataclass(frozen=True)
class TiltBound(ActiveConstraint):
    """Keep the tilt ``α`` within ``[low, high]`` (rad), turning the tool about its origin in its tilt plane.

    A pose outside is turned by ``clip(α) - α`` about :func:`~redsdf.sct.se3.tilt_axis` (the
    shortest turn; an upright tool turns about its own x axis). The tool's azimuth is kept.
    """

    low: float = 0.0
    high: float = math.pi
    kind: ClassVar[str] = "tilt_bound"

    def __post_init__(self):
        low, high = float(self.low), float(self.high)
        if not 0.0 <= low <= high <= math.pi:
            raise RedsdfError(f"tilt bounds must satisfy 0 <= low <= high <= pi, got low={self.low}, high={self.high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def project(self, pose: np.ndarray) -> np.ndarray:
        alpha = tilt_angle(pose)
        target = min(max(alpha, self.low), self.high)
        if target == alpha:
            return np.array(pose, dtype=np.float64)
        return rotate(pose, tilt_axis(pose) * (target - alpha))


@dataclass(frozen=True)
class TiltFromDistance(ActiveConstraint):
    """Orientation as a function of the distance to the target (the paper's Tilt phase).

    With ``d = ||p - target||``, the tilt is ``far_tilt`` at ``d >= far_distance``,
    ``near_tilt`` at ``d <= near_distance`` and linear in between; the orientation becomes that
    pure tilt about the task-frame axis ``z × direction`` (the opening leans towards
    ``direction``). The position is kept.

    Args:
        near_distance, far_distance: m, ``0 <= near < far``.
        near_tilt, far_tilt: rad, in ``[0, π]``.
        direction: the horizontal pour direction (3,) in the task frame.
        target: the target point (3,) in the task frame (m).
    """

    near_distance: float = 0.04
    far_distance: float = 0.15
    near_tilt: float = 1.0
    far_tilt: float = 0.0
    direction: tuple[float, float, float] = (0.0, -1.0, 0.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind: ClassVar[str] = "tilt_from_distance"

    def __post_init__(self):
        near, far = float(self.near_distance), float(self.far_distance)
        if not 0.0 <= near < far:
            raise RedsdfError(f"need 0 <= near_distance < far_distance, got {self.near_distance}, {self.far_distance}")
        for name in ("near_tilt", "far_tilt"):
            if not 0.0 <= float(getattr(self, name)) <= math.pi:
                raise RedsdfError(f"{name} must be in [0, pi] rad, got {getattr(self, name)!r}")
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "near_distance", near)
        object.__setattr__(self, "far_distance", far)
        object.__setattr__(self, "direction", horizontal_unit(self.direction, "direction"))
        object.__setattr__(self, "target", floats(self.target, 3, "target"))

    def tilt(self, distance: float) -> float:
        """The tilt (rad) this constraint prescribes at ``distance`` (m) from the target."""
        return float(np.interp(distance, (self.near_distance, self.far_distance), (self.near_tilt, self.far_tilt)))

    def project(self, pose: np.ndarray) -> np.ndarray:
        out = np.array(pose, dtype=np.float64)
        alpha = self.tilt(math.dist(out[:3, 3], self.target))
        axis = z_cross(self.direction)
        out[:3, :3] = Rotation.from_rotvec(axis * alpha).as_matrix()
        return out


@dataclass(frozen=True)
class Cuboid(ActiveConstraint):
    """Keep the position within an axis-aligned box of edge lengths ``size`` (3,) m about ``center`` (3,) m.

    The projection clips each coordinate (the closest point of the box); orientation is kept.
    """

    size: tuple[float, float, float] = (0.008, 0.008, 0.1)
    center: tuple[float, float, float] = (0.0, 0.0, 0.05)
    kind: ClassVar[str] = "cuboid"

    def __post_init__(self):
        size = floats(self.size, 3, "size")
        if min(size) < 0:
            raise RedsdfError(f"cuboid size must be >= 0 in every axis, got {self.size!r}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "center", floats(self.center, 3, "center"))

    def project(self, pose: np.ndarray) -> np.ndarray:
        out = np.array(pose, dtype=np.float64)
        half, c = np.asarray(self.size) / 2, np.asarray(self.center)
        out[:3, 3] = np.clip(out[:3, 3], c - half, c + half)
        return out


@dataclass(frozen=True)
class Cone(ActiveConstraint):
    """Keep the position within the infinite circular cone at ``apex`` (3,) m about ``axis`` (3,) of ``half_angle``.

    The projection is the closest point of the cone (a convex set): the point itself inside,
    the apex in the polar region, else the foot on the nearest generator. Orientation is kept.
    """

    half_angle: float = 0.25
    apex: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    kind: ClassVar[str] = "cone"

    def __post_init__(self):
        if not 0.0 < float(self.half_angle) < math.pi / 2:
            raise RedsdfError(f"cone half_angle must be in (0, pi/2) rad, got {self.half_angle!r}")
        object.__setattr__(self, "half_angle", float(self.half_angle))
        object.__setattr__(self, "apex", floats(self.apex, 3, "apex"))
        a = np.asarray(floats(self.axis, 3, "axis"))
        if np.linalg.norm(a) < 1e-9:
            raise RedsdfError("cone axis must be non-zero")
        object.__setattr__(self, "axis", tuple(float(v) for v in a / np.linalg.norm(a)))

    def project(self, pose: np.ndarray) -> np.ndarray:
        out = np.array(pose, dtype=np.float64)
        axis = np.asarray(self.axis)
        v = out[:3, 3] - self.apex
        h = float(v @ axis)
        radial = v - h * axis
        r = float(np.linalg.norm(radial))
        cos, sin = math.cos(self.half_angle), math.sin(self.half_angle)
        if r * cos <= h * sin:  # inside
            return out
        if h * cos + r * sin <= 0:  # polar cone: the apex is closest
            out[:3, 3] = self.apex
            return out
        s = h * cos + r * sin
        out[:3, 3] = np.asarray(self.apex) + s * (cos * axis + sin * radial / r)
        return out


@dataclass(frozen=True)
class FixedOrientation(ActiveConstraint):
    """Fix the orientation to the rotation vector ``rotvec`` (3,) rad (task frame); the position is kept."""

    rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind: ClassVar[str] = "fixed_orientation"

    def __post_init__(self):
        object.__setattr__(self, "rotvec", floats(self.rotvec, 3, "rotvec"))

    @cached_property
    def matrix(self) -> np.ndarray:
        """The fixed orientation ``(3, 3)`` (read-only)."""
        m = Rotation.from_rotvec(self.rotvec).as_matrix()
        m.flags.writeable = False
        return m

    def project(self, pose: np.ndarray) -> np.ndarray:
        out = np.array(pose, dtype=np.float64)
        out[:3, :3] = self.matrix
        return out


@dataclass(frozen=True)
class KeepOut(ActiveConstraint):
    """Keep the tool's ``points`` at least ``margin`` (m) away from a distance field (d >= margin).

    The projection moves the position (never the orientation) by Newton steps on
    ``d(x) = margin`` for the point of the largest violation, along the field's gradient
    (``distance_and_gradient``), at most ``iterations`` times; it stops once every point is
    within ``tolerance`` (m) of the margin or better. On an exact signed distance (analytic
    primitives) one step is exact; a learned field may need a few.

    Args:
        field: a :class:`~redsdf.fields.base.DistanceField` in the task frame, or the name of
            one of the task's ``sct_fields`` (resolved by
            :meth:`~redsdf.sct.SharedControlTemplate.resolve`).
        margin: m.
        points: ``(k, 3)`` points in the tool frame (m); the tool origin by default.
        iterations: the most Newton steps.
        tolerance: m of violation accepted.
    """

    field: str | DistanceField = "obstacle"
    margin: float = 0.02
    points: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),)
    iterations: int = 10
    tolerance: float = 1e-7
    kind: ClassVar[str] = "keep_out"

    def __post_init__(self):
        if not isinstance(self.field, (str, DistanceField)):
            raise RedsdfError(f"keep-out field must be a DistanceField or a name, got {type(self.field).__name__}")
        if not math.isfinite(float(self.margin)):
            raise RedsdfError(f"keep-out margin must be a finite number of metres, got {self.margin!r}")
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.isfinite(pts).all():
            raise RedsdfError(f"keep-out points must be (k, 3) finite tool-frame points, got shape {pts.shape}")
        if int(self.iterations) < 1:
            raise RedsdfError(f"keep-out iterations must be >= 1, got {self.iterations!r}")
        object.__setattr__(self, "margin", float(self.margin))
        object.__setattr__(self, "points", tuple(tuple(float(v) for v in p) for p in pts))
        object.__setattr__(self, "iterations", int(self.iterations))
        object.__setattr__(self, "tolerance", positive(self.tolerance, "tolerance"))

    def resolved(self, fields: Mapping[str, DistanceField]) -> KeepOut:
        if not isinstance(self.field, str):
            return self
        if self.field not in fields:
            raise RedsdfError(f"keep-out field {self.field!r} is not among the task's sct_fields {sorted(fields)}: "
                              "name one of those or pass a DistanceField")
        return replace(self, field=fields[self.field])

    def points_at(self, pose: np.ndarray) -> np.ndarray:
        """The tool points ``(k, 3)`` (m, task frame) at ``pose`` ``(4, 4)``."""
        return np.asarray(self.points) @ pose[:3, :3].T + pose[:3, 3]

    def clearance(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(d (k,), ∇d (k, 3))``: the field's distance (m) and gradient at the tool points of ``pose``.

        An analytic field answers in NumPy (:meth:`~redsdf.fields.primitives.AnalyticField.numpy_closed_form`:
        tens of µs where a torch query of a few points takes hundreds); any other through torch.
        """
        field, x = self._field(), self.points_at(pose)
        if isinstance(field, AnalyticField):
            return field.numpy_closed_form(x)
        d, g = field.distance_and_gradient(torch.as_tensor(x, dtype=torch.float64))
        return d.detach().cpu().double().numpy(), g.detach().cpu().double().numpy()

    def _field(self) -> DistanceField:
        if isinstance(self.field, str):
            raise RedsdfError(f"keep-out field {self.field!r} is a name: call template.resolve(fields) first")
        return self.field

    def _clear(self, pose: np.ndarray) -> bool:
        """Whether an analytic field's distances alone show every point within ``tolerance`` of the margin or
        better (the usual case, at half the cost of the gradients); False for other fields."""
        field = self._field()
        return isinstance(field, AnalyticField) and bool(
            (self.margin - field.numpy_closed_form(self.points_at(pose), gradient=False)[0]).max() <= self.tolerance)

    def project(self, pose: np.ndarray) -> np.ndarray:
        out = np.array(pose, dtype=np.float64)
        for _ in range(self.iterations):
            if self._clear(out):
                break
            d, g = self.clearance(out)
            gap = self.margin - d
            worst = int(np.argmax(gap))
            norm_sq = float(g[worst] @ g[worst])
            if gap[worst] <= self.tolerance or norm_sq < 1e-12:
                break
            out[:3, 3] += gap[worst] * g[worst] / norm_sq
        return out


#: the constraint classes by their TOML ``type``
CONSTRAINTS: dict[str, type[ActiveConstraint]] = {
    c.kind: c for c in (TiltBound, TiltFromDistance, Cuboid, Cone, FixedOrientation, KeepOut)}
