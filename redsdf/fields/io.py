"""Saving and loading fields: one file with the state dict, a plain config and metadata.

The file is a dict ``{"format": "redsdf-field", "format_version", "class", "config",
"state_dict", "metadata"}`` written with ``torch.save`` and read back with
``torch.load(weights_only=True)``: no pickled modules, nothing executes on load. ``config`` is
the field's ``config`` property, the keyword arguments of its class.

Format versions:
    2  ReDSDF and KinematicReDSDF configs hold the hyper-parameters as three plain dicts,
       ``network``, ``encoding`` and ``gate`` (:mod:`redsdf.fields.config`).
    1  one flat config for both ReDSDFs (``hidden``, ``layers``, ``fourier_frequencies``,
       ``alpha_min``, ...; ``kinematics`` not None for a per-link field). Read by
       :func:`upgrade_v1`, which maps it onto version 2; the state dict is the same.
"""

from __future__ import annotations

import pickle
from dataclasses import fields
from pathlib import Path

import torch

from redsdf._atomic import atomic_path
from redsdf._version import __version__
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.baselines import DeepSDF, ECoMaNN
from redsdf.fields.config import EncodingConfig, GateConfig
from redsdf.fields.kinematic import KinematicReDSDF
from redsdf.fields.redsdf import ReDSDF

FORMAT = "redsdf-field"
FORMAT_VERSION = 2
#: field classes that can be saved; each has a ``config`` dict that its constructor accepts
FIELD_CLASSES: dict[str, type[DistanceField]] = {"ReDSDF": ReDSDF, "KinematicReDSDF": KinematicReDSDF,
                                                 "DeepSDF": DeepSDF, "ECoMaNN": ECoMaNN}
#: what the version-1 ReDSDF constructor used for a config key its file does not hold
V1_DEFAULTS = {"q_dim": 0, "hidden": 128, "layers": 4, "fourier_frequencies": 6, "far_field": "box",
               "rho_init": 1.3, "alpha_init": 10.0, "alpha_min": 8.0, "rho_min": 0.0, "rho_max": 1.6,
               "input_clip": 2.0, "grid_levels": 0, "grid_max_resolution": 128, "grid_features": 4,
               "box_center": None, "box_half_extents": None, "box_rotation": None, "grid_bounds": None,
               "kinematics": None}


def upgrade_v1(class_name: str, config: dict) -> tuple[str, dict]:
    """The class name and config of a version-1 file in version 2 (see the module docstring).

    A version-1 "ReDSDF" with ``kinematics`` becomes a KinematicReDSDF whose link networks are
    the old ``hidden`` x ``layers``; without, a rigid ReDSDF. Baseline configs are unchanged."""
    if class_name != "ReDSDF":
        return class_name, config
    flat = {**V1_DEFAULTS, **config}
    gate = {f.name: flat[f.name] for f in fields(GateConfig)}
    encoding = {f.name: flat[f.name] for f in fields(EncodingConfig)}
    common = {"centre": flat["centre"], "bounding_radius": flat["bounding_radius"], "q_dim": flat["q_dim"]}
    if flat["kinematics"] is not None:
        return "KinematicReDSDF", {**common, "kinematics": flat["kinematics"], "encoding": encoding, "gate": gate,
                                   "network": {"link_hidden": flat["hidden"], "link_layers": flat["layers"]}}
    rigid = {k: flat[k] for k in ("box_center", "box_half_extents", "box_rotation", "far_field", "grid_bounds")}
    return "ReDSDF", {**common, **rigid, "encoding": encoding, "gate": gate,
                      "network": {"hidden": flat["hidden"], "layers": flat["layers"]}}
#: pretrained fields shipped as package data, loaded as ``load_field("builtin:NAME")``
BUILTIN_FIELDS = ("table", "shelf", "panda", "human")
BUILTIN_PREFIX = "builtin:"
BUILTIN_DIR = Path(__file__).resolve().parent.parent / "assets" / "fields"


def builtin_field_path(name: str) -> Path:
    """The file of the pretrained field ``builtin:NAME``; raises if it is unknown or not made yet."""
    if name not in BUILTIN_FIELDS:
        raise RedsdfError(f"unknown pretrained field '{BUILTIN_PREFIX}{name}': choose one of "
                          f"{', '.join(BUILTIN_PREFIX + n for n in BUILTIN_FIELDS)}")
    path = BUILTIN_DIR / f"{name}.pt"
    if not path.is_file():
        raise RedsdfError(f"pretrained field '{BUILTIN_PREFIX}{name}' is missing ({path} not found): make it with "
                          f"`python benchmarks/pretrained.py --only {name}` (commands in {BUILTIN_DIR / 'README.md'})")
    return path


def save_field(field: DistanceField, path: str | Path, metadata: dict | None = None) -> None:
    """Write ``field`` and ``metadata`` (plain dict of str/number/list values) to ``path`` atomically."""
    name = type(field).__name__
    if name not in FIELD_CLASSES or not hasattr(field, "config"):
        raise RedsdfError(f"cannot save a {name}: only {', '.join(FIELD_CLASSES)} fields are saveable")
    payload = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "class": name, "config": dict(field.config),
        "state_dict": {k: v.detach().cpu() for k, v in field.state_dict().items()},
        "metadata": {"library_version": __version__, "units": "m", **(metadata or {})},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def read_field_file(path: str | Path, map_location=None) -> dict:
    """The payload of a field file (or ``"builtin:NAME"``), validated and in the current format
    version; raises :class:`RedsdfError` on any problem."""
    if isinstance(path, str) and path.startswith(BUILTIN_PREFIX):
        path = builtin_field_path(path[len(BUILTIN_PREFIX):])
    path = Path(path)
    if not path.is_file():
        raise RedsdfError(f"field file '{path}' not found: train one with `redsdf train DATA.h5 -o {path}`")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, OSError, ValueError, AttributeError, IndexError) as err:
        raise RedsdfError(f"'{path}' is not a readable field file (truncated, or written by another program: "
                          f"{type(err).__name__}): retrain it or copy it again") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise RedsdfError(f"'{path}' is a torch file but not a redsdf field: load it with the program that wrote it")
    version = payload.get("format_version")
    if version not in (1, FORMAT_VERSION):
        raise RedsdfError(f"'{path}' has field format version {version!r}, this redsdf reads 1 and "
                          f"{FORMAT_VERSION}: upgrade redsdf")
    if version == 1:
        payload["class"], payload["config"] = upgrade_v1(payload.get("class"), payload["config"])
        payload["format_version"] = FORMAT_VERSION
    if payload.get("class") not in FIELD_CLASSES:
        raise RedsdfError(f"'{path}' holds an unknown field class {payload.get('class')!r}: upgrade redsdf")
    return payload


def load_field(path: str | Path, map_location=None) -> DistanceField:
    """Load a field saved by :func:`save_field`, in eval mode, its metadata on ``.metadata``.

    ``"builtin:NAME"`` (table, shelf, panda, human) loads the pretrained field shipped in
    ``redsdf/assets/fields/NAME.pt``.
    """
    payload = read_field_file(path, map_location)
    field = FIELD_CLASSES[payload["class"]](**payload["config"])
    try:
        field.load_state_dict(payload["state_dict"])
    except RuntimeError:
        raise RedsdfError(f"'{path}': weights do not match the stored config (file damaged?): retrain it") from None
    if map_location is not None:
        field = field.to(map_location)
    field.metadata = payload["metadata"]
    return field.eval()
