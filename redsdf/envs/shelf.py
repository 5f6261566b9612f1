"""``redsdf/Shelf-v0``: the Panda arm reaching into the compartments of ``builtin:shelf``.

World frame = the shelf's frame: the 0.8 m wide, 0.4 m deep, 1.2 m high shelf spans
x in [-0.4, 0.4], y in [-0.2, 0.2], with boards at z = 0-0.02, 0.59-0.61 and 1.18-1.2 m, so two
compartments 0.57 m high, open at y = -0.2 (and at the back). The robot stands in front at
(0, -0.65) with its base at z = 0.3, facing +y. Targets: one of the two compartments at random,
x in [-0.2, 0.2], y in [-0.12, 0.05] (up to 20 cm deep), z within 10 cm of the compartment's
middle height (0.305 or 0.895 m).
"""

from __future__ import annotations

import numpy as np

from redsdf.data.meshes import make_shelf, mesh_hash, shelf_parts
from redsdf.envs.arm import ArmReachEnv
from redsdf.envs.fields import FieldSpec, resolve_field

SHELF_BASE = np.array([[0, -1.0, 0, 0.0], [1.0, 0, 0, -0.65], [0, 0, 1.0, 0.3], [0, 0, 0, 1.0]])
COMPARTMENT_MIDDLES = (0.305, 0.895)


def checked_shelf_field(spec: FieldSpec):
    """The shelf field of ``spec`` (a field, a file or builtin:shelf), checked to be the shelf's."""
    return resolve_field(spec, "shelf_field", ("builtin:shelf",), (mesh_hash(make_shelf()),))


class ShelfEnv(ArmReachEnv):
    """Reach into the shelf; see the module docstring for the scene.

    Args:
        shelf_field: the shelf's field: a :class:`~redsdf.fields.DistanceField`, a field file
            or ``"builtin:shelf"`` (default).
        kwargs: :class:`~redsdf.envs.arm.ArmReachEnv` settings (margin, max_joint_velocity, ...).
    """

    def __init__(self, shelf_field: FieldSpec = "builtin:shelf", **kwargs):
        super().__init__(SHELF_BASE, checked_shelf_field(shelf_field), make_shelf(), "shelf", shelf_parts(), **kwargs)

    def sample_target(self) -> np.ndarray:
        middle = COMPARTMENT_MIDDLES[int(self.np_random.integers(2))]
        return self.np_random.uniform([-0.2, -0.12, middle - 0.1], [0.2, 0.05, middle + 0.1])
