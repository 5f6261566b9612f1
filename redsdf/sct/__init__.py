"""Shared control templates (seed 002, Sect. 3-4): what to do with an object, as data (numpy, torch fields).

A :class:`SharedControlTemplate` is a finite state machine of :class:`Phase` objects. Each phase
has an input mapping ``map_q: Rⁿ → SE(3)`` (:class:`Translation`, :class:`TiltProjection`,
:class:`Linear`), active constraints ``project_q: SE(3) → SE(3)`` (:class:`TiltBound`,
:class:`TiltFromDistance`, :class:`Cuboid`, :class:`Cone`, :class:`FixedOrientation`,
:class:`KeepOut` of any of our distance fields) and a :class:`Transition` (a named distance
``d_t`` and the threshold below which the next phase starts). The template derives the paper's
sparse and SCT-shaped rewards (eq. 5-7) from ``d_t``. :func:`builtin_template` gives the
paper's ``"pour"`` and ``"insert"`` templates; :func:`load_template` reads a TOML file
(:mod:`redsdf.sct.io` has the schema). Poses are ``(4, 4)`` float64 (:mod:`redsdf.sct.se3`).
:class:`redsdf.wrappers.SCTWrapper` lets an agent act through a template on a gymnasium task.
"""

from redsdf.sct.builtin import builtin_template
from redsdf.sct.constraints import (
    ActiveConstraint,
    Cone,
    Cuboid,
    FixedOrientation,
    KeepOut,
    TiltBound,
    TiltFromDistance,
)
from redsdf.sct.io import dumps_template, load_template, loads_template, save_template
from redsdf.sct.mappings import InputMapping, Linear, TiltProjection, Translation
from redsdf.sct.template import DISTANCES, Phase, SharedControlTemplate, Transition

__all__ = ["ActiveConstraint", "Cone", "Cuboid", "DISTANCES", "FixedOrientation", "InputMapping", "KeepOut", "Linear",
           "Phase", "SharedControlTemplate", "TiltBound", "TiltFromDistance", "TiltProjection", "Transition",
           "Translation", "builtin_template", "dumps_template", "load_template", "loads_template", "save_template"]
