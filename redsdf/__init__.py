"""redsdf: regularized deep signed distance fields as differentiable safety constraints."""

from redsdf._version import __version__
from redsdf.errors import RedsdfError
from redsdf.fields import Box, Capsule, DistanceField, Plane, Sphere

__all__ = ["__version__", "RedsdfError", "DistanceField", "Box", "Capsule", "Plane", "Sphere"]
