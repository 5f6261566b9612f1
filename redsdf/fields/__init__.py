"""Distance fields: the common protocol, analytic primitives and their unions, the exact mesh field and ReDSDF."""

from redsdf.fields.base import DistanceField, check_points
from redsdf.fields.precision import NativePrecision
from redsdf.fields.primitives import Box, Capsule, Plane, Sphere
from redsdf.fields.union import FieldUnion

__all__ = ["DistanceField", "check_points", "NativePrecision", "Box", "Capsule", "Plane", "Sphere", "FieldUnion"]
