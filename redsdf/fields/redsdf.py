"""The ReDSDF model: a learned signed distance regularised towards a far-field prior.

    d(x, q) = (1 - σ) f(x, q) + σ g(x),   σ = sigmoid(α (||x - x_c|| - ρ)),

where f is an MLP, α > 0 and ρ > 0 come from a small head on the MLP's trunk (so they may
depend on x and q), and g is the far-field prior:

    "box"    signed distance to the object's oriented bounding box (default). The object lies
             inside the box, so outside it g never exceeds the true distance: far from the
             object d tends to a lower bound, the safe direction for a constraint.
    "sphere" ||x - x_c|| - r, with r the bounding radius about x_c: also a lower bound, looser.
    "point"  ||x - x_c||, the paper's choice; it overestimates far away by up to about r.
    "links"  (articulated objects) the minimum over links of the signed distance to each posed
             link's oriented bounding box: a lower bound for each configuration q
             (:mod:`redsdf.fields.kinematic`).

An articulated field built with ``kinematics`` is a union of per-link ReDSDFs. The object is a
union of rigid links, so its distance is the minimum over links of each link's distance, a
function of the point in that link's frame x_l (forward kinematics at q) alone:

    d(x, q) = min_l d_l(x_l),   d_l = (1 - σ_l) f_l(x_l) + σ_l box_l(x_l),
    f_l = box_l + r_l h_l,      σ_l = sigmoid(α_l (||x_l - c_l|| - ρ_l)),

each link with its own network h_l, α_l, ρ_l (:mod:`redsdf.fields.linkwise`), centre c_l and
length unit r_l (its bounding box's centre and half-diagonal), and its box as prior. h_l starts
at zero, so every link starts at a lower bound of its own distance and the minimum picks the
nearest link; trained from the union's labels, a link whose network started too high would
never be the minimum and never learn. Every link
field is learned once for all configurations, so accuracy carries over to poses never seen in
training, and the far field tends to min_l box_l, a lower bound for every q.

The gate is bounded, α ≥ alpha_min and rho_min ≤ ρ ≤ rho_max, so beyond rho_max the prior takes over
at a guaranteed rate whatever the network learned; the network's input is pulled back onto a
ball about x_c, so f stays bounded and (1 - σ) f vanishes far away. Without the bounds the
learned gate went soft far from the object (α ≈ 3 / m) and 4 % of the builtin table's far
shell (0.5-3 m) was overestimated by more than 1 cm; with them (and the loss's overestimate
weight), 0.03 % after the same 3000 steps.

x is normalised as (x - x_c) / r before the network, and f is scaled by r,
so the same hyper-parameters work for objects of any size. Units are metres throughout.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.encoding import FourierFeatures, GridFeatures
from redsdf.fields.kinematic import LinkFrames
from redsdf.fields.linkwise import linkwise_mlp
from redsdf.fields.primitives import Box

FAR_FIELDS = ("box", "sphere", "point", "links")


class ReDSDF(DistanceField):
    """Regularized deep signed distance field (Liu et al., IROS 2022), with a conservative far field.

    Args:
        centre: x_c (3,) in metres; any sign. For articulated objects a fixed point of the root.
        bounding_radius: r (m), radius about x_c that encloses the object (normalises inputs).
        box_center, box_half_extents, box_rotation: the oriented bounding box for ``far_field="box"``.
        q_dim: number of configuration variables (0 for a rigid object).
        hidden, layers: width and number of hidden layers of the trunk.
        fourier_frequencies: octaves of Fourier features of the normalised x (0 disables them).
        far_field: "box" | "sphere" | "point" | "links", see the module docstring.
        rho_init, alpha_init: initial gate radius (in units of r) and sharpness (per unit of r).
        alpha_min, rho_min, rho_max: bounds on the gate (per unit of r, units of r; rho_max None:
            unbounded ρ). With alpha_min and rho_max, σ ≥ sigmoid(alpha_min (||x - x_c|| / r - rho_max)):
            beyond rho_max the prior takes over at least that fast, whatever the network learned.
            rho_min > 0 keeps the network in charge out to rho_min radii whatever the gate learns
            (0 by default: on the builtin table, ρ ≥ r cost 1.3 mm near-surface MAE at 1,270 steps).
        input_clip: radius (units of r) of the ball the network's input is projected onto.
        grid_levels: levels of multi-resolution feature grids added to the input (0: none);
            grid_max_resolution cells along the longest side at the finest level,
            grid_features values per vertex, grid_bounds ((3,), (3,)) the world box (m) the
            grids cover (default: the cube of half-side r about x_c).
        kinematics: for articulated objects, the :class:`LinkFrames` arguments (robot, links and
            per-link boxes, see :func:`redsdf.fields.kinematic.link_boxes`): the field is then the
            union of per-link ReDSDFs (module docstring), ``hidden`` and ``layers`` the size of
            each link's network, and the gate bounds in units of each link's r_l.
    """

    def __init__(self, centre: Sequence[float], bounding_radius: float,
                 box_center: Sequence[float] | None = None, box_half_extents: Sequence[float] | None = None,
                 box_rotation: Sequence[Sequence[float]] | None = None, q_dim: int = 0,
                 hidden: int = 128, layers: int = 4, fourier_frequencies: int = 6,
                 far_field: str = "box", rho_init: float = 1.3, alpha_init: float = 10.0,
                 alpha_min: float = 8.0, rho_min: float = 0.0, rho_max: float | None = 1.6,
                 input_clip: float = 2.0, grid_levels: int = 0, grid_max_resolution: int = 128,
                 grid_features: int = 4, grid_bounds: Sequence[Sequence[float]] | None = None,
                 kinematics: dict | None = None):
        super().__init__()
        if far_field not in FAR_FIELDS:
            raise RedsdfError(f"unknown far_field '{far_field}': choose one of {', '.join(FAR_FIELDS)}")
        if not bounding_radius > 0:
            raise RedsdfError(f"bounding_radius must be positive, got {bounding_radius}")
        if far_field == "box" and (box_center is None or box_half_extents is None):
            raise RedsdfError("far_field='box' needs box_center and box_half_extents (the oriented bounding box)")
        if kinematics is not None and grid_levels:
            raise RedsdfError("feature grids cover a fixed box of space: use them without kinematics (grid_levels=0)")
        if far_field == "links" and kinematics is None:
            raise RedsdfError("far_field='links' needs the kinematics of an articulated object: train on a robot dataset")
        if kinematics is not None and far_field != "links":
            raise RedsdfError(f"a kinematic field's prior is its links' boxes, not far_field='{far_field}': "
                              "use --far-field links (or auto), or --no-kinematics")
        self.config = {
            "centre": [float(c) for c in centre], "bounding_radius": float(bounding_radius),
            "box_center": None if box_center is None else [float(c) for c in box_center],
            "box_half_extents": None if box_half_extents is None else [float(h) for h in box_half_extents],
            "box_rotation": None if box_rotation is None else [[float(v) for v in row] for row in box_rotation],
            "q_dim": int(q_dim), "hidden": int(hidden), "layers": int(layers),
            "fourier_frequencies": int(fourier_frequencies), "far_field": far_field,
            "rho_init": float(rho_init), "alpha_init": float(alpha_init),
            "alpha_min": float(alpha_min), "rho_min": float(rho_min), "rho_max": None if rho_max is None else float(rho_max), "input_clip": float(input_clip),
            "grid_levels": int(grid_levels), "grid_max_resolution": int(grid_max_resolution),
            "grid_features": int(grid_features),
            "grid_bounds": None if grid_bounds is None else [[float(v) for v in corner] for corner in grid_bounds],
            "kinematics": None if kinematics is None else dict(kinematics),
        }
        self.input_clip = float(input_clip)
        self.alpha_min, self.rho_max = float(alpha_min), (None if rho_max is None else float(rho_max))
        self.rho_min = float(rho_min)
        if not 0 <= self.rho_min < rho_init < (math.inf if rho_max is None else rho_max):
            raise RedsdfError(f"the gate radius needs 0 <= rho_min < rho_init < rho_max, got {rho_min}, {rho_init}, {rho_max}")
        self.q_dim = int(q_dim)
        self.far_field = far_field
        self.radius = float(bounding_radius)
        self.register_buffer("centre", torch.tensor(self.config["centre"], dtype=torch.float32))
        self.box = (Box(box_center, box_half_extents,
                        None if box_rotation is None else torch.tensor(box_rotation, dtype=torch.float32))
                    if far_field == "box" else None)
        self.features = FourierFeatures(fourier_frequencies)
        self.links = None if kinematics is None else LinkFrames(**kinematics)
        self.grid = None
        if self.links is not None:
            n_links = len(self.links.links)
            self.trunk = linkwise_mlp(n_links, [self.features.out_dim(3)] + [hidden] * layers, activate_last=True)
            self.distance_head = linkwise_mlp(n_links, [hidden, 1], activate_last=False)
            self.gate_head = linkwise_mlp(n_links, [hidden, 2], activate_last=False)
            nn.init.zeros_(self.distance_head[-1].weight)
            nn.init.zeros_(self.distance_head[-1].bias)
        else:
            width_in = self.features.out_dim(3) + self.q_dim
            if grid_levels:
                lower, upper = ((torch.tensor(grid_bounds, dtype=torch.float32) - self.centre) / self.radius
                                if grid_bounds is not None else (-torch.ones(3), torch.ones(3)))
                self.grid = GridFeatures(lower.tolist(), upper.tolist(), levels=grid_levels,
                                         max_resolution=grid_max_resolution, features=grid_features)
                width_in += self.grid.out_dim()
            trunk: list[nn.Module] = []
            for i in range(layers):
                trunk += [nn.Linear(width_in if i == 0 else hidden, hidden), nn.SiLU()]
            self.trunk = nn.Sequential(*trunk)
            self.distance_head = nn.Linear(hidden, 1)
            self.gate_head = nn.Sequential(nn.Linear(hidden, 32), nn.SiLU(), nn.Linear(32, 2))
        nn.init.zeros_(self.gate_head[-1].weight)
        with torch.no_grad():  # softplus(b) = init value at the start
            rho_raw = (_inv_softplus(rho_init - rho_min) if rho_max is None
                       else math.log((rho_init - rho_min) / (rho_max - rho_init)))
            self.gate_head[-1].bias.copy_(torch.tensor([_inv_softplus(alpha_init - alpha_min), rho_raw]))

    def gate_parameters(self) -> list[nn.Parameter]:
        """Parameters of the α/ρ head (trained with a larger learning rate)."""
        return list(self.gate_head.parameters())

    def grid_parameters(self) -> list[nn.Parameter]:
        """The feature-grid tables (trained with a larger learning rate), empty without grids."""
        return [] if self.grid is None else list(self.grid.parameters())

    @property
    def has_link_poses(self) -> bool:
        return self.links is not None

    def _kinematics(self) -> LinkFrames:
        if self.links is None:
            raise RedsdfError("this field has no kinematics: only fields trained on robot datasets have link poses")
        return self.links

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """World-to-link transforms ``(..., L, 3, 4)`` at configurations ``q`` ``(..., Q)`` (kinematic fields)."""
        return self._kinematics().poses(q)

    def distance_at_poses(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        self._kinematics()
        return self._link_components(x, poses)["d"]

    def screened_distance(self, x: torch.Tensor, q: torch.Tensor | None = None, cutoff: float = 0.2) -> torch.Tensor:
        """:meth:`distance` ``(...)`` (m) where the far-field prior g is at most ``cutoff`` (m); elsewhere g,
        or for kinematic fields a lower bound of it beyond ``cutoff``, the distance to the nearest
        link's bounding ball where that exceeds ``cutoff``.

        g is a lower bound of the true distance for the "box", "sphere" and "links" priors (a
        "point" prior is not, so such fields are exact everywhere), and far from the object the
        learned d tends to it: at HRI's arm spheres in random configurations (a one-off check,
        not a benchmark) beyond 0.2 m of the builtin human's link boxes d - g lay in
        [-0.03, 1.5] mm, and beyond the builtin table's box in [-2.5, 60] mm (its box holds the
        space under the top); about 5 % of the spheres were near enough for the networks.
        ``tests/envs/test_tasks.py`` checks the screened HRI rows against the exact ones."""
        if self.far_field == "point":
            return self.distance(x, q)
        if self.links is None:
            prior = self.far_prior(x)
            near = prior <= cutoff
            d = prior.clone()
            q_near = None if q is None else q.to(x).expand(*near.shape, q.shape[-1])[near]
            d[near] = self.components(x[near], q_near)["d"]
            return d
        poses = self._distinct_link_poses(q)
        # the links' bounding balls screen first: beyond cutoff of every ball, beyond it of every box
        ball = self.links.ball_distances(x, poses).amin(-1)
        close = ball <= cutoff
        offset = self._box_offsets(x.expand(*ball.shape, 3)[close],
                                   poses.expand(*ball.shape, *poses.shape[-3:])[close])
        prior = self.links.box_distances(offset).amin(-1)
        near = prior <= cutoff
        values = prior.clone()  # copies, so that autograd keeps the minima it differentiates
        values[near] = self._offset_components(offset[near])["d"]
        d = ball.clone()
        d[close] = values
        return d

    def _distinct_link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """:meth:`link_poses` ``(..., L, 3, 4)`` of ``q`` ``(..., Q)``, its forward kinematics run once per
        distinct configuration (a shield's rollouts share one per checked time) unless q needs
        its gradient, which every row then gets on its own."""
        if q.requires_grad and torch.is_grad_enabled():
            return self.link_poses(q)
        distinct, inverse = torch.unique(q.reshape(-1, q.shape[-1]), dim=0, return_inverse=True)
        poses = self.link_poses(distinct)[inverse]
        return poses.reshape(*q.shape[:-1], *poses.shape[-3:])

    def far_prior(self, x: torch.Tensor) -> torch.Tensor:
        """The far-field prior g(x) (...) in metres of a rigid field (kinematic fields: see
        :meth:`components`' "g")."""
        if self.far_field == "box":
            return self.box.distance(x)
        r = torch.linalg.vector_norm(x - self.centre.to(x), dim=-1)
        return r - self.radius if self.far_field == "sphere" else r

    def _clip(self, v: torch.Tensor) -> torch.Tensor:
        """Pull vectors ``v`` (..., 3) (units of r) back onto the ball of radius input_clip."""
        return v * (self.input_clip / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp(min=self.input_clip))

    def _gate(self, raw: torch.Tensor, radius) -> tuple[torch.Tensor, torch.Tensor]:
        """Sharpness α (1/m) and radius ρ (m) from the gate head's raw output ``raw`` (..., 2),
        within the bounds, for the length unit ``radius`` (m; a float or broadcastable tensor)."""
        raw_alpha, raw_rho = raw.unbind(-1)
        alpha = (self.alpha_min + nn.functional.softplus(raw_alpha)) / radius
        rho_unit = self.rho_min + (nn.functional.softplus(raw_rho) if self.rho_max is None
                                   else (self.rho_max - self.rho_min) * torch.sigmoid(raw_rho))
        return alpha, rho_unit * radius

    def components(self, x: torch.Tensor, q: torch.Tensor | None = None,
                   poses: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """All parts of the model at ``x`` (..., 3), each (...): the distance d, the network's f,
        the prior g (m), the gate σ, its sharpness α (1/m) and radius ρ (m). For kinematic
        fields f, σ, α and ρ are those of the nearest link, whose index is ``"link"``.

        Kinematic fields accept precomputed ``poses`` (``link_poses(q)``, broadcastable to x's
        leading dimensions) in place of q; training passes them to skip the FK per step."""
        if self.links is not None:
            return self._link_components(x, self.link_poses(q) if poses is None else poses)
        local = (x - self.centre.to(x)) / self.radius
        # the network sees x pulled back onto a ball of radius input_clip (units of r): f stays
        # bounded far away, so (1 - σ) f vanishes there and d tends to the prior g
        clipped = self._clip(local)
        h = self.features(clipped)
        if self.grid is not None:
            h = torch.cat([h, self.grid(clipped)], dim=-1)
        if self.q_dim:
            h = torch.cat([h, q.to(x).expand(*x.shape[:-1], self.q_dim)], dim=-1)
        h = self.trunk(h)
        alpha, rho = self._gate(self.gate_head(h), self.radius)
        sigma = torch.sigmoid(alpha * (torch.linalg.vector_norm(local, dim=-1) * self.radius - rho))
        g = self.far_prior(x)
        f = self.distance_head(h).squeeze(-1) * self.radius
        d = (1.0 - sigma) * f + sigma * g
        return {"d": d, "f": f, "g": g, "sigma": sigma, "alpha": alpha, "rho": rho}

    def _box_offsets(self, x: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """``x`` (..., 3) from each link box's centre, in the link's frame (..., L, 3) (m)."""
        return LinkFrames.local(x, poses) - self.links.box_centers.to(x)

    def _link_components(self, x: torch.Tensor, poses: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`components` of a kinematic field: per-link ReDSDFs, the nearest one wins."""
        return self._offset_components(self._box_offsets(x, poses))

    def _offset_components(self, offset: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`components` of a kinematic field from the points' :meth:`_box_offsets` (..., L, 3)."""
        frames = self.links
        radii = frames.link_radii.to(offset)
        lead, n_links = offset.shape[:-2], offset.shape[-2]
        # the links' networks act on (L, N, features), each on its link's clipped input
        h = self.features(self._clip(offset / radii[:, None]).reshape(-1, n_links, 3).transpose(0, 1))
        h = self.trunk(h)
        g = frames.box_distances(offset)
        # each link's network corrects its box distance, from zero at the start: every link
        # starts at a lower bound of its own distance, so the minimum picks the right link
        f = g + self.distance_head(h).squeeze(-1).transpose(0, 1).reshape(*lead, n_links) * radii
        alpha, rho = self._gate(self.gate_head(h).transpose(0, 1).reshape(*lead, n_links, 2), radii)
        sigma = torch.sigmoid(alpha * (torch.linalg.vector_norm(offset, dim=-1) - rho))
        d = (1.0 - sigma) * f + sigma * g
        d_min, nearest = d.min(dim=-1)

        def at_nearest(v: torch.Tensor) -> torch.Tensor:
            return v.gather(-1, nearest.unsqueeze(-1)).squeeze(-1)

        return {"d": d_min, "f": at_nearest(f), "g": g.amin(dim=-1), "sigma": at_nearest(sigma),
                "alpha": at_nearest(alpha), "rho": at_nearest(rho), "link": nearest}

    def distance(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        return self.components(x, q)["d"]


def _inv_softplus(y: float) -> float:
    return y + math.log(-math.expm1(-y))
