"""redsdf: regularized deep signed distance fields as differentiable safety constraints.

The public names load on first use (PEP 562 ``__getattr__``): ``import redsdf`` and the command
line start without importing torch, so a Ctrl-C while torch loads reaches the CLI's handler
(one line, exit 130) instead of a traceback. Subpackages (``redsdf.fields``, ...) load the same way.
"""

from __future__ import annotations

import importlib
import importlib.util

from redsdf._version import __version__
from redsdf.errors import RedsdfError

#: each public name and the module it comes from
_EXPORTS = {
    **{name: "redsdf.fields" for name in ("Box", "Capsule", "DistanceField", "EncodingConfig", "GateConfig",
                                          "KinematicReDSDF", "NetworkConfig", "Plane", "ReDSDF", "Sphere")},
    "DeepSDF": "redsdf.fields.baselines", "ECoMaNN": "redsdf.fields.baselines",
    "load_field": "redsdf.fields.io", "save_field": "redsdf.fields.io",
}

__all__ = ["__version__", "RedsdfError", "DistanceField", "ReDSDF", "KinematicReDSDF", "GateConfig", "EncodingConfig",
           "NetworkConfig", "DeepSDF", "ECoMaNN", "load_field", "save_field", "Box", "Capsule", "Plane", "Sphere"]


def __getattr__(name: str) -> object:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module 'redsdf' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(__all__) | set(globals()))
