"""The HDF5 dataset format: labelled points plus the metadata a field needs.

Datasets (one row per point):
    points (N, 3) float32, m          query points
    distance (N,) float32, m          exact signed distance (positive outside)
    normal (N, 3) float32             unit gradient of the exact signed distance (zero: undefined)
    weight (N,) float32               per-point loss weight
    region (N,) uint8                 how the point was drawn (see redsdf.data.sampling)
    config_index (N,) int32           row of ``configs`` the point belongs to
    configs (C, Q) float32, rad/m     object configurations (Q = 0 for a rigid mesh)
Attributes: format, format_version, units, centre (3,), bounding_radius, box_center (3,),
box_half_extents (3,), box_rotation (3, 3) (the oriented bounding box, world from box),
source, source_hash, generator (JSON of the generator parameters), library_version.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from redsdf._atomic import atomic_path
from redsdf._version import __version__
from redsdf.errors import RedsdfError

FORMAT = "redsdf-dataset"
FORMAT_VERSION = 1
COLUMNS = {"points": 2, "distance": 1, "normal": 2, "weight": 1, "region": 1, "config_index": 1}
ATTRIBUTES = ("units", "centre", "bounding_radius", "box_center", "box_half_extents", "box_rotation",
              "source", "source_hash", "generator", "library_version")


@dataclass
class PointDataset:
    """Labelled points in memory (numpy arrays, shapes as in the module docstring)."""

    points: np.ndarray
    distance: np.ndarray
    normal: np.ndarray
    weight: np.ndarray
    region: np.ndarray
    config_index: np.ndarray
    configs: np.ndarray
    attrs: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def q_dim(self) -> int:
        return int(self.configs.shape[1])


#: the shape of each geometric attribute (() a number), and whether it must be positive
GEOMETRY = {"centre": ((3,), False), "bounding_radius": ((), True), "box_center": ((3,), False),
            "box_half_extents": ((3,), True), "box_rotation": ((3, 3), False)}
#: coordinates are stored as float32; beyond this distance from the origin (m) they lose more than
#: PRECISION_M (half a float32 step: 2^-24 of the coordinate)
PRECISION_M = 1e-4
MAX_COORDINATE_M = PRECISION_M * 2.0**24


def check_precision(points: np.ndarray) -> None:
    """Refuse points ``(N, 3)`` (m) too far from the origin to be stored as float32 within PRECISION_M."""
    reach = float(np.abs(points).max()) if len(points) else 0.0
    if reach > MAX_COORDINATE_M:
        raise RedsdfError(f"points reach {reach:.3g} m from the origin, where float32 storage moves them by up to "
                          f"{reach * 2.0**-24 * 1000:.2g} mm (labels would no longer match): move the object near the "
                          f"origin (within {MAX_COORDINATE_M:.0f} m) or check its units")


def write_dataset(path: str | Path, data: PointDataset) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, then rename); points too far out for float32
    (:func:`check_precision`) are refused."""
    check_precision(data.points)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.create_dataset("points", data=data.points.astype(np.float32), compression="lzf")
            f.create_dataset("distance", data=data.distance.astype(np.float32), compression="lzf")
            f.create_dataset("normal", data=data.normal.astype(np.float32), compression="lzf")
            f.create_dataset("weight", data=data.weight.astype(np.float32), compression="lzf")
            f.create_dataset("region", data=data.region.astype(np.uint8), compression="lzf")
            f.create_dataset("config_index", data=data.config_index.astype(np.int32), compression="lzf")
            f.create_dataset("configs", data=data.configs.astype(np.float32))
            for key, value in data.attrs.items():
                f.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
            f.attrs["library_version"] = __version__


