"""Hyper-parameters of the learned ReDSDF fields, each declared once with its default and help.

Three small dataclasses travel together wherever a ReDSDF is built: the models take them,
:class:`redsdf.training.TrainConfig` inherits their fields, and ``redsdf train`` makes one
option per field from the ``help`` (and, where the flag is not the field's name, ``flag``) in
each field's metadata. A field file stores them as plain dicts (:func:`dataclasses.asdict`).

Lengths of the gate are in units of the field's length unit r (the bounding radius of a rigid
object, each link's box half-diagonal in a kinematic field).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, TypeVar

from redsdf._settings import check_settings, setting
from redsdf.errors import RedsdfError

Config = TypeVar("Config")


def as_config(cls: type[Config], value: Config | Mapping[str, Any] | None) -> Config:
    """``value`` as a ``cls``: itself, ``cls(**value)`` for a plain dict (as stored in a field
    file), or ``cls()`` for None; unknown keys are a :class:`RedsdfError`."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(value) - known)
    if unknown:
        raise RedsdfError(f"unknown {cls.__name__} settings {unknown}: use {', '.join(sorted(known))}")
    return cls(**value)


def pick(cls: type[Config], settings: Any) -> Config:
    """The ``cls`` made of the same-named attributes of ``settings`` (e.g. a TrainConfig's gate)."""
    return cls(**{f.name: getattr(settings, f.name) for f in fields(cls)})


@dataclass
class GateConfig:
    """The bounded gate σ = sigmoid(α (||x - x_c|| - ρ)) between the network and the far prior.

    α ≥ alpha_min and rho_min ≤ ρ ≤ rho_max whatever the network learns, so beyond rho_max the
    prior takes over at least as fast as sigmoid(alpha_min (||x - x_c|| / r - rho_max)); the
    network's input is pulled back onto the ball of radius input_clip, so f stays bounded and
    (1 - σ) f vanishes far away. rho_min > 0 keeps the network in charge out to rho_min radii.
    """

    alpha_init: float = setting(10.0, "initial gate sharpness α, per length unit r", above=0)
    alpha_min: float = setting(8.0, "lower bound of the gate sharpness α, per length unit r", minimum=0)
    rho_init: float = setting(1.3, "initial gate radius ρ, in length units r", above=0)
    rho_min: float = setting(0.0, "lower bound of the gate radius ρ, in length units r", minimum=0)
    rho_max: float | None = setting(1.6, "upper bound of the gate radius ρ, in length units r (None: unbounded)",
                                    above=0)
    input_clip: float = setting(2.0, "radius (length units r) of the ball the network's input is pulled onto",
                                 above=0)

    def __post_init__(self):
        check_settings(self)
        upper = math.inf if self.rho_max is None else self.rho_max
        if not 0 <= self.rho_min < self.rho_init < upper:
            raise RedsdfError(f"the gate radius needs 0 <= rho_min < rho_init < rho_max, got {self.rho_min}, "
                              f"{self.rho_init}, {self.rho_max}", params=("rho_min", "rho_init", "rho_max"))
        if not self.alpha_init > self.alpha_min >= 0:
            raise RedsdfError(f"the gate sharpness needs 0 <= alpha_min < alpha_init, got {self.alpha_min}, "
                              f"{self.alpha_init}", params=("alpha_min", "alpha_init"))


@dataclass
class EncodingConfig:
    """How the network sees a point: Fourier features and, for rigid fields, feature grids."""

    fourier_frequencies: int = setting(6, "octaves of Fourier features of the normalised point (0: none)",
                                       minimum=0, maximum=16)
    grid_levels: int = setting(0, "levels of multi-resolution feature grids (0: a plain MLP; rigid fields only)",
                               minimum=0, maximum=16)
    grid_max_resolution: int = setting(96, "cells along the longest side at the finest grid level", minimum=1)
    grid_features: int = setting(2, "values per grid vertex", minimum=1)

    def __post_init__(self):
        check_settings(self)


@dataclass
class NetworkConfig:
    """Sizes of the networks: a rigid field's trunk, and each link's network in a kinematic field."""

    hidden: int = setting(128, "width of a rigid field's trunk", minimum=1)
    layers: int = setting(4, "hidden layers of a rigid field's trunk", minimum=1)
    link_hidden: int = setting(32, "kinematic fields: width of each link's network", minimum=1)
    link_layers: int = setting(2, "kinematic fields: hidden layers of each link's network", minimum=1)

    def __post_init__(self):
        check_settings(self)
