"""The bounded gate that blends a learned distance into a far-field prior, shared by both ReDSDFs.

    d = (1 - σ) f + σ g,   σ = sigmoid(α (||x - x_c|| - ρ)),

with f the network's distance, g the prior (a lower bound of the true distance), and α > 0
(1/m), ρ > 0 (m) read from two raw outputs of a small head of the network:

    α = (alpha_min + softplus(a)) / r,
    ρ = r (rho_min + (rho_max - rho_min) sigmoid(b))      (rho_max None: rho_min + softplus(b)),

r the length unit (a rigid field's bounding radius; each link's half-diagonal in a kinematic
field). The head's last layer starts with zero weights and the bias that gives alpha_init and
rho_init, so the gate starts the same for every point.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Sequence

import torch
from torch import nn

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.config import EncodingConfig, GateConfig, NetworkConfig
from redsdf.fields.encoding import FourierFeatures


def blend(f: torch.Tensor, g: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """The ReDSDF distance (1 - σ) f + σ g (m) of the network's ``f``, the prior ``g`` and the gate ``sigma``."""
    return (1.0 - sigma) * f + sigma * g


class BoundedGate:
    """The gate arithmetic of one :class:`GateConfig` (no parameters: the gate head belongs to the field)."""

    def __init__(self, config: GateConfig):
        self.config = config

    def init_head(self, layer: nn.Module) -> None:
        """Zero the weights of the gate head's last ``layer`` (outputs (..., 2)) and set its bias to
        the raw values of alpha_init and rho_init."""
        c = self.config
        rho_raw = (_inv_softplus(c.rho_init - c.rho_min) if c.rho_max is None
                   else math.log((c.rho_init - c.rho_min) / (c.rho_max - c.rho_init)))
        nn.init.zeros_(layer.weight)
        with torch.no_grad():
            layer.bias.copy_(torch.tensor([_inv_softplus(c.alpha_init - c.alpha_min), rho_raw]))

    def sharpness_and_radius(self, raw: torch.Tensor, unit: float | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """α (1/m) and ρ (m), each (...), from the head's raw output ``raw`` (..., 2), within the
        bounds, for the length unit ``unit`` (m; a float or a tensor broadcastable to (...))."""
        c = self.config
        raw_alpha, raw_rho = raw.unbind(-1)
        alpha = (c.alpha_min + nn.functional.softplus(raw_alpha)) / unit
        rho_unit = c.rho_min + (nn.functional.softplus(raw_rho) if c.rho_max is None
                                else (c.rho_max - c.rho_min) * torch.sigmoid(raw_rho))
        return alpha, rho_unit * unit

    @staticmethod
    def weight(distance: torch.Tensor, alpha: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
        """σ = sigmoid(α (distance - ρ)) (...) at ``distance`` (m) from the gate's centre."""
        return torch.sigmoid(alpha * (distance - rho))

    def clip(self, v: torch.Tensor) -> torch.Tensor:
        """Vectors ``v`` (..., 3) (length units) pulled back onto the ball of radius input_clip."""
        radius = self.config.input_clip
        return v * (radius / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp(min=radius))


class GatedField(DistanceField):
    """What both ReDSDFs share: the centre x_c and length unit r, the gate, the Fourier features,
    the gate head's learning-rate group and the plain config a field file stores.

    Subclasses build ``trunk``, ``distance_head`` and ``gate_head`` (its last layer initialised
    by :meth:`BoundedGate.init_head`), implement :meth:`components` and list their geometry in
    :meth:`geometry_config`.

    Args:
        centre: x_c (3,) in metres; any sign.
        bounding_radius: r (m), the radius about x_c that encloses the object.
        q_dim: number of configuration variables (0 for a rigid object).
        network, encoding, gate: the hyper-parameters (a dataclass, or its plain dict).
    """

    #: the far-field prior: "box", "sphere", "point" (rigid fields) or "links" (kinematic fields)
    far_field: str

    def __init__(self, centre: Sequence[float], bounding_radius: float, q_dim: int, network: NetworkConfig,
                 encoding: EncodingConfig, gate: GateConfig):
        super().__init__()
        if not bounding_radius > 0:
            raise RedsdfError(f"bounding_radius must be positive, got {bounding_radius}", params=("bounding_radius",))
        self.network, self.encoding, self.gate = network, encoding, BoundedGate(gate)
        self.q_dim = int(q_dim)
        self.radius = float(bounding_radius)
        self._centre = [float(c) for c in centre]
        self.register_buffer("centre", torch.tensor(self._centre, dtype=torch.float32))
        self.features = FourierFeatures(encoding.fourier_frequencies)

    def geometry_config(self) -> dict:
        """The constructor's arguments other than the three hyper-parameter dataclasses, as plain values."""
        return {"centre": list(self._centre), "bounding_radius": self.radius, "q_dim": self.q_dim}

    @property
    def config(self) -> dict:
        """The constructor's arguments as plain values (what a field file stores): ``type(self)(**config)``
        builds the same field."""
        return {**self.geometry_config(), "network": asdict(self.network), "encoding": asdict(self.encoding),
                "gate": asdict(self.gate.config)}

    def gate_parameters(self) -> list[nn.Parameter]:
        """Parameters of the α/ρ head (trained with a larger learning rate)."""
        return list(self.gate_head.parameters())

    def grid_parameters(self) -> list[nn.Parameter]:
        """The feature-grid tables (trained with a larger learning rate); none by default."""
        return []

    def components(self, x: torch.Tensor, q: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """All parts of the model at ``x`` (..., 3), each (...): the distance d, the network's f, the
        prior g (m), the gate σ, its sharpness α (1/m) and radius ρ (m)."""
        raise NotImplementedError

    def distance(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        return self.components(x, q)["d"]


def _inv_softplus(y: float) -> float:
    return y + math.log(-math.expm1(-y))
