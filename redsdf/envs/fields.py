"""The tasks' field arguments: a field object, a field file or ``builtin:NAME``, checked for its object."""

from __future__ import annotations

from pathlib import Path

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.io import load_field
from redsdf.fields.precision import NativePrecision

FieldSpec = DistanceField | str | Path


def resolve_field(spec: FieldSpec, role: str, objects: tuple[str, ...], source_hashes: tuple[str, ...] = (),
                  q_dim: int = 0) -> DistanceField:
    """The field for ``role`` (e.g. ``"table_field"``) from a field object or a file path.

    A file must have been trained on one of ``objects`` (its metadata ``"object"``, the
    dataset's source, e.g. ``"builtin:table"`` or ``"human"``) or on a mesh whose hash is in
    ``source_hashes`` (the same geometry from a mesh file); a field object is taken as it is.
    Either way it must take ``q_dim`` configuration variables. The tasks compute in float64
    (the wrapper's dtype); the field is returned wrapped in
    :class:`~redsdf.fields.NativePrecision`, so a learned field runs in the dtype of its weights
    (float32 for the shipped ones: distances within about 1e-7 m of float64, and the human
    constraint about 1.5x faster on one CPU thread).
    """
    if isinstance(spec, DistanceField):
        field = spec
    elif isinstance(spec, (str, Path)):
        field = load_field(spec)
        meta = getattr(field, "metadata", {}) or {}
        obj, digest = meta.get("object"), meta.get("source_hash")
        if obj not in objects and digest not in source_hashes:
            raise RedsdfError(f"{role} '{spec}' is a field of {obj!r}, not of {' / '.join(objects)}: "
                              f"pass a field trained on {objects[0]}")
    else:
        raise RedsdfError(f"{role} must be a DistanceField, a field file or builtin:NAME, got {type(spec).__name__}")
    if field.q_dim != q_dim:
        raise RedsdfError(f"{role} takes {field.q_dim} configuration variables, the task needs {q_dim}: "
                          f"pass a field of {objects[0]}")
    return NativePrecision(field).eval()

