"""Constraints ``k(s) < 0`` with batched Jacobians, control-affine dynamics and the ATACOM layer.

Example: a point robot (velocity control) that must stay 5 cm away from a sphere::

    dyn = ControlAffine.single_integrator(3)
    keep_out = sphere_obstacle((0.5, 0, 0), 0.2, lambda s: s[:, None], margin=0.05, groups=1, state_dim=3)
    both = ConstraintSet({"sphere": keep_out, "bounds": JointLimits([-1.0] * 3, [1.0] * 3)})
    atacom = ATACOM(both, dyn, contraction=10.0, slack={"sphere": Slack("exp", beta=5.0), "bounds": Slack()})
    u = atacom(s, a)                 # s, a: (B, 3); u: (B, 3), safe for any a
    u, info = atacom.control(s, a)   # plus diagnostics (ATACOMInfo)

Nothing here speaks gymnasium: the environment wrappers are in :mod:`redsdf.wrappers`.
"""

from redsdf.constraints.atacom import ATACOM, ATACOMInfo
from redsdf.constraints.base import Constraint, ConstraintSet, ConstraintValue
from redsdf.constraints.builders import (
    FunctionConstraint,
    JointLimits,
    box_obstacle,
    capsule_obstacle,
    plane_obstacle,
    sphere_obstacle,
)
from redsdf.constraints.dynamics import ControlAffine
from redsdf.constraints.field import FieldConstraint
from redsdf.constraints.slack import Slack

__all__ = [
    "ATACOM",
    "ATACOMInfo",
    "Constraint",
    "ConstraintSet",
    "ConstraintValue",
    "ControlAffine",
    "FieldConstraint",
    "FunctionConstraint",
    "JointLimits",
    "Slack",
    "box_obstacle",
    "capsule_obstacle",
    "plane_obstacle",
    "sphere_obstacle",
]
