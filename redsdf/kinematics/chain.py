"""The kinematic tree of a parsed URDF as a pytorch-kinematics chain.

The chain is built directly from yourdfpy's parsed model (one parser, float64 joint origins),
so FK and the URDF's link poses agree to float precision. The user-facing configuration ``q``
(Q,) holds the actuated joints only: mimic joints follow their leader (``multiplier * q +
offset``), and joints frozen at a value (``fixed_joints``, plus the mimics of frozen joints)
become fixed joints of the chain, so they cost nothing in FK. A constant affine map
``q_chain = q @ select.T + offset`` expands ``q`` to the chain's joint vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import torch

from redsdf.errors import RedsdfError

_TYPES = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic", "fixed": "fixed"}


def _root_link(robot, urdf_name: str) -> str:
    children = {j.child for j in robot.joints}
    roots = [link.name for link in robot.links if link.name not in children]
    if len(roots) != 1:
        raise RedsdfError(f"URDF '{urdf_name}' must form one tree but has {len(roots)} root links: "
                          "connect or remove them")
    return roots[0]


def _joint_motion(joint, value: float) -> np.ndarray:
    """(4, 4) motion of a revolute or prismatic joint at ``value`` (rad or m), in its own frame."""
    axis = np.array([1.0, 0.0, 0.0] if joint.axis is None else joint.axis, dtype=np.float64)
    axis /= np.linalg.norm(axis)
    motion = np.eye(4)
    if _TYPES[joint.type] == "prismatic":
        motion[:3, 3] = value * axis
    else:
        skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        motion[:3, :3] = np.eye(3) + math.sin(value) * skew + (1.0 - math.cos(value)) * skew @ skew
    return motion


def frozen_values(robot, fixed_joints: Mapping[str, float], urdf_name: str) -> dict[str, float]:
    """Values of the frozen joints: ``fixed_joints`` plus mimic joints whose leader is frozen."""
    joints = {j.name: j for j in robot.joints}
    unknown = sorted(n for n in fixed_joints if n not in joints or joints[n].type == "fixed")
    if unknown:
        raise RedsdfError(f"fixed_joints names {unknown} that are not movable joints of '{urdf_name}': "
                          "use names from the URDF")
    frozen = {n: float(v) for n, v in fixed_joints.items()}
    for joint in robot.joints:
        mimic = joint.mimic
        if mimic is not None and joint.name not in frozen and mimic.joint in frozen:
            multiplier = 1.0 if mimic.multiplier is None else float(mimic.multiplier)
            offset = 0.0 if mimic.offset is None else float(mimic.offset)
            frozen[joint.name] = multiplier * frozen[mimic.joint] + offset
    return frozen


def build_pk_chain(robot, frozen: Mapping[str, float], urdf_name: str, dtype: torch.dtype, device: torch.device):
    """A ``pytorch_kinematics.Chain`` for a parsed ``yourdfpy.Robot`` in ``dtype`` on ``device``;
    the ``frozen`` joints (name -> value) become fixed joints."""
    import pytorch_kinematics as pk
    from pytorch_kinematics.transforms import Transform3d

    def offset(matrix: np.ndarray) -> Transform3d:
        tensor = torch.as_tensor(matrix, dtype=dtype, device=device).unsqueeze(0)
        return Transform3d(matrix=tensor, dtype=dtype, device=device)

    by_parent: dict[str, list] = {}
    for joint in robot.joints:
        if joint.type not in _TYPES:
            raise RedsdfError(f"joint '{joint.name}' in '{urdf_name}' has type '{joint.type}': only "
                              "revolute, continuous, prismatic and fixed are supported")
        by_parent.setdefault(joint.parent, []).append(joint)

    def frame(link_name: str, joint=None):
        if joint is None:
            pk_joint = pk.Joint(dtype=dtype, device=device)
        else:
            origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=np.float64)
            if joint.name in frozen:
                pk_joint = pk.Joint(joint.name, offset=offset(origin @ _joint_motion(joint, frozen[joint.name])),
                                    joint_type="fixed", dtype=dtype, device=device)
            else:
                axis = (1.0, 0.0, 0.0) if joint.axis is None else tuple(float(a) for a in joint.axis)
                pk_joint = pk.Joint(joint.name, offset=offset(origin), joint_type=_TYPES[joint.type], axis=axis,
                                    dtype=dtype, device=device)
        node = pk.Frame(link_name, link=pk.Link(link_name), joint=pk_joint)
        for child in by_parent.get(link_name, []):
            node.add_child(frame(child.child, child))
        return node

    return pk.Chain(frame(_root_link(robot, urdf_name)), dtype=dtype, device=device)


@dataclass(frozen=True)
class Coupling:
    """An actuated joint that a real mechanism drives from another one, its leader (e.g. an
    underactuated finger: one motor flexes every phalanx).

    The follower's value is ``clip(multiplier * (q[leader] - dead_band), lower, upper)``, also
    clipped into the follower's own limits: a piecewise-linear transmission with a dead band
    (the follower stays at ``lower`` until the leader passes ``dead_band``, for ``multiplier > 0``)
    and saturation, which a URDF ``<mimic>`` (purely affine) cannot express. The follower stays
    in ``q`` (FK, the Jacobian and the labels are those of the URDF); only sampling and
    :meth:`~redsdf.kinematics.Robot.couple` apply the coupling. Values in rad or m.
    """

    leader: str
    multiplier: float
    dead_band: float = 0.0
    lower: float = -math.inf
    upper: float = math.inf


@dataclass(frozen=True)
class JointSpace:
    """Actuated joints, their limits, and the map onto the chain's joint vector.

    Attributes:
        names: actuated joint names, in the order of ``q``.
        lower, upper: (Q,) limits in rad or m; ``-inf`` / ``inf`` for continuous joints.
        velocity: (Q,) velocity limits in rad/s or m/s from the URDF; ``inf`` where it gives none.
        select: (C, Q) with C the chain's joint count; ``offset``: (C,).
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    select: np.ndarray
    offset: np.ndarray


def joint_space(robot, chain_joint_names: list[str], urdf_name: str) -> JointSpace:
    """The actuated joints of ``robot``: the chain's movable joints that do not mimic another."""
    joints = {j.name: j for j in robot.joints}
    leaders = {n: joints[n].mimic for n in chain_joint_names if joints[n].mimic is not None}
    names = tuple(n for n in chain_joint_names if n not in leaders)
    column = {n: i for i, n in enumerate(names)}
    select = np.zeros((len(chain_joint_names), len(names)))
    offset = np.zeros(len(chain_joint_names))
    for row, name in enumerate(chain_joint_names):
        if name in leaders:
            mimic = leaders[name]
            if mimic.joint not in column:
                raise RedsdfError(f"joint '{name}' in '{urdf_name}' mimics '{mimic.joint}', which is not a "
                                  "movable joint: fix the URDF")
            select[row, column[mimic.joint]] = 1.0 if mimic.multiplier is None else float(mimic.multiplier)
            offset[row] = 0.0 if mimic.offset is None else float(mimic.offset)
        else:
            select[row, column[name]] = 1.0
    lower, upper, velocity = [], [], []
    for name in names:
        joint = joints[name]
        given = None if joint.limit is None else joint.limit.velocity
        velocity.append(math.inf if given is None or not given > 0 else float(given))
        if joint.type == "continuous" or joint.limit is None or joint.limit.lower is None:
            lower.append(-math.inf)
            upper.append(math.inf)
        else:
            lower.append(float(joint.limit.lower))
            upper.append(float(joint.limit.upper))
    return JointSpace(names, np.array(lower), np.array(upper), np.array(velocity), select, offset)
