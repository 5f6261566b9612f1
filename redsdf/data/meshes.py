"""Meshes for field generation: loading user files, the builtin objects, validation, hashing.

Builtin objects are procedural (no files): ``builtin:table`` is a 1.2 x 0.8 m table top on four
legs, ``builtin:shelf`` a shelf with three boards between two side walls. Both are built as
boolean unions (manifold3d), so they are watertight. Units are metres; the floor is z = 0.
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import numpy as np
import trimesh

from redsdf.errors import RedsdfError

BUILTIN_PREFIX = "builtin:"
#: sizes (m, longest side) the sampling defaults are made for; outside, a mesh is likely in other units
SIZE_RANGE_M = (1e-3, 1e3)


def _box(extents: tuple[float, float, float], center: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


BoxPart = tuple[tuple[float, float, float], tuple[float, float, float]]


def table_parts(length: float = 1.2, width: float = 0.8, height: float = 0.75,
                top_thickness: float = 0.04, leg_side: float = 0.05, leg_inset: float = 0.05) -> list[BoxPart]:
    """The boxes ``(extents, center)`` (m) whose union is :func:`make_table`'s table: the top, then four legs."""
    top = ((length, width, top_thickness), (0.0, 0.0, height - top_thickness / 2))
    leg_height = height - top_thickness
    dx = length / 2 - leg_inset - leg_side / 2
    dy = width / 2 - leg_inset - leg_side / 2
    # legs reach 1 mm into the top so the union is one solid without coplanar internal faces
    legs = [((leg_side, leg_side, leg_height + 1e-3), (sx * dx, sy * dy, (leg_height + 1e-3) / 2))
            for sx in (-1, 1) for sy in (-1, 1)]
    return [top, *legs]


def make_table(**kwargs) -> trimesh.Trimesh:
    """A table: top ``length`` x ``width`` (m) whose upper face is at ``height``, on four square legs
    (keyword arguments of :func:`table_parts`)."""
    return trimesh.boolean.union([_box(e, c) for e, c in table_parts(**kwargs)], engine="manifold")


def shelf_parts(width: float = 0.8, depth: float = 0.4, height: float = 1.2,
                board_thickness: float = 0.02, wall_thickness: float = 0.02, boards: int = 3) -> list[BoxPart]:
    """The boxes ``(extents, center)`` (m) whose union is :func:`make_shelf`'s shelf: two side walls
    (x = ±(width - wall) / 2), then the boards from bottom to top."""
    inner = width - 2 * wall_thickness
    walls = [((wall_thickness, depth, height), (sx * (width - wall_thickness) / 2, 0.0, height / 2)) for sx in (-1, 1)]
    levels = np.linspace(board_thickness / 2, height - board_thickness / 2, boards)
    return [*walls, *[((inner + 2e-3, depth, board_thickness), (0.0, 0.0, float(z))) for z in levels]]


def make_shelf(**kwargs) -> trimesh.Trimesh:
    """A shelf: ``boards`` horizontal boards (bottom, middle, top) between two side walls (m)
    (keyword arguments of :func:`shelf_parts`)."""
    return trimesh.boolean.union([_box(e, c) for e, c in shelf_parts(**kwargs)], engine="manifold")


BUILTINS = {"table": make_table, "shelf": make_shelf}


