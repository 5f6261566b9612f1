"""Settings dataclasses' fields, declared once with their help and bounds, and the one check of their values.

Every settings dataclass (the field hyper-parameters, the training run, the loss weights, the
dataset sampling) declares its fields with :func:`setting` and calls :func:`check_settings` in
``__post_init__``: the Python API and the command line (whose options are built from the same
fields) refuse the same values with the same one-line :class:`~redsdf.errors.RedsdfError`.
No torch import: the sampling settings and the CLI's parser use it.
"""

from __future__ import annotations

import math
import typing
from dataclasses import field, fields
from typing import Any

from redsdf.errors import RedsdfError

#: the bounds a number setting may declare in its metadata, and how a message states each
BOUNDS = {"minimum": ">=", "above": ">", "maximum": "<=", "below": "<"}


def setting(default: Any, help: str, **metadata: Any) -> Any:
    """A dataclass field with ``default`` and its command-line ``help`` (plus e.g. ``flag``, ``choices``,
    and for a number the bounds of :data:`BOUNDS`: ``minimum=1``, ``above=0``, ...), checked by
    :func:`check_settings`."""
    return field(default=default, metadata={"help": help, **metadata})


def check_settings(settings: Any) -> None:
    """Raise :class:`RedsdfError` for a number setting of the dataclass ``settings`` that is not a
    finite number of its declared type (an ``int`` setting takes whole numbers only) or breaks a
    bound declared in its metadata (:data:`BOUNDS`). None passes where the type allows it, and a
    string where the type is ``str | int``. Called by each settings dataclass's ``__post_init__``,
    so the API and the command line refuse the same values."""
    hints = typing.get_type_hints(type(settings))
    for f in fields(settings):
        hint, value = hints[f.name], getattr(settings, f.name)
        kinds = set(typing.get_args(hint)) if typing.get_args(hint) else {hint}
        if not kinds & {int, float} or (value is None and type(None) in kinds) or (str in kinds and
                                                                                  isinstance(value, str)):
            continue
        whole = float not in kinds
        bounds = [(op, f.metadata[key]) for key, op in BOUNDS.items() if key in f.metadata]
        wanted = " ".join(["a whole number" if whole else "a finite number",
                           " and ".join(f"{op} {bound}" for op, bound in bounds)]).strip()
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or (whole and value != int(value)) or not all(
                _holds(value, op, bound) for op, bound in bounds):
            raise RedsdfError(f"{f.name} must be {wanted}, got {value!r}", params=(f.name,))
        if whole:
            object.__setattr__(settings, f.name, int(value))


def _holds(value: float, op: str, bound: float) -> bool:
    return {">=": value >= bound, ">": value > bound, "<=": value <= bound, "<": value < bound}[op]
