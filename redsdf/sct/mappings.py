"""Input mappings ``map_q: Rⁿ → SE(3)`` (paper eq. 1): an n-D input ``a`` (n ≤ 6, each in [-1, 1])
becomes a displacement ``ξ = [Δp, Δθ]`` ``(6,)`` in the task frame (see :mod:`redsdf.sct.se3`).

Each mapping scales the input by its per-unit speeds (m/s, rad/s) and the period ``dt`` (s) the
displacement covers. ``dt=None`` (the default) takes the caller's period: the
:class:`~redsdf.wrappers.SCTWrapper` passes its environment's ``dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Sequence

import numpy as np

from redsdf.errors import RedsdfError
from redsdf.sct.se3 import z_cross


def floats(value: Sequence[float], n: int, name: str) -> tuple[float, ...]:
    """``value`` as a tuple of ``n`` finite floats (dataclass fields stay hashable and comparable)."""
    try:
        out = tuple(float(v) for v in np.asarray(value, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError):
        raise RedsdfError(f"{name} must be {n} numbers, got {value!r}") from None
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise RedsdfError(f"{name} must be {n} finite numbers, got {value!r}")
    return out


def positive(value: float, name: str) -> float:
    """``value`` as a float, checked finite and > 0."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise RedsdfError(f"{name} must be a positive number, got {value!r}")
    return v


def horizontal_unit(direction: Sequence[float], name: str) -> tuple[float, float, float]:
    """``direction`` (3,) normalised, checked horizontal (z = 0) and non-zero."""
    d = np.asarray(floats(direction, 3, name))
    if abs(d[2]) > 1e-9 or np.linalg.norm(d) < 1e-9:
        raise RedsdfError(f"{name} must be a non-zero horizontal vector (z = 0), got {direction!r}")
    return tuple(float(v) for v in d / np.linalg.norm(d))


class InputMapping:
    """Base of the input mappings: ``dim`` inputs, :meth:`displacement` of an input."""

    #: the name a TOML template gives this mapping's ``type``
    kind: ClassVar[str] = ""
    dt: float | None = None

    @property
    def dim(self) -> int:
        """Number of inputs n."""
        raise NotImplementedError

    def rates(self, a: np.ndarray) -> np.ndarray:
        """The twist ``[v (3) m/s, ω (3) rad/s]`` (task frame) that input ``a`` ``(n,)`` asks for."""
        raise NotImplementedError

    def displacement(self, a: np.ndarray, dt: float | None = None) -> np.ndarray:
        """The displacement ``(6,)`` of input ``a`` ``(n,)`` over ``self.dt`` (or ``dt`` when that is None).

        Raises:
            RedsdfError: ``a`` does not have ``dim`` finite entries, or no period is known.
        """
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (self.dim,) or not np.isfinite(a).all():
            raise RedsdfError(f"{type(self).__name__} takes {self.dim} finite inputs, got shape {a.shape}")
        period = self.dt if self.dt is not None else dt
        if period is None:
            raise RedsdfError(f"{type(self).__name__} has no period: set its dt or pass dt= (the environment's)")
        return self.rates(a) * period

    def _check_dt(self) -> None:
        if self.dt is not None:
            object.__setattr__(self, "dt", positive(self.dt, "dt"))


@dataclass(frozen=True)
class Translation(InputMapping):
    """The three inputs drive the three translations: ``v = speed · a``, no rotation (n = 3).

    Args:
        speed: m/s per unit input.
        dt: the period (s) of a displacement; None: the caller's.
    """

    speed: float = 0.1
    dt: float | None = None
    kind: ClassVar[str] = "translation"

    def __post_init__(self):
        object.__setattr__(self, "speed", positive(self.speed, "speed"))
        self._check_dt()

    @property
    def dim(self) -> int:
        return 3

    def rates(self, a: np.ndarray) -> np.ndarray:
        return np.concatenate([self.speed * a, np.zeros(3)])


@dataclass(frozen=True)
class TiltProjection(InputMapping):
    """The paper's Pour mapping (n = 3): ``a₃`` drives z, ``[a₁ a₂ 0]`` the tilt angle by scalar projection.

    The tilt rate is ``angular_speed · ([a₁, a₂, 0] · direction)`` about the task-frame axis
    ``z × direction``, so a positive projection moves the tool's opening (its z axis) towards
    ``direction``. The default ``direction = (0, -1, 0)`` tilts about +x (positive roll, the
    Pour task's convention).

    Args:
        speed: m/s of z per unit ``a₃``.
        angular_speed: rad/s of tilt per unit projection.
        direction: the horizontal pour direction (3,) in the task frame (normalised here).
        dt: the period (s) of a displacement; None: the caller's.
    """

    speed: float = 0.05
    angular_speed: float = 0.5
    direction: tuple[float, float, float] = (0.0, -1.0, 0.0)
    dt: float | None = None
    kind: ClassVar[str] = "tilt_projection"

    def __post_init__(self):
        object.__setattr__(self, "speed", positive(self.speed, "speed"))
        object.__setattr__(self, "angular_speed", positive(self.angular_speed, "angular_speed"))
        object.__setattr__(self, "direction", horizontal_unit(self.direction, "direction"))
        self._check_dt()

    @property
    def dim(self) -> int:
        return 3

    @property
    def axis(self) -> np.ndarray:
        """The task-frame tilt axis ``z × direction`` (3,)."""
        return z_cross(self.direction)

    def rates(self, a: np.ndarray) -> np.ndarray:
        tilt = self.angular_speed * float(np.dot((a[0], a[1], 0.0), self.direction))
        return np.concatenate([(0.0, 0.0, self.speed * a[2]), tilt * self.axis])


@dataclass(frozen=True)
class Linear(InputMapping):
    """A general linear mapping: twist ``= matrix @ a`` with ``matrix`` 6 x n (rows ``[v (m/s), ω (rad/s)]``).

    Args:
        matrix: 6 rows of n numbers each (1 ≤ n ≤ 6): the twist per unit of each input.
        dt: the period (s) of a displacement; None: the caller's.
    """

    matrix: tuple[tuple[float, ...], ...] = ((1.0,), (0.0,), (0.0,), (0.0,), (0.0,), (0.0,))
    dt: float | None = None
    kind: ClassVar[str] = "linear"

    def __post_init__(self):
        try:
            m = np.asarray(self.matrix, dtype=np.float64)
        except (TypeError, ValueError):
            raise RedsdfError(f"matrix must be 6 rows of n numbers, got {self.matrix!r}") from None
        if m.ndim != 2 or m.shape[0] != 6 or not 1 <= m.shape[1] <= 6 or not np.isfinite(m).all():
            raise RedsdfError(f"matrix must be 6 x n finite numbers with 1 <= n <= 6, got shape {m.shape}")
        object.__setattr__(self, "matrix", tuple(tuple(float(v) for v in row) for row in m))
        self._check_dt()

    @property
    def dim(self) -> int:
        return len(self.matrix[0])

    def rates(self, a: np.ndarray) -> np.ndarray:
        return np.asarray(self.matrix) @ a


#: the mapping classes by their TOML ``type``
MAPPINGS: dict[str, type[InputMapping]] = {m.kind: m for m in (Translation, TiltProjection, Linear)}
