"""Saving and loading fields: one file with the state dict, a plain config and metadata.

The file is a dict ``{"format": "redsdf-field", "format_version", "class", "config",
"state_dict", "metadata"}`` written with ``torch.save`` and read back with
``torch.load(weights_only=True)``: no pickled modules, nothing executes on load.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import torch

from redsdf._atomic import atomic_path
from redsdf._version import __version__
from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.baselines import DeepSDF, ECoMaNN
from redsdf.fields.redsdf import ReDSDF

FORMAT = "redsdf-field"
FORMAT_VERSION = 1
#: field classes that can be saved; each has a ``config`` dict that its constructor accepts
FIELD_CLASSES: dict[str, type[DistanceField]] = {"ReDSDF": ReDSDF, "DeepSDF": DeepSDF, "ECoMaNN": ECoMaNN}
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
    """The raw payload of a field file (or ``"builtin:NAME"``), validated; raises
    :class:`RedsdfError` on any problem."""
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
