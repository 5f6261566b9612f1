"""A compliant square peg over a plate with a square blind hole: Cartesian impedance and penalty contact.

Frames and geometry (m). The hole frame has its origin at the centre of the hole's entry on the
plate's top face, z up (out of the plate). The peg is a square prism of side ``peg_side``, its
axis along z and its orientation fixed (equal to the hole frame's); its tip ``p`` (3,) is the
centre of its bottom face; its length (30 mm for the task, longer than the hole is deep) plays no
part, as only its bottom end can meet the plate. The plate fills ``z < 0`` except the hole, a
square prism of side ``peg_side + 2 clearance`` and depth ``hole_depth`` centred at
``h = (h_x, h_y)``, the hole's true centre (the env draws it; a nominal hole frame has
``h = 0``), and its chamfered rim (below).

Controller. A Cartesian impedance pulls the peg (apparent mass ``mass``, kg) towards the
commanded position ``c`` (3,): ``F_imp = K (c - p) + D (ċ - ṗ)``, ``K = stiffness`` (N/m),
``D = damping`` (N s/m, critical by default: ``2 sqrt(K m)``). Gravity is compensated by the
controller and does not appear. Over a control period ``dt`` the command moves at the constant
velocity ``ċ = v``, the commanded twist's translation, so in free motion the peg tracks it with
no lag once the transient (about 0.2 s) has gone. Before the period starts, the new command
``c + v dt`` is clipped per axis to ``leash`` of the peg (and ``ċ`` lowered to match): a blocked
peg cannot wind the virtual spring up beyond ``K leash`` (30 N by default) per axis, as a real
impedance controller limits its pose error.

Contact (penalty, the peg's box against the plate's solid). The hole's rim has a lead-in chamfer
of width ``w = chamfer`` at 45° on all four sides: the hole's walls reach up to ``z = -w``, and
from there a 45° face rises outwards to the top face, which it meets ``w`` outside the wall. Per
axis ``i`` (0, 1), with ``u = p_xy - h`` the peg's offset from the hole's axis, ``s_i = sign(u_i)``
and ``e_i = |u_i| - clearance`` how far the peg's bottom edge on the side ``s_i`` reaches over
the wall's plane, the solid on that side is ``{z < 0, e > max(0, w + z)}`` (convex), so the peg
overlaps it where ``z < 0`` and ``e_i > max(0, w + z)``. The candidate faces, their outward unit
normals ``n`` (``x̂_i``, ``ẑ`` the axes' unit vectors) and the peg's penetration ``δ`` across them are:

* top face: ``n = ẑ``, ``δ = -z``;
* chamfer ``i`` (``w > 0``): ``n = (-s_i x̂_i + ẑ) / √2``, ``δ = (e_i - w - z) / √2``, the
  depth of the peg's bottom edge below the 45° plane;
* wall ``i``: ``n = -s_i x̂_i``, ``δ = e_i``;
* bottom, where ``z < -hole_depth``: ``n = ẑ``, ``δ = -hole_depth - z``.

Which faces push depends on the way the peg came in. When an overlap begins, the peg came
through the rim (top face or chamfer) if at the last check it was above the top face or, on an
overlapping axis, above the chamfer's plane (``e_i ≤ w + z``), through the walls if its edge was
inside the wall's plane (``e_i ≤ 0``) on every overlapping axis; where both or neither hold (a
diagonal crossing near an edge, an overlap present from the start) the shallower way out. That
choice is kept while the overlap lasts, so a peg in the hole cannot be pushed up onto the rim
sideways, nor one on the rim through the walls. Through the rim, the rim's face is the one of
least penetration (the separating-axis rule for the convex rim): the top face alone if its ``δ``
is at most the largest chamfer ``δ`` among the overlapping axes, else each overlapping axis's
chamfer. Through the walls, each overlapping axis's wall.

On the chamfer, the normal force ``f_n n`` has the lateral component ``f_n / √2`` towards the
hole's axis and as much upwards: pressing down over it pushes the peg into the hole. Sliding down
the chamfer (friction ``μ f_n`` up the slope) the contact force is ``f_n / √2 (-(1 - μ) s_i, 1 + μ)``
in the (i, z) plane, so it centres the peg while ``μ < 1 = tan 45°`` (the self-centering limit),
and a peg pressed down with ``F`` against the impedance's lateral stiffness ``K`` jams only past a
lateral deflection ``F (1 - μ) / ((1 + μ) K)`` (16 mm at the defaults), far beyond the chamfer. So a
peg pushed straight down goes in where ``max_i e_i < w`` (offset within ``clearance + chamfer`` per
axis), plus ``(√2 - 1) δ`` where the top face's penetration ``δ`` makes the chamfer the shallower
way out just past the chamfer's outer edge (0.12 mm at the leash's 30 N), and rests on the top
face beyond. With ``chamfer = 0`` the rim is a sharp edge (no chamfer face): a peg whose
footprint reaches over the top face by any amount rests on it (its orientation is fixed, it
cannot tip in).

Each contact's normal force is the spring-damper ``f_n = max(0, k_c δ + d_c δ̇)`` (no adhesion),
``k_c = contact_stiffness`` (N/m), ``d_c = contact_damping`` (N s/m), ``δ̇ = -n · ṗ`` the
penetration's rate. Coulomb friction (coefficient ``friction``) acts in each contact's tangent
plane at the velocity level: with ``v*`` the velocity the substep would reach without friction
and ``v*_t = v* - (v* · n) n`` its tangential part, the contact sticks (tangential velocity 0,
friction ``-m v*_t / h``) where that force is at most ``μ f_n``, else slides with friction
``-μ f_n v*_t / |v*_t|``; contacts are treated one after another in the order above. So friction
never exceeds ``μ f_n`` and holds a peg at rest against any smaller tangential push (stiction),
which is what jams a peg pressed against a wall.

Integration: semi-implicit (symplectic) Euler at ``substep`` (2 ms, 50 substeps per 0.1 s
period): ``ṗ ← ṗ + h (F_imp + F_n + F_t) / m``, ``p ← p + h ṗ``. At the default constants the
stiffest mode is ``sqrt((k_c + K) / m) ≈ 225`` rad/s, ``h ω ≈ 0.45`` (stable below 2; both chamfers
at a corner of the hole stiffen the diagonal to ``1.5 k_c``, ``h ω ≈ 0.55``). The contact
force on the peg reported for a period (``force``, N, in the hole frame) is ``F_n + F_t``
averaged over its substeps, as a force/torque sensor low-passed over the control period reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from redsdf.errors import RedsdfError

_HALF = math.sqrt(0.5)  # 1 / √2, the chamfer normal's components
#: the outward unit normal of the top face and of the hole's bottom
_UP = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class PegHoleModel:
    """The geometry and the constants of the compliant peg-in-hole simulation (module docstring).

    Defaults: a 10 mm square peg in a 12 mm square hole (1 mm clearance per side), 15 mm deep,
    with a 1.5 mm lead-in chamfer at 45° on its rim (``chamfer`` ≥ 0, 0 for a sharp rim, less than
    the hole's depth); a 2 kg apparent mass under a 1000 N/m impedance, critically damped;
    steel-like contact made compliant by the grasp, 10⁵ N/m with damping ratio about 0.5; dry
    friction 0.3, below the chamfer's self-centering limit 1.
    """

    peg_side: float = 0.010
    clearance: float = 0.001
    hole_depth: float = 0.015
    chamfer: float = 0.0015
    mass: float = 2.0
    stiffness: float = 1000.0
    damping: float = 2.0 * math.sqrt(1000.0 * 2.0)
    contact_stiffness: float = 1.0e5
    contact_damping: float = 450.0
    friction: float = 0.3
    substep: float = 0.002
    leash: float = 0.03

    def __post_init__(self):
        for item in fields(self):
            value = getattr(self, item.name)
            zero_ok = item.name == "chamfer"
            if not (isinstance(value, (int, float)) and math.isfinite(value) and (value > 0 or zero_ok and value == 0)):
                kind = "a non-negative" if zero_ok else "a positive"
                raise RedsdfError(f"PegHoleModel.{item.name} must be {kind} number, got {value!r}")
        if self.chamfer >= self.hole_depth:
            raise RedsdfError(f"PegHoleModel.chamfer ({self.chamfer} m) must be less than hole_depth "
                              f"({self.hole_depth} m): the chamfer would cut the hole's walls away")

    @property
    def hole_side(self) -> float:
        """The hole's side (m): the peg's plus the clearance on both sides."""
        return self.peg_side + 2.0 * self.clearance


class CompliantPeg:
    """The peg's state under the impedance controller and the plate's contact (module docstring).

    Attributes (NumPy float64, hole frame of ``hole`` = 0, m and m/s): ``position`` (3,) the tip,
    ``velocity`` (3,), ``command`` (3,) the commanded tip position, ``hole`` (2,) the true hole
    centre, ``force`` (3,) the contact force on the peg (N) averaged over the last period.
    """

    def __init__(self, model: PegHoleModel | None = None):
        self.model = PegHoleModel() if model is None else model
        self.reset(np.zeros(3), np.zeros(2))

    def reset(self, position: np.ndarray, hole: np.ndarray) -> None:
        """Put the peg at rest at ``position`` (3,), commanded there, over a hole centred at ``hole`` (2,)."""
        self.position = np.array(position, dtype=np.float64).reshape(3)
        self.velocity = np.zeros(3)
        self.command = self.position.copy()
        self.hole = np.array(hole, dtype=np.float64).reshape(2)
        self.force = np.zeros(3)
        self._face: str | None = None  # the way the overlap came in, "rim" or "walls", while it lasts
        self._last: tuple[float, float, float] | None = None  # (e_0, e_1, z) at the last contact check
        self._contacts(self.position, self.velocity)

    def _entry(self, axes: list[int], reach: tuple[float, float], z: float) -> str:
        """The way an overlap on ``axes`` that begins now came in, ``"rim"`` or ``"walls"`` (module docstring)."""
        w = self.model.chamfer
        if self._last is None:
            rim, walls = False, False
        else:
            last_z = self._last[2]
            rim = last_z >= 0.0 or w > 0.0 and any(self._last[i] <= w + last_z for i in axes)
            walls = all(self._last[i] <= 0.0 for i in axes)
        if rim != walls:
            return "rim" if rim else "walls"
        return "rim" if self._rim_depth(axes, reach, z) <= max(reach[i] for i in axes) else "walls"

    def _rim_depth(self, axes: list[int], reach: tuple[float, float], z: float) -> float:
        """The peg's penetration (m) of the rim: the top face's, or the largest chamfer's where that is less."""
        if self.model.chamfer == 0.0:
            return -z
        return min(-z, max(reach[i] - self.model.chamfer - z for i in axes) * _HALF)

    def _contacts(self, position, velocity) -> list[tuple[tuple[float, float, float], float]]:
        """The active contacts at a state: ``(outward unit normal (3,), normal force ≥ 0)`` per contact.

        ``position`` and ``velocity`` are 3-sequences (m, m/s, hole frame of ``hole`` = 0), the
        substeps' in order: the way an overlap came in depends on the previous call (module
        docstring), so this advances that memory. The force on the peg is ``f_n n``; at most three
        contacts (two chamfers or two walls, or the top face, and the bottom), in the order
        friction treats them.
        """
        m = self.model
        k_c, d_c, w, z = m.contact_stiffness, m.contact_damping, m.chamfer, position[2]
        u = (position[0] - self.hole[0], position[1] - self.hole[1])
        reach = (abs(u[0]) - m.clearance, abs(u[1]) - m.clearance)
        axes = [i for i in (0, 1) if reach[i] > max(0.0, w + z)] if z < 0.0 else []
        found = []  # (normal, penetration)
        if axes:
            if self._face is None:
                self._face = self._entry(axes, reach, z)
            if self._face == "rim" and self._rim_depth(axes, reach, z) == -z:
                found.append((_UP, -z))
            else:
                for i in axes:
                    side = 1.0 if u[i] > 0.0 else -1.0
                    if self._face == "rim":
                        normal = (-side * _HALF, 0.0, _HALF) if i == 0 else (0.0, -side * _HALF, _HALF)
                        found.append((normal, (reach[i] - w - z) * _HALF))
                    else:
                        found.append(((-side, 0.0, 0.0) if i == 0 else (0.0, -side, 0.0), reach[i]))
        else:
            self._face = None
        self._last = (reach[0], reach[1], z)
        if z < -m.hole_depth:
            found.append((_UP, -m.hole_depth - z))
        forces = [(n, k_c * depth - d_c * (n[0] * velocity[0] + n[1] * velocity[1] + n[2] * velocity[2]))
                  for n, depth in found]
        return [(n, f_n) for n, f_n in forces if f_n > 0.0]

    def step(self, velocity: np.ndarray, dt: float) -> np.ndarray:
        """Command the tip velocity ``velocity`` (3,) m/s for ``dt`` s; returns the period's mean contact force (3,) N.

        Plain floats inside the substep loop, where NumPy's per-call overhead on 3-vectors would dominate.
        """
        m = self.model
        target = np.clip(self.command + dt * np.asarray(velocity, dtype=np.float64), self.position - m.leash,
                         self.position + m.leash)
        rate = ((target - self.command) / dt).tolist()
        start = self.command.tolist()
        substeps = max(1, round(dt / m.substep))
        h = dt / substeps
        gain, k, d, mu = h / m.mass, m.stiffness, m.damping, m.friction
        p, v = self.position.tolist(), self.velocity.tolist()
        total = [0.0, 0.0, 0.0]
        for n in range(substeps):  # forces at the substep's start, the command's included
            found = self._contacts(p, v)
            contact = [0.0, 0.0, 0.0]
            for normal, f_n in found:
                for i in range(3):
                    contact[i] += f_n * normal[i]
            trial = [v[i] + gain * (k * (start[i] + n * h * rate[i] - p[i]) + d * (rate[i] - v[i]) + contact[i])
                     for i in range(3)]
            for normal, f_n in found:
                along = trial[0] * normal[0] + trial[1] * normal[1] + trial[2] * normal[2]
                slip = [trial[i] - along * normal[i] for i in range(3)]
                speed = math.sqrt(slip[0] * slip[0] + slip[1] * slip[1] + slip[2] * slip[2])
                # friction = -scale * slip: stick (slip stopped) within the cone, else slide at mu f_n
                scale = 1.0 / gain if speed <= mu * f_n * gain else mu * f_n / speed
                for i in range(3):
                    contact[i] -= scale * slip[i]
                    trial[i] -= gain * scale * slip[i]
            v = trial
            p = [p[i] + h * v[i] for i in range(3)]
            total = [total[i] + contact[i] for i in range(3)]
        self.position, self.velocity, self.command = np.array(p), np.array(v), target
        self.force = np.array(total) / substeps
        return self.force.copy()