def load_mesh(source: str) -> trimesh.Trimesh:
    """Load ``source`` (a file trimesh reads, or ``builtin:NAME``) as one validated triangle mesh.

    Raises :class:`RedsdfError` for a missing, unreadable, empty or degenerate mesh. Warns for
    a mesh that is not watertight (labels stay correct: the sign comes from the winding number).
    """
    if source.startswith(BUILTIN_PREFIX):
        name = source[len(BUILTIN_PREFIX):]
        if name not in BUILTINS:
            raise RedsdfError(f"unknown builtin object '{name}': choose one of "
                              f"{', '.join(BUILTIN_PREFIX + n for n in BUILTINS)}")
        return BUILTINS[name]()
    path = Path(source)
    if not path.is_file():
        raise RedsdfError(f"mesh file '{source}' not found: check the path, or use builtin:table / builtin:shelf")
    if _truncated_binary_stl(path):
        raise RedsdfError(f"mesh '{source}' is a truncated binary STL (fewer bytes than its triangle count says): "
                          "export or copy it again")
    try:  # unprocessed first: processing drops NaN vertices and the faces that use them without a word
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for unreadable files
        detail = str(err).splitlines()[0] if str(err) else "no details"
        raise RedsdfError(f"could not read mesh '{source}' ({type(err).__name__}: {detail}): "
                          "use a mesh format trimesh reads (STL, OBJ, PLY, OFF, GLB)") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise RedsdfError(f"mesh '{source}' holds no triangles: export the object as a triangle mesh")
    if len(mesh.vertices) and not np.isfinite(mesh.vertices).all():
        raise RedsdfError(f"mesh '{source}' has NaN or inf vertex coordinates: repair or re-export it")
    mesh.process()
    return validate_mesh(mesh, source)


def _truncated_binary_stl(path: Path) -> bool:
    """Whether ``path`` is a binary STL shorter than the 84 + 50 n bytes its header's triangle count n needs."""
    if path.suffix.lower() != ".stl":
        return False
    with open(path, "rb") as f:
        head = f.read(84)
    if len(head) < 84 or head[:5].lower() == b"solid":  # too short for binary, or ASCII
        return len(head) < 84 and not head[:5].lower() == b"solid"
    return path.stat().st_size < 84 + 50 * int.from_bytes(head[80:84], "little")


def validate_mesh(mesh: trimesh.Trimesh, name: str = "mesh") -> trimesh.Trimesh:
    """Check that ``mesh`` has finite vertices and non-zero area; warn if not watertight."""
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise RedsdfError(f"mesh '{name}' is empty (no faces): export the object's surface, not just points or lines")
    if not np.isfinite(mesh.vertices).all():
        raise RedsdfError(f"mesh '{name}' has NaN or inf vertex coordinates: repair or re-export it")
    if mesh.area <= 1e-12 or np.ptp(mesh.vertices, axis=0).max() <= 1e-9:
        raise RedsdfError(f"mesh '{name}' is degenerate (zero surface area): its faces collapse to a point or line")
    size = float(np.ptp(mesh.vertices, axis=0).max())
    if not SIZE_RANGE_M[0] <= size <= SIZE_RANGE_M[1]:
        warnings.warn(f"mesh '{name}' is {size:.3g} m across: redsdf works in metres and its sampling defaults suit "
                      f"objects of {SIZE_RANGE_M[0] * 1000:g} mm to {SIZE_RANGE_M[1]:g} m; was it exported in other "
                      "units? (scale it, or set the sampling distances to match)", stacklevel=2)
    if not mesh.is_watertight:
        warnings.warn(f"mesh '{name}' is not watertight: signs still follow the generalized winding number, "
                      "which is correct for small holes and overlapping parts; check the eval plot for large openings",
                      stacklevel=2)
    return mesh


def mesh_hash(mesh: trimesh.Trimesh) -> str:
    """SHA-256 of the mesh's geometry, whatever the order of its vertices and faces.

    Vertices are rounded to whole micrometres (a float32 file keeps them to a tenth of one
    within ten metres) and sorted, faces renumbered onto them, each face
    turned to start at its smallest vertex (its orientation kept) and the faces sorted: the
    same triangles hash the same however a mesh library orders them, a moved vertex or a
    flipped face does not."""
    micrometres = np.round(np.asarray(mesh.vertices, dtype=np.float64) * 1e6).astype(np.int64)
    vertices, inverse = np.unique(micrometres, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[np.asarray(mesh.faces, dtype=np.int64)]
    turns = np.argmin(faces, axis=1)[:, None]
    faces = np.take_along_axis(faces, (turns + np.arange(3)) % 3, axis=1)
    faces = faces[np.lexsort(faces.T[::-1])]
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices).tobytes())
    h.update(np.ascontiguousarray(faces).tobytes())
    return h.hexdigest()
