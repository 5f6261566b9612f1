"""Templates as TOML files: :func:`load_template`, :func:`save_template`, :func:`dumps_template`.

The schema (units as in the Python classes; every key of a class may be given, omitted keys
take the class's default)::

    initial = "approach"          # optional: the first phase's name (default: the first phase)
    k = 100.0                     # the progress weight of the shaped reward
    action_cost = 1.0             # diag(R_a): a number or n numbers
    force_cost = 0.0              # diag(R_f): a number or 3 numbers

    [[phases]]                    # one table per phase, in order
    name = "approach"
    mapping = { type = "translation", speed = 0.1 }          # translation | tilt_projection | linear
    transition = { distance = "xy", threshold = 0.005, to = "descend" }   # no `to`: the final phase

    [[phases.constraints]]        # the phase's active constraints, applied in order
    type = "fixed_orientation"    # tilt_bound | tilt_from_distance | cuboid | cone | fixed_orientation | keep_out

    [[phases.constraints]]
    type = "keep_out"
    field = "table"               # a name of the task's sct_fields
    margin = 0.02
    points = [[0.0, 0.0, 0.0]]

A mapping's ``dt`` is omitted for "the environment's". Errors name the offending field
(``phases[1].mapping.type: ...``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Mapping

import tomllib

from redsdf._atomic import atomic_path
from redsdf.errors import RedsdfError
from redsdf.sct.constraints import CONSTRAINTS
from redsdf.sct.mappings import MAPPINGS
from redsdf.sct.template import Phase, SharedControlTemplate, Transition

_TOP = ("initial", "k", "action_cost", "force_cost", "phases")
_PHASE = ("name", "mapping", "constraints", "transition")


def _table(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise RedsdfError(f"{path} must be a table, got {type(value).__name__}")
    return value


def _keys(table: Mapping[str, Any], allowed: tuple[str, ...], path: str) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise RedsdfError(f"{path}: unknown key {extra[0]!r}: expected one of {list(allowed)}")


def _construct(cls: type, kwargs: Mapping[str, Any], path: str) -> Any:
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise RedsdfError(f"{path}: {exc}") from None


def _typed(table: Any, registry: Mapping[str, type], path: str) -> Any:
    """A mapping or constraint from its table ``{type = ..., **fields}``."""
    table = _table(table, path)
    kind = table.get("type")
    if kind not in registry:
        raise RedsdfError(f"{path}.type: unknown {kind!r}: choose one of {sorted(registry)}")
    cls = registry[kind]
    kwargs = {k: v for k, v in table.items() if k != "type"}
    _keys(kwargs, tuple(f.name for f in dataclasses.fields(cls)), path)
    return _construct(cls, kwargs, path)


def template_from_dict(data: Mapping[str, Any]) -> SharedControlTemplate:
    """The template a parsed TOML document ``data`` describes (see the module docstring)."""
    data = _table(data, "template")
    _keys(data, _TOP, "template")
    phases = data.get("phases")
    if not isinstance(phases, list) or not phases:
        raise RedsdfError("phases: a template needs at least one [[phases]] table")
    built = []
    for i, raw in enumerate(phases):
        path = f"phases[{i}]"
        raw = _table(raw, path)
        _keys(raw, _PHASE, path)
        for key in ("name", "mapping", "transition"):
            if key not in raw:
                raise RedsdfError(f"{path}.{key} is missing")
        constraints = raw.get("constraints", [])
        if not isinstance(constraints, list):
            raise RedsdfError(f"{path}.constraints must be an array of tables")
        transition = _table(raw["transition"], f"{path}.transition")
        _keys(transition, tuple(f.name for f in dataclasses.fields(Transition)), f"{path}.transition")
        built.append(Phase(
            raw["name"], _typed(raw["mapping"], MAPPINGS, f"{path}.mapping"),
            tuple(_typed(c, CONSTRAINTS, f"{path}.constraints[{j}]") for j, c in enumerate(constraints)),
            _construct(Transition, transition, path)))
    return _construct(SharedControlTemplate, {**{k: v for k, v in data.items() if k != "phases"},
                                              "phases": tuple(built)}, "template")


def _fields(obj: Any, path: str) -> dict[str, Any]:
    """A dataclass's fields as TOML values: tuples become arrays, None values are left out."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        if not isinstance(value, (str, int, float, tuple)):
            raise RedsdfError(f"{path}.{f.name} is a {type(value).__name__}, which TOML cannot hold: use a name "
                              "instead (a distance of redsdf.sct.DISTANCES, a field of the task's sct_fields)")
        out[f.name] = value
    return out


def template_to_dict(template: SharedControlTemplate) -> dict[str, Any]:
    """The TOML document of ``template`` as a dict (inverse of :func:`template_from_dict`)."""
    phases = []
    for i, p in enumerate(template.phases):
        path = f"phases[{i}]"
        phases.append({
            "name": p.name,
            "mapping": {"type": p.mapping.kind, **_fields(p.mapping, f"{path}.mapping")},
            "transition": _fields(p.transition, f"{path}.transition"),
            "constraints": [{"type": c.kind, **_fields(c, f"{path}.constraints[{j}]")}
                            for j, c in enumerate(p.constraints)],
        })
    return {"initial": template.initial, "k": template.k, "action_cost": template.action_cost,
            "force_cost": template.force_cost, "phases": phases}


def _value(v: Any) -> str:
    """One TOML value: a string, number, array or inline table."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"


def dumps_template(template: SharedControlTemplate) -> str:
    """``template`` as TOML text in the schema of this module (:func:`load_template` reads it back equal)."""
    data = template_to_dict(template)
    lines = [f"{k} = {_value(data[k])}" for k in _TOP if k != "phases"]
    for phase in data["phases"]:
        lines += ["", "[[phases]]"] + [f"{k} = {_value(phase[k])}" for k in ("name", "mapping", "transition")]
        for c in phase["constraints"]:
            lines += ["", "[[phases.constraints]]"] + [f"{k} = {_value(x)}" for k, x in c.items()]
    return "\n".join(lines) + "\n"


def loads_template(text: str, source: str = "template") -> SharedControlTemplate:
    """The template of TOML ``text``; ``source`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RedsdfError(f"{source} is not valid TOML: {exc}") from None
    return template_from_dict(data)


def load_template(path: str | os.PathLike) -> SharedControlTemplate:
    """The template of the TOML file at ``path`` (schema in the module docstring)."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise RedsdfError(f"cannot read the template {os.fspath(path)!r}: {exc.strerror}") from None
    return loads_template(text, os.fspath(path))


def save_template(template: SharedControlTemplate, path: str | os.PathLike) -> None:
    """Write ``template`` to ``path`` as TOML (atomically)."""
    with atomic_path(path) as tmp:
        tmp.write_text(dumps_template(template), encoding="utf-8")
