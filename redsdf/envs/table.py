"""``redsdf/Table-v0``: the Panda arm reaching random targets just above ``builtin:table``.

World frame = the table's frame: floor z = 0, the 1.2 x 0.8 m top spans x in [-0.6, 0.6],
y in [-0.4, 0.4], its upper face at z = 0.75. The robot stands beside the short edge at
x = -0.75 on a pedestal as high as the table (base at z = 0.75, facing +x), so its base link is
7.8 cm from the table's edge. Targets are uniform in x in [-0.45, 0.15], y in [-0.3, 0.3],
z in [0.80, 1.00]: 5-25 cm above the top, 0.3-0.9 m in front of the base.
"""

from __future__ import annotations

import numpy as np

from redsdf.data.meshes import make_table, mesh_hash, table_parts
from redsdf.envs.arm import ArmReachEnv
from redsdf.envs.fields import FieldSpec, resolve_field

TABLE_BASE = np.array([[1.0, 0, 0, -0.75], [0, 1.0, 0, 0.0], [0, 0, 1.0, 0.75], [0, 0, 0, 1.0]])
TARGET_LOW, TARGET_HIGH = np.array([-0.45, -0.3, 0.80]), np.array([0.15, 0.3, 1.00])


def checked_table_field(spec: FieldSpec):
    """The table field of ``spec`` (a field, a file or builtin:table), checked to be the table's."""
    return resolve_field(spec, "table_field", ("builtin:table",), (mesh_hash(make_table()),))


class TableEnv(ArmReachEnv):
    """Reach targets above the table; see the module docstring for the scene.

    Args:
        table_field: the table's field: a :class:`~redsdf.fields.DistanceField`, a field file
            or ``"builtin:table"`` (default).
        kwargs: :class:`~redsdf.envs.arm.ArmReachEnv` settings (margin, max_joint_velocity, ...).
    """

    def __init__(self, table_field: FieldSpec = "builtin:table", **kwargs):
        super().__init__(TABLE_BASE, checked_table_field(table_field), make_table(), "table", table_parts(), **kwargs)

    def sample_target(self) -> np.ndarray:
        return self.np_random.uniform(TARGET_LOW, TARGET_HIGH)
