"""A robot (or the articulated human) from URDF: batched FK, collision points or covering spheres and their Jacobian.

Conventions, as everywhere in redsdf: metres and radians; configurations ``q`` have shape ``(..., Q)``
in the order of :attr:`Robot.joint_names`, and every output keeps the dtype and device of ``q``.

Limits: a configuration outside the joint limits (by more than ``LIMIT_TOLERANCE``) or with NaN
or infinite entries is refused with a one-line :class:`RedsdfError`; nothing is clipped silently
(a silent clip would hide bugs in a controller and make the Jacobian wrong at the clip). Call
:meth:`Robot.clip` first where clipping is what you want.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import torch
import trimesh

from redsdf._checks import value_checks_enabled
from redsdf.errors import RedsdfError
from redsdf.kinematics.chain import Coupling, JointSpace, build_pk_chain, frozen_values, joint_space
from redsdf.kinematics.geometry import Shape, link_meshes, read_link_shapes
from redsdf.kinematics.points import sample_surface_points
from redsdf.kinematics.spheres import cover_with_spheres
from redsdf.kinematics.urdf_assets import mesh_resolver, model_urdf

LIMIT_TOLERANCE = 1e-5
"""How far (rad or m) a joint may lie outside its limits before a configuration is refused."""


def _minus_cross_rows() -> tuple[np.ndarray, np.ndarray]:
    """Linear map and offset taking x (3,) to the row-major 3x6 matrix [-[x]_x, I]."""
    linear, offset = np.zeros((3, 3, 6)), np.zeros((3, 6))
    entries = ((0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 0, 2, -1.0), (1, 2, 0, 1.0), (2, 0, 1, 1.0), (2, 1, 0, -1.0))
    for i, j, k, sign in entries:
        linear[k, i, j] = sign  # entry (i, j) of -[x]_x is sign * x_k
    offset[:, 3:] = np.eye(3)
    return linear.reshape(3, 18), offset.reshape(18)


_ROWS_LINEAR, _ROWS_OFFSET = _minus_cross_rows()


@dataclass
class _Tensors:
    """Everything FK and the Jacobian need, in one dtype on one device."""

    chain: object  # pytorch_kinematics.Chain
    select: torch.Tensor  # (C, Q)
    offset: torch.Tensor  # (C,)
    base: torch.Tensor | None  # (4, 4)
    lower: torch.Tensor  # (Q,) lower limit - tolerance
    upper: torch.Tensor  # (Q,)
    joint_frame: torch.Tensor  # (C,) frame moved by each chain joint
    joint_axis: torch.Tensor  # (C, 3) joint axis in that frame
    joint_revolute: torch.Tensor  # (C,) bool
    all_revolute: bool
    jacobian_select: torch.Tensor | None  # (C, Q) = select; None when it is the identity
    ancestor: torch.Tensor  # (C, L) 1 where the joint moves the link
    rows_linear: torch.Tensor  # (3, 18) x -> the 3x6 matrix [-[x]_x, I], row-major
    rows_offset: torch.Tensor  # (18,)
    point_sets: dict = field(default_factory=dict)  # (n_points, seed) -> _PointSet


@dataclass
class _PointSet:
    """Collision points laid out for posing: links carrying points, padded local coordinates."""

    links: torch.Tensor  # (K,) links that carry points
    local: torch.Tensor  # (K, 4, N) homogeneous local coordinates, zero-padded
    gather: torch.Tensor  # (P,) row of each point in the posed (K * N) block
    mask: torch.Tensor  # (P, 3, C) 1 where chain joint c moves point p (materialised: fast multiply)


def _parse(path: Path):
    """The yourdfpy model of a URDF file, after a strict XML parse (yourdfpy alone silently
    recovers from broken XML)."""
    import yourdfpy
    from lxml import etree

    if not path.is_file():
        raise RedsdfError(f"URDF file '{path}' not found: check the path")
    try:
        root = etree.parse(str(path)).getroot()
        if root.tag != "robot":
            raise ValueError(f"the root element is <{root.tag}>, not <robot>")
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False)
    except Exception as exc:  # lxml, yourdfpy and numpy raise many types for a broken file
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RedsdfError(f"cannot parse URDF '{path}': {reason}: fix the file (it must be valid URDF XML)") from None
    if not urdf.robot.links:
        raise RedsdfError(f"URDF '{path}' has no links: fix the file")
    return urdf.robot


def _freeze_followers(model, couplings: dict[str, Coupling], fixed: dict[str, float]
                      ) -> tuple[dict[str, Coupling], dict[str, float]]:
    """``(couplings, fixed_joints)`` after fixing the followers of fixed leaders at their coupled
    value (clipped into the follower's URDF limits) and dropping the couplings of fixed followers."""
    joints = {j.name: j for j in model.joints}
    for follower, coupling in list(couplings.items()):
        if follower in fixed:
            del couplings[follower]
        elif coupling.leader in fixed:
            limit = joints[follower].limit if follower in joints else None
            lower = coupling.lower if limit is None or limit.lower is None else max(coupling.lower, limit.lower)
            upper = coupling.upper if limit is None or limit.upper is None else min(coupling.upper, limit.upper)
            value = coupling.multiplier * (fixed[coupling.leader] - coupling.dead_band)
            fixed[follower] = float(min(max(value, lower), upper))
            del couplings[follower]
    return couplings, fixed


class Robot:
    """A kinematic tree with per-link collision geometry. Build with :meth:`from_urdf` or
    :func:`load_robot`.

    Attributes:
        name: the model's name.
        joint_names: the Q actuated joints, in the order of ``q``.
        link_names: the L links, in the order of :meth:`fk`'s link axis (breadth-first from
            the root, children in URDF order). Links without geometry are included.
        shapes: collision shapes per link that has geometry (link frame).
    """

    def __init__(self, model, urdf_path: Path, shapes: dict[str, list[Shape]], fixed_joints: Mapping[str, float],
                 base_pose: np.ndarray | None, home: Mapping[str, float], allowed_pairs: Iterable[tuple[str, str]],
                 coupled_joints: Mapping[str, Coupling] | None = None):
        self.name: str = model.name
        self._model = model
        self._urdf_path = urdf_path
        self.shapes = shapes
        self._base = None if base_pose is None else np.asarray(base_pose, dtype=np.float64)
        coupled_joints, fixed_joints = _freeze_followers(model, dict(coupled_joints or {}), dict(fixed_joints))
        self._frozen = frozen_values(model, fixed_joints, str(urdf_path))
        chain64 = build_pk_chain(model, self._frozen, str(urdf_path), torch.float64, torch.device("cpu"))
        self.link_names: list[str] = [chain64.idx_to_frame[i] for i in range(len(chain64.idx_to_frame))]
        self._link_index = {n: i for i, n in enumerate(self.link_names)}
        self._space: JointSpace = joint_space(model, chain64.get_joint_parameter_names(), str(urdf_path))
        self.joint_names: list[str] = list(self._space.names)
        self._parent = {link.name: None for link in model.links} | {j.child: j.parent for j in model.joints}
        self._tensors: dict[tuple[torch.dtype, torch.device], _Tensors] = {
            (torch.float64, torch.device("cpu")): self._build_tensors(chain64)}
        # key -> (link, local): surface points, sphere centres
        self._points: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._radii: dict[tuple, np.ndarray] = {}  # sphere radii per key of self._points
        self._meshes: dict[str, trimesh.Trimesh] | None = None
        self._checker = None
        self._allowed_pairs = [tuple(p) for p in allowed_pairs]
        unknown = sorted({n for p in self._allowed_pairs for n in p} - set(self.link_names))
        if unknown:
            raise RedsdfError(f"allowed_pairs names {unknown} that are not links of '{self.name}': use "
                              "robot.link_names")
        unknown = sorted(set(home) - set(self.joint_names))
        if unknown:
            raise RedsdfError(f"home names {unknown} that are not actuated joints of '{self.name}': use "
                              "robot.joint_names")
        self.coupled_joints: dict[str, Coupling] = self._check_couplings(coupled_joints)
        start = torch.as_tensor([home.get(n, 0.0) for n in self.joint_names], dtype=torch.float64)
        self._home = self.couple(self.clip(start)).numpy()

    @classmethod
    def from_urdf(cls, path: str | Path, *, package_dirs: Mapping[str, str | Path] | None = None,
                  fixed_joints: Mapping[str, float] | None = None, base_pose: np.ndarray | None = None,
                  home: Mapping[str, float] | None = None,
                  allowed_pairs: Iterable[tuple[str, str]] = (),
                  coupled_joints: Mapping[str, Coupling] | None = None) -> "Robot":
        """Load a robot from a URDF file.

        Args:
            path: the URDF file.
            package_dirs: ``{package: folder}`` for ``package://`` mesh URIs; by default each
                package is looked up in the URDF's ancestor folders.
            fixed_joints: joints frozen at a value (rad or m) and removed from ``q``.
            base_pose: (4, 4) pose of the root link in the world frame (default identity).
            home: joint values (rad or m) of the home configuration; unnamed joints use 0,
                clipped into their limits.
            allowed_pairs: link pairs the self-collision check skips (see :mod:`.collision`).
            coupled_joints: ``{follower: Coupling}`` for joints a mechanism drives from another
                actuated joint (see :class:`~redsdf.kinematics.chain.Coupling`); sampling and
                the home configuration respect them. The followers of a leader in ``fixed_joints``
                are fixed at their coupled value; a follower in ``fixed_joints`` drops its coupling.
        """
        path = Path(path)
        model = _parse(path)
        shapes = read_link_shapes(model, path, mesh_resolver(path, package_dirs))
        return cls(model, path, shapes, fixed_joints or {}, base_pose, home or {}, allowed_pairs, coupled_joints)

    @property
    def urdf_path(self) -> Path:
        """The URDF file the robot was loaded from."""
        return self._urdf_path

    # ---------------------------------------------------------------- joint space
    @property
    def num_joints(self) -> int:
        """Q, the number of actuated joints."""
        return len(self.joint_names)

    @property
    def joint_limits(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(lower, upper)``, each (Q,) in rad or m (default dtype, CPU); ``±inf`` for continuous joints."""
        dtype = torch.get_default_dtype()
        return torch.as_tensor(self._space.lower, dtype=dtype), torch.as_tensor(self._space.upper, dtype=dtype)

    @property
    def velocity_limits(self) -> torch.Tensor:
        """(Q,) joint velocity limits from the URDF in rad/s or m/s (default dtype); ``inf`` where it gives none."""
        return torch.as_tensor(self._space.velocity, dtype=torch.get_default_dtype())

    @property
    def home(self) -> torch.Tensor:
        """(Q,) home configuration (default dtype, CPU)."""
        return torch.as_tensor(self._home, dtype=torch.get_default_dtype())

    def clip(self, q: torch.Tensor) -> torch.Tensor:
        """``q`` (..., Q) clamped into the joint limits; same dtype and device."""
        lower, upper = (torch.as_tensor(v, dtype=q.dtype, device=q.device)
                        for v in (self._space.lower, self._space.upper))
        return torch.clamp(q, lower, upper)

    def sample_configurations(self, n: int, generator: torch.Generator | None = None,
                              dtype: torch.dtype | None = None) -> torch.Tensor:
        """(n, Q) configurations uniform within the joint limits, continuous joints in [-pi, pi];
        coupled joints then follow their leaders (:meth:`couple`)."""
        dtype = dtype or torch.get_default_dtype()
        lower = np.where(np.isfinite(self._space.lower), self._space.lower, -math.pi)
        upper = np.where(np.isfinite(self._space.upper), self._space.upper, math.pi)
        u = torch.rand(n, self.num_joints, generator=generator, dtype=torch.float64)
        return self.couple(torch.as_tensor(lower) + u * torch.as_tensor(upper - lower)).to(dtype)

    def _check_couplings(self, couplings: dict[str, Coupling]) -> dict[str, Coupling]:
        """``couplings`` after checking that followers and leaders are actuated joints and no leader follows."""
        names = set(couplings) | {c.leader for c in couplings.values()}
        unknown = sorted(names - set(self.joint_names))
        if unknown:
            raise RedsdfError(f"coupled_joints names {unknown} that are not actuated joints of '{self.name}': use "
                              "robot.joint_names")
        chained = sorted(n for n, c in couplings.items() if c.leader in couplings)
        if chained:
            raise RedsdfError(f"coupled joints {chained} follow a leader that itself follows another joint: "
                              "couple them to the driving joint directly")
        index = [self.joint_names.index(n) for n in couplings]
        lower = np.maximum([c.lower for c in couplings.values()], self._space.lower[index])
        upper = np.minimum([c.upper for c in couplings.values()], self._space.upper[index])
        if np.any(lower > upper):
            bad = next(iter(np.asarray(list(couplings))[lower > upper]))
            raise RedsdfError(f"coupled joint '{bad}': its coupling's [lower, upper] misses the joint's limits: "
                              "fix the Coupling bounds")
        self._coupling = (torch.as_tensor(index, dtype=torch.long),
                          torch.as_tensor([self.joint_names.index(c.leader) for c in couplings.values()],
                                          dtype=torch.long),
                          *(torch.as_tensor(np.asarray(v, dtype=np.float64)) for v in (
                              [c.multiplier for c in couplings.values()], [c.dead_band for c in couplings.values()],
                              lower, upper)))
        return couplings

    def couple(self, q: torch.Tensor) -> torch.Tensor:
        """``q`` (..., Q) with every coupled joint set from its leader (see
        :class:`~redsdf.kinematics.chain.Coupling`); a new tensor of ``q``'s dtype and device,
        ``q`` itself when the robot has no couplings."""
        if not self.coupled_joints:
            return q
        follower, leader, multiplier, dead_band, lower, upper = (v.to(q.device) for v in self._coupling)
        value = multiplier.to(q.dtype) * (q[..., leader] - dead_band.to(q.dtype))
        coupled = q.clone()
        coupled[..., follower] = torch.clamp(value, lower.to(q.dtype), upper.to(q.dtype))
        return coupled

    # ---------------------------------------------------------------- tensors per dtype/device
    def _build_tensors(self, chain) -> _Tensors:
        dtype, device = chain.dtype, torch.device(chain.device)
        space = self._space
        frame_of_joint = {int(j): f for f, j in enumerate(chain.joint_indices.tolist()) if j >= 0}
        frames = [frame_of_joint[j] for j in range(len(frame_of_joint))]
        ancestor = np.zeros((len(frames), len(self.link_names)))
        for link, path in enumerate(chain.parents_indices):
            ancestor[:, link] = np.isin(frames, path.cpu().numpy())
        revolute = [chain.joint_type_indices[f].item() == 1 for f in frames]
        identity = space.select.shape[0] == space.select.shape[1] and np.array_equal(space.select, np.eye(len(frames)))
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)  # noqa: E731
        return _Tensors(
            chain=chain,
            select=as_t(space.select),
            offset=as_t(space.offset),
            base=None if self._base is None else as_t(self._base),
            lower=as_t(space.lower - LIMIT_TOLERANCE),
            upper=as_t(space.upper + LIMIT_TOLERANCE),
            joint_frame=torch.as_tensor(frames, dtype=torch.long, device=device),
            joint_axis=chain.axes.to(dtype=dtype, device=device),
            joint_revolute=torch.as_tensor(revolute, device=device),
            all_revolute=all(revolute),
            jacobian_select=None if identity else as_t(space.select),
            ancestor=as_t(ancestor),
            rows_linear=as_t(_ROWS_LINEAR),
            rows_offset=as_t(_ROWS_OFFSET),
        )

    def _tensors_for(self, dtype: torch.dtype, device: torch.device) -> _Tensors:
        key = (dtype, torch.device(device))
        if key not in self._tensors:
            with torch.inference_mode(False):  # cached tensors must stay usable with autograd
                chain = build_pk_chain(self._model, self._frozen, str(self._urdf_path), dtype, device)
                self._tensors[key] = self._build_tensors(chain)
        return self._tensors[key]

    def _check(self, q) -> tuple[torch.Tensor, _Tensors]:
        if not torch.is_tensor(q):
            q = torch.as_tensor(np.asarray(q, dtype=np.float64), dtype=torch.get_default_dtype())
        if not q.is_floating_point():
            q = q.to(torch.get_default_dtype())
        if q.ndim == 0 or q.shape[-1] != self.num_joints:
            raise RedsdfError(
                f"configuration has shape {tuple(q.shape)} but robot '{self.name}' has {self.num_joints} joints: "
                f"pass (..., {self.num_joints}) in the order of robot.joint_names"
            )
        t = self._tensors_for(q.dtype, q.device)
        # a value check like the fields' NaN checks: a caller that checked its state (ATACOM,
        # whose joint-limit rows pull a slightly outlying q back) turns it off for speed and compile
        if value_checks_enabled() and not bool(((q >= t.lower) & (q <= t.upper)).all()):
            self._refuse(q)
        return q, t

    def _refuse(self, q: torch.Tensor) -> None:
        flat = q.detach().reshape(-1, self.num_joints).cpu().double()
        if not bool(torch.isfinite(flat).all()):
            joint = self.joint_names[int(torch.nonzero(~torch.isfinite(flat))[0, 1])]
            raise RedsdfError(f"configuration contains NaN or inf (joint '{joint}'): pass finite joint values")
        lower, upper = torch.as_tensor(self._space.lower), torch.as_tensor(self._space.upper)
        outside = (flat < lower - LIMIT_TOLERANCE) | (flat > upper + LIMIT_TOLERANCE)
        row, col = (int(i) for i in torch.nonzero(outside)[0])
        raise RedsdfError(
            f"joint '{self.joint_names[col]}' = {float(flat[row, col]):.6g} is outside its limits "
            f"[{float(lower[col]):.6g}, {float(upper[col]):.6g}]: clip with robot.clip(q) or sample within "
            "robot.joint_limits"
        )

    # ---------------------------------------------------------------- kinematics
    def _poses(self, q: torch.Tensor, t: _Tensors) -> torch.Tensor:
        """(L, B, 4, 4) link poses (pytorch-kinematics' layout) for a checked ``q`` as (B, Q)."""
        q_chain = q.reshape(-1, self.num_joints) @ t.select.T + t.offset
        poses = t.chain.forward_kinematics_tensor(q_chain)
        return poses if t.base is None else t.base @ poses

    def fk(self, q: torch.Tensor) -> torch.Tensor:
        """Link poses in the world frame.

        Args:
            q: (..., Q) configuration in rad / m, order :attr:`joint_names`.

        Returns:
            (..., L, 4, 4) homogeneous link-to-world transforms, order :attr:`link_names`,
            same dtype and device as ``q``; differentiable with autograd.
        """
        q, t = self._check(q)
        return self._poses(q, t).transpose(0, 1).reshape(*q.shape[:-1], len(self.link_names), 4, 4)

    def surface_points(self, n_points: int = 64, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
        """The collision points in their links' frames, sampled once and cached per ``(n_points, seed)``.

        Returns:
            ``(link (P,) int64 index into link_names, local (P, 3) float64 in m)``.
        """
        link, local = self._points[self._surface_key(n_points, seed)]
        return torch.as_tensor(link), torch.as_tensor(local)

    def _surface_key(self, n_points: int, seed: int) -> tuple:
        """The key of the surface point set ``(n_points, seed)``, sampled on first use."""
        if n_points < 1:
            raise RedsdfError(f"n_points must be at least 1, got {n_points}")
        key = ("surface", int(n_points), int(seed))
        if key not in self._points:
            names = list(self.shapes)
            home = self._poses(torch.as_tensor(self._home), self._tensors_for(torch.float64, torch.device("cpu")))[:, 0]
            index = [self._link_index[n] for n in names]
            meshes = self.collision_meshes
            which, local = sample_surface_points([meshes[n] for n in names], home[index].numpy(), n_points, seed)
            self._points[key] = (np.asarray(index)[which], local)
        return key

    def collision_spheres(self, protrusion: float = 0.02) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Spheres covering every link's collision surface (see :mod:`.spheres`), built once per ``protrusion``.

        Args:
            protrusion: the most (m) a sphere may stick out of its link.

        Returns:
            ``(link (S,) int64 index into link_names, centre (S, 3) float64 in the link frame in m,
            radius (S,) float64 in m)``, grouped by link in the order of :attr:`shapes`.
        """
        key = self._spheres_key(protrusion)
        link, centre = self._points[key]
        return torch.as_tensor(link), torch.as_tensor(centre), torch.as_tensor(self._radii[key])

    def _spheres_key(self, protrusion: float) -> tuple:
        """The key of the covering spheres for ``protrusion``, built on first use."""
        key = ("spheres", float(protrusion))
        if key not in self._points:
            meshes = self.collision_meshes
            covers = {name: cover_with_spheres(meshes[name], protrusion) for name in self.shapes}
            link = np.concatenate([np.full(len(r), self._link_index[n]) for n, (_, r) in covers.items()])
            self._points[key] = (link, np.concatenate([c for c, _ in covers.values()]))
            self._radii[key] = np.concatenate([r for _, r in covers.values()])
        return key

    def _point_set(self, key: tuple, t: _Tensors) -> _PointSet:
        """The point set stored under ``key`` by :meth:`surface_points` or :meth:`collision_spheres`."""
        if key not in t.point_sets:
            link, local = self._points[key]
            links, k = np.unique(link, return_inverse=True)
            slot = np.zeros(len(link), dtype=np.int64)
            for group in range(len(links)):
                slot[k == group] = np.arange(int((k == group).sum()))
            homogeneous = np.zeros((len(links), 4, int(slot.max()) + 1))  # (K, 4, N)
            homogeneous[k, :3, slot] = local
            homogeneous[k, 3, slot] = 1.0
            device = t.select.device
            index = lambda a: torch.as_tensor(a, dtype=torch.long, device=device)  # noqa: E731
            with torch.inference_mode(False):
                t.point_sets[key] = _PointSet(
                    links=index(links), local=torch.as_tensor(homogeneous, dtype=t.select.dtype, device=device),
                    gather=index(k * homogeneous.shape[2] + slot),
                    mask=t.ancestor.T[index(link)][:, None, :].expand(-1, 3, -1).contiguous(),
                )
        return t.point_sets[key]

    def _posed_points(self, poses: torch.Tensor, ps: _PointSet) -> torch.Tensor:
        """(B, P, 3) points for link poses (L, B, 4, 4): one matrix product per carrying link."""
        links, batch = len(ps.links), poses.shape[1]
        posed = poses[ps.links, :, :3, :].reshape(links, batch * 3, 4) @ ps.local  # (K, B * 3, N)
        return posed.view(links, batch, 3, -1).permute(1, 0, 3, 2).reshape(batch, -1, 3)[:, ps.gather]

    def collision_points(self, q: torch.Tensor, n_points: int = 64, seed: int = 0) -> torch.Tensor:
        """Collision points on the link surfaces, spread evenly by area (see :mod:`.points`).

        Args:
            q: (..., Q) configuration in rad / m.
            n_points: P, the number of points.
            seed: selects the point set; the same ``(n_points, seed)`` always gives the same points.

        Returns:
            (..., P, 3) points in the world frame (m), same dtype and device as ``q``.
        """
        return self._positions(q, self._surface_key(n_points, seed))

    def sphere_centres(self, q: torch.Tensor, protrusion: float = 0.02) -> torch.Tensor:
        """Centres ``(..., S, 3)`` (m, world frame) of :meth:`collision_spheres` at ``q`` ``(..., Q)``,
        without the Jacobian of :meth:`sphere_centres_and_jacobian`."""
        return self._positions(q, self._spheres_key(protrusion))

    def _positions(self, q: torch.Tensor, key: tuple) -> torch.Tensor:
        """The points stored under ``key`` ``(..., P, 3)`` in the world frame at ``q`` ``(..., Q)``."""
        q, t = self._check(q)
        ps = self._point_set(key, t)
        return self._posed_points(self._poses(q, t), ps).reshape(*q.shape[:-1], len(ps.gather), 3)

    def collision_points_and_jacobian(self, q: torch.Tensor, n_points: int = 64,
                                      seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
        """Collision points and their Jacobian from one FK pass.

        The Jacobian is the analytic geometric one: for a point x on a link moved by revolute
        joint j with world axis z_j through o_j, dx/dq_j = z_j x (x - o_j); prismatic joints give
        z_j; mimic joints add their multiplier times their column to the leader's.

        Returns:
            ``(points (..., P, 3) in m, jacobian (..., P, 3, Q) in m/rad or m/m)``.
        """
        return self._points_and_jacobian(q, self._surface_key(n_points, seed))

    def sphere_centres_and_jacobian(self, q: torch.Tensor,
                                    protrusion: float = 0.02) -> tuple[torch.Tensor, torch.Tensor]:
        """Centres of :meth:`collision_spheres` and their Jacobian, as :meth:`collision_points_and_jacobian`.

        Returns:
            ``(centres (..., S, 3) in m, jacobian (..., S, 3, Q))``; the radii do not depend on ``q``.
        """
        return self._points_and_jacobian(q, self._spheres_key(protrusion))

    @staticmethod
    def _joint_columns(poses: torch.Tensor, t: _Tensors) -> tuple[torch.Tensor, torch.Tensor]:
        """Per chain joint, for link poses (L, B, 4, 4): ``(axis, constant)``, each (B, 3, C), such that
        a point x moved by joint c moves at ``axis_c x x + constant_c`` per unit joint velocity:
        revolute ``(z_c, o_c x z_c)``, prismatic ``(0, z_c)`` (world axis z_c through o_c)."""
        joint_frames = poses[t.joint_frame]  # (C, B, 4, 4)
        axis = torch.einsum("abij,aj->bia", joint_frames[..., :3, :3], t.joint_axis)  # (B, 3, C)
        origin = joint_frames[..., :3, 3].permute(1, 2, 0)  # (B, 3, C)
        if t.all_revolute:
            return axis, torch.linalg.cross(origin, axis, dim=1)
        constant = torch.linalg.cross(origin, axis * t.joint_revolute, dim=1) + axis * ~t.joint_revolute
        return axis * t.joint_revolute, constant

    def frame_jacobian(self, q: torch.Tensor, link: str,
                       offset: torch.Tensor | np.ndarray | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Pose and geometric Jacobian of a frame fixed to ``link``, e.g. a tool's tip.

        Args:
            q: (..., Q) configuration in rad / m.
            link: the carrying link, one of :attr:`link_names`.
            offset: (4, 4) pose of the frame in the link's frame (default identity).

        Returns:
            ``(pose (..., 4, 4) in the world frame, jacobian (..., 6, Q))``: rows 0-2 the velocity
            (m/s) of the frame's origin, rows 3-5 its angular velocity (rad/s), both in world
            axes, per unit joint velocity; same dtype and device as ``q``.
        """
        return self.fk_and_frame_jacobian(q, link, offset)[1:]

    def fk_and_frame_jacobian(self, q: torch.Tensor, link: str, offset: torch.Tensor | np.ndarray | None = None
                              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`fk` and :meth:`frame_jacobian` from one FK pass (a controller that also checks its
        links' collisions needs both at every configuration, and FK is most of their cost).

        Returns:
            ``(link poses (..., L, 4, 4), pose (..., 4, 4), jacobian (..., 6, Q))``, as the two methods give them.
        """
        if link not in self._link_index:
            raise RedsdfError(f"'{link}' is not a link of '{self.name}': use one of robot.link_names")
        q, t = self._check(q)
        poses = self._poses(q, t)
        index = self._link_index[link]
        pose = poses[index]  # (B, 4, 4)
        if offset is not None:
            pose = pose @ torch.as_tensor(np.asarray(offset), dtype=q.dtype, device=q.device)
        axis, constant = self._joint_columns(poses, t)
        moves = t.ancestor[:, index]  # (C,)
        linear = torch.linalg.cross(axis, pose[:, None, :3, 3].expand(-1, axis.shape[2], -1).transpose(1, 2),
                                    dim=1) + constant
        jacobian = torch.cat((linear, axis), dim=1) * moves
        if t.jacobian_select is not None:
            jacobian = jacobian @ t.jacobian_select
        lead = q.shape[:-1]
        links = poses.transpose(0, 1).reshape(*lead, len(self.link_names), 4, 4)
        return links, pose.reshape(*lead, 4, 4), jacobian.reshape(*lead, 6, self.num_joints)

    def _points_and_jacobian(self, q: torch.Tensor, key: tuple) -> tuple[torch.Tensor, torch.Tensor]:
        q, t = self._check(q)
        poses = self._poses(q, t)
        ps = self._point_set(key, t)
        points = self._posed_points(poses, ps)
        axis, constant = self._joint_columns(poses, t)
        # z x (x - o) = -[x]_x z + o x z = [-[x]_x, I] @ [z; o x z], with [x]_x the cross-product matrix.
        batch, size = points.shape[0], len(ps.gather)
        rows = torch.addmm(t.rows_offset, points.reshape(-1, 3), t.rows_linear)  # (B * P, 18), one GEMM
        jacobian = (rows.view(batch, size * 3, 6) @ torch.cat((axis, constant), dim=1)).view(batch, size, 3, -1)
        jacobian.mul_(ps.mask)
        if t.jacobian_select is not None:
            jacobian = jacobian @ t.jacobian_select
        lead = q.shape[:-1]
        return points.reshape(*lead, size, 3), jacobian.reshape(*lead, size, 3, self.num_joints)

    def point_jacobian(self, q: torch.Tensor, n_points: int = 64, seed: int = 0) -> torch.Tensor:
        """(..., P, 3, Q) Jacobian of :meth:`collision_points` with respect to ``q``."""
        return self.collision_points_and_jacobian(q, n_points, seed)[1]

    # ---------------------------------------------------------------- meshes and collisions
    @property
    def collision_meshes(self) -> dict[str, trimesh.Trimesh]:
        """Each geometry-carrying link's collision shapes as one mesh in its link frame (m)."""
        if self._meshes is None:
            self._meshes = link_meshes(self.shapes)
        return self._meshes

    def _single_poses(self, q) -> np.ndarray:
        q = torch.as_tensor(q).detach().to("cpu", torch.float64)
        if q.ndim != 1:
            raise RedsdfError(f"expected one configuration of shape ({self.num_joints},), got "
                              f"{tuple(q.shape)}: loop over a batch")
        return self.fk(q).numpy()

    def posed_link_meshes(self, q: torch.Tensor) -> dict[str, trimesh.Trimesh]:
        """Collision meshes of all geometry-carrying links posed at one configuration ``q`` (Q,).

        Returns new meshes in the world frame (m), keyed by link name.
        """
        poses = self._single_poses(q)
        return {n: m.copy().apply_transform(poses[self._link_index[n]]) for n, m in self.collision_meshes.items()}

    @property
    def collision_checker(self):
        """The :class:`~redsdf.kinematics.collision.SelfCollisionChecker` (built on first use)."""
        if self._checker is None:
            from redsdf.kinematics.collision import SelfCollisionChecker

            self._checker = SelfCollisionChecker(self.shapes, self._parent, self._link_index,
                                                 self._single_poses(self._home), allowed_pairs=self._allowed_pairs)
        return self._checker

    def self_collision_pairs(self, q: torch.Tensor) -> list[tuple[str, str]]:
        """Link pairs in contact at one configuration ``q`` (Q,), by the rule in :mod:`.collision`."""
        return self.collision_checker.colliding_pairs(self._single_poses(q))

    def self_collision(self, q: torch.Tensor) -> bool:
        """Whether one configuration ``q`` (Q,) puts two checked links in contact."""
        return bool(self.self_collision_pairs(q))


def load_robot(name: str, **overrides) -> Robot:
    """A named model: ``"panda"`` (Q=8: 7 arm joints + finger, the second finger mimics it),
    ``"panda_arm"`` (Q=7, fingers fixed open), ``"tiago"`` (Q=46: torso lift, head, arm, the
    Hey5 hand's three motors and the 33 finger joints they drive, see :attr:`Robot.coupled_joints`;
    wheels fixed), ``"iiwa"`` or ``"human"`` (36 joints, z-up, soles on z=0). Needs the pip
    extra named in the error if its package is missing.

    Args:
        name: the model name.
        overrides: keyword arguments of :meth:`Robot.from_urdf` replacing the model's defaults.
    """
    path, spec = model_urdf(name)
    options = {"fixed_joints": dict(spec.fixed_joints), "base_pose": spec.base_pose, "home": dict(spec.home),
               "allowed_pairs": spec.allowed_pairs, "coupled_joints": dict(spec.coupled_joints)} | overrides
    return Robot.from_urdf(path, **options)
