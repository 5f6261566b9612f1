"""redsdf: regularized deep signed distance fields as differentiable safety constraints."""

from redsdf._version import __version__
from redsdf.errors import RedsdfError
from redsdf.fields import (
                           Box,
                           Capsule,
                           DistanceField,
                           EncodingConfig,
                           GateConfig,
                           KinematicReDSDF,
                           NetworkConfig,
                           Plane,
                           ReDSDF,
                           Sphere,
)
from redsdf.fields.baselines import DeepSDF, ECoMaNN
from redsdf.fields.io import load_field, save_field

__all__ = ["__version__", "RedsdfError", "DistanceField", "ReDSDF", "KinematicReDSDF", "GateConfig", "EncodingConfig",
           "NetworkConfig", "DeepSDF", "ECoMaNN", "load_field", "save_field", "Box", "Capsule", "Plane", "Sphere"]
