"""Distance fields: the common protocol, analytic primitives, the exact mesh field and ReDSDF."""

from redsdf.fields.base import DistanceField, check_points
from redsdf.fields.precision import NativePrecision
from redsdf.fields.primitives import Box, Capsule, Plane, Sphere

__all__ = ["DistanceField", "check_points", "NativePrecision", "Box", "Capsule", "Plane", "Sphere"]
