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

import math
import os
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
BUILTIN_FIELDS = ("table", "shelf", "panda", "human", "tiago")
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
                          f"`python -m benchmarks.pretrained --only {name}` (commands in {BUILTIN_DIR / 'README.md'})")
    return path


PLAIN = (str, int, float, bool, type(None))


def plain_problem(value: object, where: str = "metadata") -> str | None:
    """What keeps ``value`` from being plain data that a field file stores and JSON shows (nested
    dicts with str keys, lists, str, int, finite float, bool, None), or None if nothing does."""
    if isinstance(value, dict):
        for key, item in value.items():
            problem = (f"{where} has a non-string key {key!r}" if not isinstance(key, str)
                       else plain_problem(item, f"{where}[{key!r}]"))
            if problem:
                return problem
        return None
    if isinstance(value, (list, tuple)):
        return next(filter(None, (plain_problem(item, f"{where}[{i}]") for i, item in enumerate(value))), None)
    if not isinstance(value, PLAIN):
        return f"{where} is a {type(value).__name__}"
    if isinstance(value, float) and not math.isfinite(value):
        return f"{where} is {value}"
    return None


def nonfinite_weights(state_dict: dict) -> list[str]:
    """The names of the floating tensors of ``state_dict`` that hold NaN or inf."""
    return [k for k, v in state_dict.items() if v.is_floating_point() and not torch.isfinite(v).all()]


def save_field(field: DistanceField, path: str | Path, metadata: dict | None = None) -> None:
    """Write ``field`` and ``metadata`` to ``path`` atomically.

    ``metadata`` is plain data (see :func:`plain_problem`: what a weights-only load and JSON can
    read back); a field with NaN or inf weights is refused, so no broken field is ever written."""
    name = type(field).__name__
    if name not in FIELD_CLASSES or not hasattr(field, "config"):
        raise RedsdfError(f"cannot save a {name}: only {', '.join(FIELD_CLASSES)} fields are saveable")
    payload = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "class": name, "config": dict(field.config),
        "state_dict": {k: v.detach().cpu() for k, v in field.state_dict().items()},
        "metadata": {"library_version": __version__, "units": "m", **(metadata or {})},
    }
    problem = plain_problem(payload["metadata"])
    if problem:
        raise RedsdfError(f"cannot save metadata: {problem}: use str, int, finite float, bool, None, lists and "
                          "dicts with str keys")
    broken = nonfinite_weights(payload["state_dict"])
    if broken:
        raise RedsdfError(f"cannot save a field with NaN or inf weights ({', '.join(broken[:3])}): its training "
                          "diverged: retrain it with a lower learning rate")
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def read_field_file(path: str | Path, map_location=None) -> dict:
    """The payload of a field file (or ``"builtin:NAME"``), validated and in the current format
    version; raises :class:`RedsdfError` on any problem."""
    if isinstance(path, str) and path.startswith(BUILTIN_PREFIX):
        path = builtin_field_path(path[len(BUILTIN_PREFIX):])
    if not isinstance(path, (str, os.PathLike)):
        raise RedsdfError(f"a field file is named by a path or 'builtin:NAME', got a {type(path).__name__}")
    _check_map_location(map_location)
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
    if type(version) is not int or version not in (1, FORMAT_VERSION):
        raise RedsdfError(f"'{path}' has field format version {version!r}, this redsdf reads 1 and "
                          f"{FORMAT_VERSION}: upgrade redsdf")
    missing = [k for k, kind in (("class", str), ("config", dict), ("state_dict", dict), ("metadata", dict))
               if not isinstance(payload.get(k), kind)]
    if missing:
        raise RedsdfError(f"'{path}' is a damaged field file (no valid {', '.join(missing)}): retrain it or copy "
                          "it again")
    problem = plain_problem(payload["metadata"]) or plain_problem(payload["config"], "config")
    if problem or not all(isinstance(v, torch.Tensor) for v in payload["state_dict"].values()):
        raise RedsdfError(f"'{path}' is a damaged field file ({problem or 'state_dict holds non-tensors'}): "
                          "retrain it or copy it again")
    if version == 1:
        payload["class"], payload["config"] = upgrade_v1(payload.get("class"), payload["config"])
        payload["format_version"] = FORMAT_VERSION
    if payload.get("class") not in FIELD_CLASSES:
        raise RedsdfError(f"'{path}' holds an unknown field class {payload.get('class')!r}: upgrade redsdf")
    return payload


def _check_map_location(map_location: object) -> None:
    """Refuse a ``map_location`` device this machine lacks (dicts and callables pass to torch as given)."""
    if not isinstance(map_location, (str, torch.device)):
        return
    try:
        device = torch.device(map_location)
    except (RuntimeError, ValueError):
        raise RedsdfError(f"map_location {map_location!r} is not a device: use e.g. 'cpu' or 'cuda:0'") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RedsdfError(f"map_location {map_location!r} but torch sees no GPU on this machine: use 'cpu'")


def load_field(path: str | Path, map_location=None) -> DistanceField:
    """Load a field saved by :func:`save_field`, in eval mode, its metadata on ``.metadata``.

    ``"builtin:NAME"`` (table, shelf, panda, human, tiago) loads the pretrained field shipped in
    ``redsdf/assets/fields/NAME.pt``.
    """
    payload = read_field_file(path, map_location)
    try:
        field = FIELD_CLASSES[payload["class"]](**payload["config"])
    except (TypeError, ValueError, KeyError, IndexError, RuntimeError) as err:  # RedsdfError is a ValueError
        raise RedsdfError(f"'{path}': its stored config does not build a {payload['class']} "
                          f"({str(err).splitlines()[0] if str(err) else type(err).__name__}): retrain it") from None
    try:
        field.load_state_dict(payload["state_dict"])
    except RuntimeError:
        raise RedsdfError(f"'{path}': weights do not match the stored config (file damaged?): retrain it") from None
    broken = nonfinite_weights(payload["state_dict"])
    if broken:
        raise RedsdfError(f"'{path}' holds NaN or inf weights ({', '.join(broken[:3])}): the field is broken "
                          "(diverged training): retrain it")
    if map_location is not None:
        field = field.to(map_location)
    field.metadata = payload["metadata"]
    return field.eval()
