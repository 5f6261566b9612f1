"""Analytic signed distance fields of primitives: sphere, box, capsule, plane.

All are exact signed distances (positive outside), differentiable almost everywhere, and
keep the dtype and device of the query points. Their gradients are closed-form (no autograd
graph), which is what a constraint evaluated every control step wants. Parameters are buffers, so ``.to()`` moves
them and they are saved in the state dict.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField

Vector = Sequence[float] | torch.Tensor


def _vec(value: Vector, n: int, name: str) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=torch.get_default_dtype()).reshape(-1)
    if t.numel() != n or not torch.isfinite(t).all():
        raise RedsdfError(f"{name} must be {n} finite numbers, got {value!r}")
    return t


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp(min=torch.finfo(v.dtype).tiny)


def _numpy_unit(v: np.ndarray, norm: np.ndarray) -> np.ndarray:
    return v / np.maximum(norm, np.finfo(np.float64).tiny)[..., None]


def _array(buffer: torch.Tensor) -> np.ndarray:
    return buffer.cpu().numpy()  # a float32 buffer upcasts exactly against float64 points


class AnalyticField(DistanceField):
    """An exact signed distance whose gradient has a closed form: subclasses implement :meth:`closed_form`."""

    exact = True

    def closed_form(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(d (...), ∇x d (..., 3))`` at ``x`` (..., 3), without input checks."""
        raise NotImplementedError

    def distance_and_gradient(self, x, q=None, create_graph=False):
        if create_graph:  # a loss on the gradient needs its graph: autograd
            return super().distance_and_gradient(x, q, create_graph=True)
        x, _, answer = self.checked_query(x, q)
        with torch.no_grad():
            d, grad = self.closed_form(x)
        return d.to(answer), grad.to(answer)

    def numpy_closed_form(self, x: np.ndarray, gradient: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """``(d (...), ∇x d (..., 3))`` at points ``x`` ``(..., 3)``, float64 NumPy, no input checks.

        :meth:`closed_form` in NumPy, for a controller's per-step query of a few points, where
        torch's few microseconds per operation are most of the cost. ``gradient=False`` returns
        ``(d, None)`` at about half the cost (a check that usually finds every point clear).
        """
        raise NotImplementedError


class Sphere(AnalyticField):
    """Sphere of ``radius`` (m) about ``center`` (3,): d = ||x - c|| - r."""

    def __init__(self, center: Vector = (0.0, 0.0, 0.0), radius: float = 1.0):
        super().__init__()
        if not radius > 0:
            raise RedsdfError(f"sphere radius must be positive, got {radius}")
        self.register_buffer("center", _vec(center, 3, "center"))
        self.radius = float(radius)

    def distance(self, x, q=None):
        c = self.center.to(x)
        return torch.linalg.vector_norm(x - c, dim=-1) - self.radius

    def closed_form(self, x):
        offset = x - self.center.to(x)
        return torch.linalg.vector_norm(offset, dim=-1) - self.radius, _unit(offset)

    def numpy_closed_form(self, x, gradient=True):
        offset = x - _array(self.center)
        norm = np.sqrt(np.square(offset).sum(axis=-1))
        return norm - self.radius, _numpy_unit(offset, norm) if gradient else None


class Box(AnalyticField):
    """Box with ``half_extents`` (3,) in metres, centred at ``center``, rotated by ``rotation``.

    ``rotation`` (3, 3) maps box axes to world axes (columns are the box axes); identity
    gives an axis-aligned box. Exact signed distance, including inside the box.
    """

    def __init__(self, center: Vector = (0.0, 0.0, 0.0), half_extents: Vector = (0.5, 0.5, 0.5),
                 rotation: torch.Tensor | None = None):
        super().__init__()
        half = _vec(half_extents, 3, "half_extents")
        if not (half > 0).all():
            raise RedsdfError(f"box half_extents must be positive, got {half.tolist()}")
        rot = torch.eye(3) if rotation is None else torch.as_tensor(rotation, dtype=torch.get_default_dtype())
        if rot.shape != (3, 3) or not torch.allclose(rot @ rot.T, torch.eye(3), atol=1e-5):
            raise RedsdfError("box rotation must be a 3x3 rotation matrix")
        self.register_buffer("center", _vec(center, 3, "center"))
        self.register_buffer("half_extents", half)
        self.register_buffer("rotation", rot)

    def distance(self, x, q=None):
        local = (x - self.center.to(x)) @ self.rotation.to(x)
        excess = local.abs() - self.half_extents.to(x)
        outside = torch.linalg.vector_norm(excess.clamp(min=0.0), dim=-1)
        inside = excess.amax(dim=-1).clamp(max=0.0)
        return outside + inside

    def closed_form(self, x):
        rot = self.rotation.to(x)
        local = (x - self.center.to(x)) @ rot
        excess = local.abs() - self.half_extents.to(x)
        sign = torch.where(local >= 0, 1.0, -1.0).to(x)
        positive = excess.clamp(min=0.0)
        outside = torch.linalg.vector_norm(positive, dim=-1)
        largest = excess.amax(dim=-1, keepdim=True)
        is_outside = (largest > 0).squeeze(-1)
        # outside: towards the nearest box point; inside: along the face of least depth
        nearest_face = torch.zeros_like(excess).scatter_(-1, excess.argmax(dim=-1, keepdim=True), 1.0)
        grad_local = torch.where(is_outside[..., None], _unit(positive), nearest_face) * sign
        return outside + largest.squeeze(-1).clamp(max=0.0), grad_local @ rot.T

    def numpy_closed_form(self, x, gradient=True):
        rot = _array(self.rotation)
        local = (x - _array(self.center)) @ rot
        excess = np.abs(local) - _array(self.half_extents)
        positive = np.maximum(excess, 0.0)
        outside = np.sqrt(np.square(positive).sum(axis=-1))
        largest = excess.max(axis=-1)
        if not gradient:
            return outside + np.minimum(largest, 0.0), None
        nearest_face = np.zeros_like(excess)
        np.put_along_axis(nearest_face, excess.argmax(axis=-1)[..., None], 1.0, axis=-1)
        grad_local = np.where((largest > 0)[..., None], _numpy_unit(positive, outside), nearest_face)
        return outside + np.minimum(largest, 0.0), (grad_local * np.where(local >= 0, 1.0, -1.0)) @ rot.T


class Capsule(AnalyticField):
    """Capsule: all points within ``radius`` of the segment from ``a`` to ``b`` (metres)."""

    def __init__(self, a: Vector, b: Vector, radius: float):
        super().__init__()
        if not radius > 0:
            raise RedsdfError(f"capsule radius must be positive, got {radius}")
        self.register_buffer("a", _vec(a, 3, "a"))
        self.register_buffer("b", _vec(b, 3, "b"))
        self.radius = float(radius)

    def distance(self, x, q=None):
        a, b = self.a.to(x), self.b.to(x)
        ab = b - a
        length_sq = (ab * ab).sum().clamp(min=torch.finfo(x.dtype).tiny)
        t = (((x - a) * ab).sum(-1, keepdim=True) / length_sq).clamp(0.0, 1.0)
        return torch.linalg.vector_norm(x - (a + t * ab), dim=-1) - self.radius

    def closed_form(self, x):
        a, b = self.a.to(x), self.b.to(x)
        ab = b - a
        length_sq = (ab * ab).sum().clamp(min=torch.finfo(x.dtype).tiny)
        t = (((x - a) * ab).sum(-1, keepdim=True) / length_sq).clamp(0.0, 1.0)
        offset = x - (a + t * ab)
        return torch.linalg.vector_norm(offset, dim=-1) - self.radius, _unit(offset)

    def numpy_closed_form(self, x, gradient=True):
        a, ab = _array(self.a), _array(self.b) - _array(self.a)
        length_sq = max(float((ab * ab).sum()), np.finfo(np.float64).tiny)
        t = np.clip(((x - a) * ab).sum(axis=-1, keepdims=True) / length_sq, 0.0, 1.0)
        offset = x - (a + t * ab)
        norm = np.sqrt(np.square(offset).sum(axis=-1))
        return norm - self.radius, _numpy_unit(offset, norm) if gradient else None


class Plane(AnalyticField):
    """Half-space below a plane: d = n·x - offset, positive on the side ``normal`` points to."""

    def __init__(self, normal: Vector = (0.0, 0.0, 1.0), offset: float = 0.0):
        super().__init__()
        n = _vec(normal, 3, "normal")
        norm = torch.linalg.vector_norm(n)
        if norm < 1e-9:
            raise RedsdfError("plane normal must be non-zero")
        self.register_buffer("normal", n / norm)
        self.offset = float(offset)

    def distance(self, x, q=None):
        return x @ self.normal.to(x) - self.offset

    def closed_form(self, x):
        n = self.normal.to(x)
        return x @ n - self.offset, n.expand_as(x)

    def numpy_closed_form(self, x, gradient=True):
        n = _array(self.normal)
        return x @ n - self.offset, np.broadcast_to(n, x.shape).astype(np.float64) if gradient else None
