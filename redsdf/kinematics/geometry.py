"""Per-link collision geometry read from a parsed URDF.

Each link's ``<collision>`` elements are used; a link with none falls back to its ``<visual>``
elements (the example-robot-data human ships visual meshes only). Boxes, cylinders and spheres
stay primitives (python-fcl uses them exactly); :meth:`Shape.to_trimesh` turns them into
meshes where a mesh is needed (sampling, signed-distance labels).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from redsdf.errors import RedsdfError

_CYLINDER_SECTIONS = 32
_SPHERE_SUBDIVISIONS = 3


@dataclass(frozen=True, eq=False)
class Shape:
    """One collision element of a link.

    ``kind`` is ``"box"`` (``size`` = full extents x, y, z in m), ``"cylinder"`` (``size`` =
    radius, length in m; axis along local z, centred), ``"sphere"`` (``size`` = radius,) or
    ``"mesh"`` (``mesh`` holds the scaled vertices in the element frame). ``origin`` (4, 4) is
    the element frame in the link frame.
    """

    kind: str
    origin: np.ndarray
    size: tuple[float, ...] = ()
    mesh: trimesh.Trimesh | None = None

    def to_trimesh(self) -> trimesh.Trimesh:
        """This element as a triangle mesh in the link frame (metres)."""
        if self.kind == "mesh":
            mesh = self.mesh.copy()
        elif self.kind == "box":
            mesh = trimesh.creation.box(extents=self.size)
        elif self.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=self.size[0], height=self.size[1], sections=_CYLINDER_SECTIONS)
        else:
            mesh = trimesh.creation.icosphere(subdivisions=_SPHERE_SUBDIVISIONS, radius=self.size[0])
        mesh.apply_transform(self.origin)
        return mesh


def _load_mesh(path: Path, link: str, urdf_path: Path, cache: dict[Path, trimesh.Trimesh]) -> trimesh.Trimesh:
    if path not in cache:
        if not path.is_file():
            raise RedsdfError(
                f"mesh file '{path}' of link '{link}' in '{urdf_path}' not found: install the model's meshes "
                "or fix the filename (package_dirs maps package:// names to folders)"
            )
        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as exc:  # trimesh raises many types for unreadable files
            raise RedsdfError(f"cannot read mesh '{path}' of link '{link}': {type(exc).__name__}: "
                              "replace the file") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise RedsdfError(f"mesh '{path}' of link '{link}' has no triangles: replace the file")
        cache[path] = mesh
    return cache[path]


def _shape(geometry, origin: np.ndarray | None, link: str, urdf_path: Path, resolve: Callable[[str], Path],
           cache: dict[Path, trimesh.Trimesh]) -> Shape:
    origin = np.eye(4) if origin is None else np.asarray(origin, dtype=np.float64)
    if geometry.box is not None:
        return Shape("box", origin, tuple(float(s) for s in geometry.box.size))
    if geometry.cylinder is not None:
        return Shape("cylinder", origin, (float(geometry.cylinder.radius), float(geometry.cylinder.length)))
    if geometry.sphere is not None:
        return Shape("sphere", origin, (float(geometry.sphere.radius),))
    if geometry.mesh is not None:
        mesh = _load_mesh(resolve(geometry.mesh.filename), link, urdf_path, cache).copy()
        if geometry.mesh.scale is not None:
            mesh.apply_scale(np.broadcast_to(np.asarray(geometry.mesh.scale, dtype=np.float64), (3,)))
        return Shape("mesh", origin, (), mesh)
    raise RedsdfError(f"link '{link}' in '{urdf_path}' has a geometry of unsupported type: use box, "
                      "cylinder, sphere or mesh")


def read_link_shapes(robot, urdf_path: Path, resolve: Callable[[str], Path]) -> dict[str, list[Shape]]:
    """Collision shapes of every link that has geometry, keyed by link name.

    Args:
        robot: a parsed ``yourdfpy.Robot``.
        urdf_path: the URDF file (for messages).
        resolve: maps a mesh URI to a file path (see :func:`urdf_assets.mesh_resolver`).
    """
    cache: dict[Path, trimesh.Trimesh] = {}
    shapes: dict[str, list[Shape]] = {}
    for link in robot.links:
        elements = link.collisions or link.visuals
        found = [_shape(e.geometry, e.origin, link.name, urdf_path, resolve, cache)
                 for e in elements if e.geometry is not None]
        if found:
            shapes[link.name] = found
    return shapes


def link_meshes(shapes: dict[str, list[Shape]]) -> dict[str, trimesh.Trimesh]:
    """Each link's shapes merged into one triangle mesh in the link frame."""
    return {name: trimesh.util.concatenate([s.to_trimesh() for s in parts]) for name, parts in shapes.items()}
