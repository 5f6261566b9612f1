"""Distance fields: the common protocol, analytic primitives and their unions, the rigid and the
kinematic ReDSDF and their hyper-parameters."""

from redsdf.fields.base import DistanceField, check_points
from redsdf.fields.config import EncodingConfig, GateConfig, NetworkConfig
from redsdf.fields.kinematic import KinematicReDSDF
from redsdf.fields.precision import NativePrecision
from redsdf.fields.primitives import Box, Capsule, Plane, Sphere
from redsdf.fields.redsdf import ReDSDF
from redsdf.fields.union import FieldUnion

__all__ = ["DistanceField", "check_points", "NativePrecision", "Box", "Capsule", "Plane", "Sphere", "FieldUnion",
           "ReDSDF", "KinematicReDSDF", "GateConfig", "EncodingConfig", "NetworkConfig"]