def read_dataset(path: str | Path) -> PointDataset:
    """Read a dataset written by :func:`write_dataset`, checking format, columns, dtypes, shapes and
    values (finite numbers, non-negative weights, valid configuration rows, the geometry attributes)
    so that nothing broken reaches training."""
    path = Path(path)
    if not path.is_file():
        raise RedsdfError(f"dataset '{path}' not found: create it with `redsdf generate MESH -o {path}`")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise RedsdfError(f"'{path}' is not a readable HDF5 file (truncated or another format): "
                          "regenerate it with `redsdf generate`") from None
    with f:
        if f.attrs.get("format") != FORMAT:
            raise RedsdfError(f"'{path}' is an HDF5 file but not a redsdf dataset: create one with `redsdf generate`")
        missing = [c for c in (*COLUMNS, "configs") if not isinstance(f.get(c), h5py.Dataset)]
        if missing:
            raise RedsdfError(f"dataset '{path}' lacks column(s) {', '.join(missing)}: regenerate it with "
                              "`redsdf generate`")
        try:
            arrays = {name: f[name][()] for name in (*COLUMNS, "configs")}
        except OSError:
            raise RedsdfError(f"dataset '{path}' is corrupt (a column cannot be read): regenerate it") from None
        attrs = {}
        for key in ATTRIBUTES:
            if key not in f.attrs:
                raise RedsdfError(f"dataset '{path}' lacks attribute '{key}': regenerate it with `redsdf generate`")
            attrs[key] = f.attrs[key]
    _check_columns(path, arrays)
    _check_attributes(path, attrs)
    try:
        attrs["generator"] = json.loads(attrs["generator"], parse_constant=_no_constant)
    except (TypeError, ValueError):
        raise RedsdfError(f"dataset '{path}': attribute 'generator' is not JSON: regenerate it") from None
    attrs = {k: v.tolist() if isinstance(v, np.ndarray) else v.item() if isinstance(v, np.generic) else v
             for k, v in attrs.items()}
    return PointDataset(**arrays, attrs=attrs)


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number")


def _check_columns(path: Path, arrays: dict[str, np.ndarray]) -> None:
    n = len(arrays["points"]) if arrays["points"].ndim else 0
    for name, ndim in COLUMNS.items():
        a = arrays[name]
        if a.ndim != ndim or len(a) != n or (name in ("points", "normal") and a.shape[1] != 3):
            raise RedsdfError(f"dataset '{path}': column '{name}' has shape {a.shape}, expected {n} rows: "
                              "regenerate it")
    if n == 0:
        raise RedsdfError(f"dataset '{path}' has no points: regenerate it with non-zero counts")
    kinds = {name: "iu" if name in ("region", "config_index") else "f" for name in (*COLUMNS, "configs")}
    wrong = [name for name, kind in kinds.items() if arrays[name].dtype.kind not in kind]
    if wrong:
        raise RedsdfError(f"dataset '{path}': column(s) {', '.join(wrong)} have the wrong dtype "
                          f"({', '.join(str(arrays[w].dtype) for w in wrong)}): regenerate it")
    index = arrays["config_index"]
    if arrays["configs"].ndim != 2 or index.min() < 0 or index.max() >= len(arrays["configs"]):
        raise RedsdfError(f"dataset '{path}': config_index points past the configs table: regenerate it")
    bad = [name for name in ("points", "distance", "normal", "weight", "configs")
           if not np.isfinite(arrays[name]).all()]
    if bad:
        raise RedsdfError(f"dataset '{path}' contains NaN or inf in {', '.join(bad)}: regenerate it")
    if (arrays["weight"] < 0).any():
        raise RedsdfError(f"dataset '{path}' has negative weights: regenerate it (weights are >= 0)")


def _check_attributes(path: Path, attrs: dict) -> None:
    for key, (shape, positive) in GEOMETRY.items():
        try:
            value = np.asarray(attrs[key], dtype=np.float64)
        except (TypeError, ValueError):
            value = np.full(1, np.nan)
        if value.shape != shape or not np.isfinite(value).all() or (positive and not (value > 0).all()):
            got = f"shape {value.shape}" if value.ndim else f"{value.item()!r}"
            raise RedsdfError(f"dataset '{path}': attribute '{key}' is {got}, expected "
                              f"{'a' if positive else 'finite'} {'positive ' if positive else ''}"
                              f"{'number' if not shape else 'array of shape ' + str(shape)}: regenerate it")
    rotation = np.asarray(attrs["box_rotation"], dtype=np.float64)
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-4):
        raise RedsdfError(f"dataset '{path}': attribute 'box_rotation' is not a rotation: regenerate it")
