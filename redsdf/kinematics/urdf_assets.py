"""Finding robot model files: the named models and ``package://`` mesh URIs.

The named models come from optional wheels that are located at run time, never copied into
this repository:

- ``example-robot-data`` (pip extra ``redsdf[robots]``): Panda, TIAGo and the meshed 36-joint
  human (BSD-2-Clause). Its data lives under ``<site-packages>/cmeel.prefix/share/``.
- ``pybullet`` (pip extra ``redsdf[pybullet]``): KUKA iiwa from ``pybullet_data``.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from redsdf.errors import RedsdfError

_ERD_DIST = "example-robot-data"
_ERD_SHARE = "cmeel.prefix/share/example-robot-data"

# Rotation about x by +90 degrees: the human model is y-up, x-forward; this makes it z-up with
# its left side on +y (ROS convention), and the translation puts the soles on z = 0.
_HUMAN_BASE = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 1.056], [0.0, 0.0, 0.0, 1.0]]
)

_PANDA_READY = {
    "panda_joint1": 0.0,
    "panda_joint2": -0.785398,
    "panda_joint3": 0.0,
    "panda_joint4": -2.35619,
    "panda_joint5": 0.0,
    "panda_joint6": 1.5707,
    "panda_joint7": 0.785398,
    "panda_finger_joint1": 0.02,
}


@dataclass(frozen=True)
class ModelSpec:
    """Where a named model's URDF lives and how :func:`load_robot` configures it."""

    source: str  # "example-robot-data" or "pybullet"
    relpath: str  # URDF path inside the source's data folder
    fixed_joints: Mapping[str, float] = field(default_factory=dict)
    base_pose: np.ndarray | None = None
    home: Mapping[str, float] = field(default_factory=dict)
    allowed_pairs: tuple[tuple[str, str], ...] = ()


MODELS: dict[str, ModelSpec] = {
    "panda": ModelSpec("example-robot-data", "robots/panda_description/urdf/panda.urdf", home=_PANDA_READY),
    "panda_arm": ModelSpec(
        "example-robot-data",
        "robots/panda_description/urdf/panda.urdf",
        fixed_joints={"panda_finger_joint1": 0.04},
        home={k: v for k, v in _PANDA_READY.items() if k != "panda_finger_joint1"},
    ),
    "tiago": ModelSpec("example-robot-data", "robots/tiago_description/robots/tiago.urdf"),
    # The thorax and pelvis meshes touch through the abdomen as soon as the lumbar spine flexes.
    "human": ModelSpec("example-robot-data", "robots/human_description/robots/human.urdf", base_pose=_HUMAN_BASE,
                       allowed_pairs=(("middle_pelvis", "middle_thorax"),)),
    "iiwa": ModelSpec("pybullet", "kuka_iiwa/model.urdf"),
}

_EXTRAS = {"example-robot-data": "robots", "pybullet": "pybullet"}


def _missing(source: str, name: str) -> RedsdfError:
    return RedsdfError(
        f"robot model '{name}' needs the '{source}' package: install it with pip install 'redsdf[{_EXTRAS[source]}]'"
    )


def source_dir(source: str, name: str) -> Path:
    """The installed data folder of ``source``; raises naming the pip extra if it is missing."""
    if source == "example-robot-data":
        try:
            dist = importlib.metadata.distribution(_ERD_DIST)
        except importlib.metadata.PackageNotFoundError:
            raise _missing(source, name) from None
        folder = Path(str(dist.locate_file(_ERD_SHARE)))
    else:
        spec = importlib.util.find_spec("pybullet_data")
        if spec is None or not spec.submodule_search_locations:
            raise _missing(source, name)
        folder = Path(list(spec.submodule_search_locations)[0])
    if not folder.is_dir():
        raise _missing(source, name)
    return folder


def model_urdf(name: str) -> tuple[Path, ModelSpec]:
    """Path of the named model's URDF and its spec; unknown names list the valid ones."""
    if name not in MODELS:
        raise RedsdfError(f"unknown robot model '{name}': use one of {', '.join(sorted(MODELS))}, or "
                          "Robot.from_urdf(path)")
    spec = MODELS[name]
    path = source_dir(spec.source, name) / spec.relpath
    if not path.is_file():
        raise RedsdfError(
            f"robot model '{name}': '{path}' is missing from the installed '{spec.source}': "
            f"reinstall it with pip install --force-reinstall 'redsdf[{_EXTRAS[spec.source]}]'"
        )
    return path, spec


def _find_package(package: str, urdf_dir: Path) -> Path | None:
    """Nearest ancestor of ``urdf_dir`` that is named ``package`` or holds a ``package`` folder."""
    for folder in (urdf_dir, *urdf_dir.parents):
        if folder.name == package:
            return folder
        if (folder / package).is_dir():
            return folder / package
    return None


def mesh_resolver(urdf_path: Path, package_dirs: Mapping[str, str | Path] | None = None) -> Callable[[str], Path]:
    """A function mapping a URDF mesh URI to a file path.

    ``package://PKG/rest`` resolves to ``package_dirs[PKG]/rest`` when given, else to the nearest
    ancestor folder of the URDF named ``PKG`` (or holding a ``PKG`` folder), which covers ROS
    workspaces and the ``example-robot-data`` layout. ``file://`` and relative paths resolve
    against the URDF's folder. The returned path may not exist; callers check.
    """
    urdf_dir = urdf_path.resolve().parent
    explicit = {k: Path(v) for k, v in (package_dirs or {}).items()}

    def resolve(uri: str) -> Path:
        if uri.startswith("package://"):
            package, _, rest = uri[len("package://") :].partition("/")
            root = explicit.get(package) or _find_package(package, urdf_dir)
            if root is None:
                raise RedsdfError(
                    f"mesh '{uri}' in '{urdf_path}': package '{package}' not found above the URDF: "
                    f"pass package_dirs={{'{package}': '/path/to/{package}'}}"
                )
            return root / rest
        if uri.startswith("file://"):
            uri = uri[len("file://") :]
        return urdf_dir / uri

    return resolve
