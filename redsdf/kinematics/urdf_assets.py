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
from redsdf.kinematics.chain import Coupling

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


def _hey5_couplings() -> dict[str, Coupling]:
    """The Hey5 hand's underactuation: three motors (the URDF's ``hand_thumb_joint``,
    ``hand_index_joint`` and ``hand_mrl_joint``, whose links are 1 mm spheres) drive every
    abduction and flexion joint of their fingers.

    The numbers are the URDF's ``tiago_transmissions/Hey5Reducer`` transmissions, read as
    ``joint = clip(mechanicalReduction * (motor - deadBandUpper), saturationLower,
    saturationUpper)``: a finger first abducts (its abduction saturates), then, past the dead
    band, all its phalanges flex together at one rate. The URDF has no ``<mimic>`` tags, and
    its Gazebo ``underactuated_finger`` plugins (used only in simulation) give other factors.
    """
    fingers = (  # finger, motor, abduction (reduction, saturation), flexion (reduction, dead band), phalanges
        ("thumb", "hand_thumb_joint", (0.654498469498, 0.0, 1.57079632679), (0.162993578547, 2.0), 2),
        ("index", "hand_index_joint", (0.49866550057, 0.0, 0.523598775598), (0.102888610798, 0.7), 3),
        ("middle", "hand_mrl_joint", (1.0, 0.0, 0.0), (0.0679245283019, 0.0), 3),
        ("ring", "hand_mrl_joint", (-0.232710566933, -0.261799387799, 0.0), (0.0739176962651, 0.75), 3),
        ("little", "hand_mrl_joint", (-0.465421133865, -0.523598775598, 0.0), (0.0739176962651, 0.75), 3),
    )
    couplings = {}
    for finger, motor, (abd, abd_lower, abd_upper), (flex, dead_band), phalanges in fingers:
        couplings[f"hand_{finger}_abd_joint"] = Coupling(motor, abd, lower=abd_lower, upper=abd_upper)
        for i in range(1, phalanges + 1):
            for kind in ("virtual", "flex"):
                couplings[f"hand_{finger}_{kind}_{i}_joint"] = Coupling(motor, flex, dead_band, lower=0.0)
    return couplings


@dataclass(frozen=True)
class ModelSpec:
    """Where a named model's URDF lives and how :func:`load_robot` configures it."""

    source: str  # "example-robot-data" or "pybullet"
    relpath: str  # URDF path inside the source's data folder
    fixed_joints: Mapping[str, float] = field(default_factory=dict)
    base_pose: np.ndarray | None = None
    home: Mapping[str, float] = field(default_factory=dict)
    allowed_pairs: tuple[tuple[str, str], ...] = ()
    coupled_joints: Mapping[str, Coupling] = field(default_factory=dict)


MODELS: dict[str, ModelSpec] = {
    "panda": ModelSpec("example-robot-data", "robots/panda_description/urdf/panda.urdf", home=_PANDA_READY),
    "panda_arm": ModelSpec(
        "example-robot-data",
        "robots/panda_description/urdf/panda.urdf",
        fixed_joints={"panda_finger_joint1": 0.04},
        home={k: v for k, v in _PANDA_READY.items() if k != "panda_finger_joint1"},
    ),
    # The wheels spin about their own axles (their cylinders look the same at any angle) and
    # stay at 0; torso lift, head, arm and the hand's three motors are sampled, the fingers
    # follow their motors. The allowed pairs touch when one motor alone closes its finger(s)
    # with everything else at home (thumb abductor / first phalanx from motor 3.4 rad, palm /
    # thumb tip from 6.2, palm / index from 5.7, palm / little from 1.8, palm / ring from 7.8):
    # the collision meshes of a closing finger and its own palm overlap by construction.
    "tiago": ModelSpec("example-robot-data", "robots/tiago_description/robots/tiago.urdf",
                       fixed_joints={"wheel_right_joint": 0.0, "wheel_left_joint": 0.0},
                       coupled_joints=_hey5_couplings(),
                       allowed_pairs=(("hand_thumb_abd_link", "hand_thumb_flex_1_link"),
                                      ("hand_palm_link", "hand_thumb_flex_2_link"),
                                      ("hand_palm_link", "hand_index_flex_1_link"),
                                      ("hand_palm_link", "hand_little_flex_1_link"),
                                      ("hand_palm_link", "hand_ring_flex_1_link"))),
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
