"""The built-in templates of the paper: ``"pour"`` (Fig. 3, Table 2) and ``"insert"`` (Sect. 5.2).

Both follow the frame conventions of the SCT task protocol (``redsdf/Pour-v0``,
``redsdf/Insert-v0``): poses of the tool tip in the task frame, z up.

**pour** (task frame: the mug tip frame; tool: the thermos tip, upright = task orientation):

=============  ==============================  ==========================================  ========================
phase          input mapping                   active constraints                          transition
=============  ==============================  ==========================================  ========================
translational  a -> (x, y, z), 0.1 m/s         upright; keep-outs "mug", "table"           tip distance < 0.25 m
tilt           a -> (x, y, z), 0.05 m/s        tilt from 0 at 0.25 m to 1.5 rad at 0.05 m  tip distance < 0.05 m
                                               (about +x); keep-outs
pour           a₃ -> z 0.05 m/s,               tilt in [1.0, 2.2] rad; keep-outs           |α - 2.0 rad| < 0.05
               [a₁ a₂ 0] -> tilt 0.5 rad/s                                                 (final)
=============  ==============================  ==========================================  ========================

The keep-outs hold the whole thermos (radius 3 cm, 22 cm long from the tip down its axis, as
``redsdf/Pour-v0`` holds it) 1 cm clear of the mug and the table: :data:`THERMOS_POINTS` on its
axis, 4.4 cm apart, each kept ``THERMOS_RADIUS + 0.01`` m away, whose spheres contain the
cylinder (``√(r² + (s/2)²) ≤ r + 0.01`` with ``s`` the spacing; at least 2.8 mm clear between two
points). The tip can then come no nearer the mug's opening than 4 cm, so the tilt phase ends at 5 cm;
upright, the thermos' far end keeps the tip 16 cm above the opening (the mug is 10 cm high), so the
translational phase ends at 25 cm, and the tilt raises the far end as the tip comes down.
The tilt target 2.0 rad lies past the balls' release at
``redsdf.envs.pour.BALL_RELEASE_TILT`` (1.75 rad). Shaped reward as eq. 10: ``k = 200``,
``R_a = I``, no force cost.

**insert** (task frame: the hole frame; tool: the peg tip): one phase, the three translations at
0.02 m/s, the orientation fixed to the hole's, the tip kept in a 0.8 cm x 0.8 cm x 10 cm cuboid
centred on the hole's entry (z in [-0.05, 0.05] m); ``d_t = |z + 0.01|``, the height above the
depth at which ``redsdf/Insert-v0`` counts the peg as inserted (1 cm), final within 2 mm of it.
Shaped reward as eq. 15: ``k = 300``, ``R_a = I``, ``R_f = I / 12``.
"""

from __future__ import annotations

from redsdf.errors import RedsdfError
from redsdf.sct.constraints import Cuboid, FixedOrientation, KeepOut, TiltBound, TiltFromDistance
from redsdf.sct.mappings import TiltProjection, Translation
from redsdf.sct.template import Phase, SharedControlTemplate, Transition

#: depth (m) below the hole's entry at which the insert template's final phase is complete (Insert-v0's success)
INSERTED_DEPTH = 0.01

#: the thermos of ``redsdf/Pour-v0`` (m): a cylinder from the tip (the tool frame's origin) down its -z axis
THERMOS_RADIUS, THERMOS_LENGTH = 0.03, 0.22
#: points on the thermos' axis (tool frame, m), the tip to the far end, 4.4 cm apart
THERMOS_POINTS = tuple((0.0, 0.0, -THERMOS_LENGTH * i / 5) for i in range(6))
#: clearance (m) the keep-outs leave between the thermos' points' spheres and the mug or the table
THERMOS_CLEARANCE = 0.01


def _pour() -> SharedControlTemplate:
    margin = THERMOS_RADIUS + THERMOS_CLEARANCE
    keep_out = (KeepOut("mug", margin, THERMOS_POINTS), KeepOut("table", margin, THERMOS_POINTS))
    return SharedControlTemplate((
        Phase("translational", Translation(speed=0.1), (FixedOrientation(), *keep_out),
              Transition("tip", threshold=0.25, to="tilt")),
        Phase("tilt", Translation(speed=0.05),
              (TiltFromDistance(near_distance=0.05, far_distance=0.25, near_tilt=1.5, far_tilt=0.0), *keep_out),
              Transition("tip", threshold=0.05, to="pour")),
        Phase("pour", TiltProjection(speed=0.05, angular_speed=0.5), (TiltBound(1.0, 2.2), *keep_out),
              Transition("tilt", threshold=0.05, target=2.0)),
    ), k=200.0, action_cost=1.0, force_cost=0.0)


def _insert() -> SharedControlTemplate:
    return SharedControlTemplate((
        Phase("insert", Translation(speed=0.02),
              (FixedOrientation(), Cuboid(size=(0.008, 0.008, 0.1), center=(0.0, 0.0, 0.0))),
              Transition("z", threshold=0.002, target=-INSERTED_DEPTH)),
    ), k=300.0, action_cost=1.0, force_cost=1.0 / 12.0)


BUILTINS = {"pour": _pour, "insert": _insert}


def builtin_template(name: str) -> SharedControlTemplate:
    """The built-in template ``name`` (``"pour"`` or ``"insert"``; see the module docstring)."""
    if name not in BUILTINS:
        raise RedsdfError(f"template: unknown built-in {name!r}: choose one of {sorted(BUILTINS)} or pass a "
                          "SharedControlTemplate")
    return BUILTINS[name]()
