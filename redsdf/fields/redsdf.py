"""The rigid ReDSDF: a learned signed distance regularised towards a far-field prior.

    d(x, q) = (1 - σ) f(x, q) + σ g(x),   σ = sigmoid(α (||x - x_c|| - ρ)),

where f is an MLP, α > 0 and ρ > 0 come from a small head on the MLP's trunk (so they may
depend on x and q; bounds and parameterisation in :mod:`redsdf.fields.gate`), and g is the
far-field prior:

    "box"    signed distance to the object's oriented bounding box (default). The object lies
             inside the box, so outside it g never exceeds the true distance: far from the
             object d tends to a lower bound, the safe direction for a constraint.
    "sphere" ||x - x_c|| - r, with r the bounding radius about x_c: also a lower bound, looser.
    "point"  ||x - x_c||, the paper's choice; it overestimates far away by up to about r.

The gate is bounded, so beyond rho_max the prior takes over at a guaranteed rate whatever the
network learned, and the network's input is pulled back onto a ball about x_c, so f stays
bounded and (1 - σ) f vanishes far away: the far field is the prior's.

x is normalised as (x - x_c) / r before the network, and f is scaled by r, so the same
hyper-parameters work for objects of any size. Units are metres throughout. A rigid field may
also take a configuration q as extra network input; an articulated object is better learned
link by link (:class:`redsdf.fields.kinematic.KinematicReDSDF`).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
from torch import nn

from redsdf.errors import RedsdfError
from redsdf.fields.config import EncodingConfig, GateConfig, NetworkConfig, as_config
from redsdf.fields.encoding import GridFeatures
from redsdf.fields.gate import GatedField, blend
from redsdf.fields.primitives import Box

#: the priors of a rigid field (a kinematic field's is "links", its posed link boxes)
FAR_FIELDS = ("box", "sphere", "point")


def _floats(values: Any) -> Any:
    """Nested sequences (or a tensor) of numbers as nested lists of floats; None stays None."""
    return None if values is None else torch.as_tensor(values, dtype=torch.float64).tolist()


class ReDSDF(GatedField):
    """Regularized deep signed distance field (Liu et al., IROS 2022) of a rigid object, with a
    conservative far field.

    Args:
        centre: x_c (3,) in metres; any sign.
        bounding_radius: r (m), radius about x_c that encloses the object (normalises inputs).
        box_center, box_half_extents, box_rotation: (3,), (3,), (3, 3) the oriented bounding box
            (m; rotation columns are the box axes) for ``far_field="box"``.
        q_dim: configuration variables fed to the network beside x (0 for a rigid object).
        far_field: "box" | "sphere" | "point", see the module docstring.
        grid_bounds: ((3,), (3,)) the world box (m) the feature grids cover, if
            ``encoding.grid_levels`` (default: the cube of half-side r about x_c).
        network: the trunk's ``hidden`` x ``layers``; encoding: Fourier features and feature
            grids; gate: the gate's bounds and start (:mod:`redsdf.fields.config`; a dataclass
            or its plain dict, None for the defaults).
    """

    def __init__(self, centre: Sequence[float], bounding_radius: float,
                 box_center: Sequence[float] | None = None, box_half_extents: Sequence[float] | None = None,
                 box_rotation: Sequence[Sequence[float]] | None = None, q_dim: int = 0, far_field: str = "box",
                 grid_bounds: Sequence[Sequence[float]] | None = None,
                 network: NetworkConfig | Mapping | None = None, encoding: EncodingConfig | Mapping | None = None,
                 gate: GateConfig | Mapping | None = None):
        network, encoding = as_config(NetworkConfig, network), as_config(EncodingConfig, encoding)
        gate = as_config(GateConfig, gate)
        if far_field == "links":
            raise RedsdfError("far_field='links' is the prior of a kinematic field: build a KinematicReDSDF "
                              "(train on a robot dataset)", params=("far_field",))
        if far_field not in FAR_FIELDS:
            raise RedsdfError(f"unknown far_field '{far_field}': choose one of {', '.join(FAR_FIELDS)}",
                              params=("far_field",))
        if far_field == "box" and (box_center is None or box_half_extents is None):
            raise RedsdfError("far_field='box' needs box_center and box_half_extents (the oriented bounding box)",
                              params=("far_field",))
        super().__init__(centre, bounding_radius, q_dim, network, encoding, gate)
        self.far_field = far_field
        self._box = {"box_center": _floats(box_center), "box_half_extents": _floats(box_half_extents),
                     "box_rotation": _floats(box_rotation)}
        self._grid_bounds = _floats(grid_bounds)
        self.box = (Box(box_center, box_half_extents,
                        None if box_rotation is None else torch.tensor(box_rotation, dtype=torch.float32))
                    if far_field == "box" else None)
        self.grid = None
        width_in = self.features.out_dim(3) + self.q_dim
        if encoding.grid_levels:
            lower, upper = ((torch.tensor(grid_bounds, dtype=torch.float32) - self.centre) / self.radius
                            if grid_bounds is not None else (-torch.ones(3), torch.ones(3)))
            self.grid = GridFeatures(lower.tolist(), upper.tolist(), levels=encoding.grid_levels,
                                     max_resolution=encoding.grid_max_resolution, features=encoding.grid_features)
            width_in += self.grid.out_dim()
        hidden = network.hidden
        trunk: list[nn.Module] = []
        for i in range(network.layers):
            trunk += [nn.Linear(width_in if i == 0 else hidden, hidden), nn.SiLU()]
        self.trunk = nn.Sequential(*trunk)
        self.distance_head = nn.Linear(hidden, 1)
        self.gate_head = nn.Sequential(nn.Linear(hidden, 32), nn.SiLU(), nn.Linear(32, 2))
        self.gate.init_head(self.gate_head[-1])

    def geometry_config(self) -> dict:
        return {**super().geometry_config(), **self._box, "far_field": self.far_field,
                "grid_bounds": self._grid_bounds}

    def grid_parameters(self) -> list[nn.Parameter]:
        """The feature-grid tables (trained with a larger learning rate), empty without grids."""
        return [] if self.grid is None else list(self.grid.parameters())

    def screened_distance(self, x: torch.Tensor, q: torch.Tensor | None = None, cutoff: float = 0.2) -> torch.Tensor:
        """:meth:`distance` ``(...)`` (m) where the far-field prior g is at most ``cutoff`` (m), and g
        elsewhere: the network runs only near the object.

        The "box" and "sphere" priors are lower bounds of the true distance, and far from the
        object the learned d tends to them, so beyond ``cutoff`` g is a safe stand-in for d. A
        "point" prior is no lower bound, so such a field is exact everywhere."""
        if self.far_field == "point":
            return self.distance(x, q)
        prior = self.far_prior(x)
        near = prior <= cutoff
        d = prior.clone()
        q_near = None if q is None else q.to(x).expand(*near.shape, q.shape[-1])[near]
        d[near] = self.components(x[near], q_near)["d"]
        return d

    def far_bound(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        """The far-field prior g ``(...)`` (m), which :meth:`screened_distance` returns beyond the
        cutoff; the exact distance with a "point" prior."""
        return self.distance(x, q) if self.far_field == "point" else self.far_prior(x)

    def far_prior(self, x: torch.Tensor) -> torch.Tensor:
        """The far-field prior g(x) (...) in metres at points ``x`` (..., 3)."""
        if self.far_field == "box":
            return self.box.distance(x)
        r = torch.linalg.vector_norm(x - self.centre.to(x), dim=-1)
        return r - self.radius if self.far_field == "sphere" else r

    def components(self, x: torch.Tensor, q: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """All parts of the model at ``x`` (..., 3) (configuration ``q`` (..., Q)), each (...): the
        distance d, the network's f, the prior g (m), the gate σ, its sharpness α (1/m) and radius ρ (m)."""
        local = (x - self.centre.to(x)) / self.radius
        # the network sees x pulled back onto a ball of radius input_clip (units of r): f stays
        # bounded far away, so (1 - σ) f vanishes there and d tends to the prior g
        clipped = self.gate.clip(local)
        h = self.features(clipped)
        if self.grid is not None:
            h = torch.cat([h, self.grid(clipped)], dim=-1)
        if self.q_dim:
            h = torch.cat([h, q.to(x).expand(*x.shape[:-1], self.q_dim)], dim=-1)
        h = self.trunk(h)
        alpha, rho = self.gate.sharpness_and_radius(self.gate_head(h), self.radius)
        sigma = self.gate.weight(torch.linalg.vector_norm(local, dim=-1) * self.radius, alpha, rho)
        g = self.far_prior(x)
        f = self.distance_head(h).squeeze(-1) * self.radius
        return {"d": blend(f, g, sigma), "f": f, "g": g, "sigma": sigma, "alpha": alpha, "rho": rho}
