"""A compliant square peg over a plate with a square blind hole: Cartesian impedance and penalty contact.

Frames and geometry (m). The hole frame has its origin at the centre of the hole's entry on the
plate's top face, z up (out of the plate). The peg is a square prism of side ``peg_side``, its
axis along z and its orientation fixed (equal to the hole frame's); its tip ``p`` (3,) is the
centre of its bottom face; its length (30 mm for the task, longer than the hole is deep) plays no
part, as only its bottom end can meet the plate. The plate fills ``z < 0`` except the hole, a square prism of side
``peg_side + 2 clearance`` and depth ``hole_depth`` centred at ``h = (h_x, h_y)``, the hole's
true centre (the env draws it; a nominal hole frame has ``h = 0``).

Controller. A Cartesian impedance pulls the peg (apparent mass ``mass``, kg) towards the
commanded position ``c`` (3,): ``F_imp = K (c - p) + D (ċ - ṗ)``, ``K = stiffness`` (N/m),
``D = damping`` (N s/m, critical by default: ``2 sqrt(K m)``). Gravity is compensated by the
controller and does not appear. Over a control period ``dt`` the command moves at the constant
velocity ``ċ = v``, the commanded twist's translation, so in free motion the peg tracks it with
no lag once the transient (about 0.2 s) has gone. Before the period starts, the new command
``c + v dt`` is clipped per axis to ``leash`` of the peg (and ``ċ`` lowered to match): a blocked
peg cannot wind the virtual spring up beyond ``K leash`` (30 N by default) per axis, as a real
impedance controller limits its pose error.

Contact (penalty, the peg's box against the plate's solid, all normals along the frame's axes).
With ``u = p_xy - h`` the peg's offset from the hole's axis, ``e = |u| - clearance`` (2,) how far
its footprint reaches over the solid on the side ``sign(u)`` (per axis), ``e⁺ = max(e, 0)``:

* entry (top face or hole walls), where ``z < 0`` and ``e⁺ ≠ 0``: the peg overlaps the solid
  around the hole. It is pushed out across the face it came through: up by ``δ = -z`` (the top
  face, normal +z) if it was above the top face when the overlap began, sideways by ``e⁺_i``
  towards the hole's axis on each axis with ``e⁺_i > 0`` (the walls, normal ``-sign(u_i)`` along
  ``i``) if its footprint was inside the hole's; the face is kept while the overlap lasts (an
  overlap present from the start takes the shorter way out). So the hole's rim is a sharp edge:
  a peg whose footprint reaches over the top face by any amount rests on it (its orientation is
  fixed, it cannot tip in), and a peg in the hole cannot be pushed up onto the top face sideways.
* bottom, where ``z < -hole_depth``: up by ``δ = -hole_depth - z``.

Each contact's normal force is the spring-damper ``f_n = max(0, k_c δ + d_c δ̇)`` (no adhesion),
``k_c = contact_stiffness`` (N/m), ``d_c = contact_damping`` (N s/m), ``δ̇`` the penetration's
rate. Coulomb friction (coefficient ``friction``) acts in each contact's tangent plane at the
velocity level: with ``v*`` the velocity the substep would reach without friction, the contact
sticks (tangential velocity 0, friction ``-m v*_t / h``) where that force is at most ``μ f_n``,
else slides with friction ``-μ f_n v*_t / |v*_t|``; contacts are treated one after another in the
order above. So friction never exceeds ``μ f_n`` and holds a peg at rest against any smaller
tangential push (stiction), which is what jams a peg pressed against a wall.

Integration: semi-implicit (symplectic) Euler at ``substep`` (2 ms, 50 substeps per 0.1 s
period): ``ṗ ← ṗ + h (F_imp + F_n + F_t) / m``, ``p ← p + h ṗ``. At the default constants the
stiffest mode is ``sqrt((k_c + K) / m) ≈ 225`` rad/s, ``h ω ≈ 0.45`` (stable below 2). The contact
force on the peg reported for a period (``force``, N, in the hole frame) is ``F_n + F_t``
averaged over its substeps, as a force/torque sensor low-passed over the control period reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from redsdf.errors import RedsdfError

#: the tangent axes of a contact whose normal is along axis 0, 1, 2
_TANGENTS = ((1, 2), (0, 2), (0, 1))


@dataclass(frozen=True)
class PegHoleModel:
    """The geometry and the constants of the compliant peg-in-hole simulation (module docstring).

    Defaults: a 10 mm square peg in a 12 mm square hole (1 mm clearance per side), 15 mm deep;
    a 2 kg apparent mass under a 1000 N/m impedance, critically damped; steel-like contact made
    compliant by the grasp, 10⁵ N/m with damping ratio about 0.5; dry friction 0.3.
    """

    peg_side: float = 0.010
    clearance: float = 0.001
    hole_depth: float = 0.015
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
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise RedsdfError(f"PegHoleModel.{item.name} must be a positive number, got {value!r}")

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
        self._face: str | None = None  # the entry contact's face, "top" or "walls", while it lasts
        self._above, self._inside = False, False  # at the last contact check: above the top face, footprint in the hole
        self._contacts(self.position, self.velocity)

    def _contacts(self, position, velocity) -> list[tuple[int, float, float]]:
        """The active contacts at a state: ``(axis, normal sign, normal force ≥ 0)`` per contact.

        ``position`` and ``velocity`` are 3-sequences (m, m/s, hole frame of ``hole`` = 0), the
        substeps' in order: the entry contact's face depends on the previous call (module
        docstring), so this advances that memory. ``axis`` 0-2 is the normal's axis, the sign its
        direction (the force on the peg is ``sign f_n`` along that axis); at most three contacts
        (two walls, or the top face, and the bottom), in the order friction treats them.
        """
        m = self.model
        k_c, d_c, z = m.contact_stiffness, m.contact_damping, position[2]
        u = (position[0] - self.hole[0], position[1] - self.hole[1])
        over = (max(abs(u[0]) - m.clearance, 0.0), max(abs(u[1]) - m.clearance, 0.0))
        outside = over[0] > 0.0 or over[1] > 0.0
        found = []
        if z < 0.0 and outside:
            if self._face is None:
                self._face = "top" if self._above else "walls" if self._inside else (
                    "top" if -z <= math.hypot(*over) else "walls")
            if self._face == "top":
                found.append((2, 1.0, -k_c * z - d_c * velocity[2]))
            else:
                for i in (0, 1):
                    if over[i] > 0.0:
                        side = 1.0 if u[i] > 0.0 else -1.0
                        found.append((i, -side, k_c * over[i] + d_c * side * velocity[i]))
        else:
            self._face = None
        self._above, self._inside = z >= 0.0, not outside
        if z < -m.hole_depth:
            found.append((2, 1.0, k_c * (-m.hole_depth - z) - d_c * velocity[2]))
        return [(axis, sign, f_n) for axis, sign, f_n in found if f_n > 0.0]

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
            for axis, sign, f_n in found:
                contact[axis] += sign * f_n
            trial = [v[i] + gain * (k * (start[i] + n * h * rate[i] - p[i]) + d * (rate[i] - v[i]) + contact[i])
                     for i in range(3)]
            for axis, _, f_n in found:
                a, b = _TANGENTS[axis]
                speed = math.hypot(trial[a], trial[b])
                # friction = -scale * slip: stick (slip stopped) within the cone, else slide at mu f_n
                scale = 1.0 / gain if speed <= mu * f_n * gain else mu * f_n / speed
                for i in (a, b):
                    contact[i] -= scale * trial[i]
                    trial[i] -= gain * scale * trial[i]
            v = trial
            p = [p[i] + h * v[i] for i in range(3)]
            total = [total[i] + contact[i] for i in range(3)]
        self.position, self.velocity, self.command = np.array(p), np.array(v), target
        self.force = np.array(total) / substeps
        return self.force.copy()
