"""Baseline learned fields for the extrapolation benchmark: DeepSDF and ECoMaNN.

Both take the position in the object's normalised frame, (x - x_c) / r with x_c the centre and
r the bounding radius (and, for an articulated object, the configuration q in place of the
per-shape latent code of the originals), and return a signed distance in metres, so they
implement the same protocol as :class:`redsdf.fields.redsdf.ReDSDF` and every command,
constraint and benchmark takes them. Unlike ReDSDF, neither has a far-field prior: far from
the training data they extrapolate however their network does. Their losses are in
:mod:`redsdf.training.baseline_losses`.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn
from torch.nn.utils.parametrizations import weight_norm

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField


class _NormalisedField(DistanceField):
    """Common part of the baselines: the centre buffer, the radius and the network input."""

    def __init__(self, centre: Sequence[float], bounding_radius: float, q_dim: int):
        super().__init__()
        if not bounding_radius > 0:
            raise RedsdfError(f"bounding_radius must be positive, got {bounding_radius}")
        self.q_dim = int(q_dim)
        self.radius = float(bounding_radius)
        #: the constructor's arguments, plain values (saved with the field); subclasses add theirs
        self.config = {"centre": [float(c) for c in centre], "bounding_radius": self.radius, "q_dim": self.q_dim}
        self.register_buffer("centre", torch.tensor(self.config["centre"], dtype=torch.float32))

    def network_input(self, x: torch.Tensor, q: torch.Tensor | None) -> torch.Tensor:
        """``[(x - x_c) / r, q]`` of shape (..., 3 + Q) for points ``x`` (..., 3) in metres."""
        local = (x - self.centre.to(x)) / self.radius
        if self.q_dim:
            local = torch.cat([local, q.to(x).expand(*x.shape[:-1], self.q_dim)], dim=-1)
        return local

    def distance(self, x: torch.Tensor, q: torch.Tensor | None = None) -> torch.Tensor:
        return self.components(x, q)["d"]


class DeepSDF(_NormalisedField):
    """DeepSDF's decoder (Park et al., CVPR 2019) as a field of one object, conditioned on q.

    A ``layers`` x ``hidden`` ReLU MLP with weight normalisation on every linear layer, dropout
    (train mode only) after every hidden layer, the input concatenated again at layer
    ``skip_layer`` (the layer before it outputs ``hidden - input width`` units, so the width
    stays ``hidden``, as in the original), and a tanh output in the normalised frame:
    d = r tanh(MLP((x - x_c) / r, q)), so |d| < r everywhere. Trained with the clamped L1 loss
    (δ = 0.1 r), it is accurate near the surface and unconstrained beyond δ.

    Args:
        centre: x_c (3,) in metres. bounding_radius: r (m).
        q_dim: configuration variables (0 for a rigid object).
        hidden, layers: width and number of hidden layers (original: 512 x 8).
        skip_layer: index of the layer whose input is re-concatenated with the network input
            (original: 4 of 8); must be in [1, layers). Default: layers // 2.
        dropout: dropout probability after each hidden layer (original: 0.2).
    """

    def __init__(self, centre: Sequence[float], bounding_radius: float, q_dim: int = 0, hidden: int = 512,
                 layers: int = 8, skip_layer: int | None = None, dropout: float = 0.2):
        super().__init__(centre, bounding_radius, q_dim)
        width_in = 3 + self.q_dim
        skip_layer = layers // 2 if skip_layer is None else skip_layer
        if not 1 <= skip_layer < layers:
            raise RedsdfError(f"skip_layer must be in [1, layers={layers}), got {skip_layer}")
        if hidden <= width_in:
            raise RedsdfError(f"hidden must exceed the input width {width_in} (the skip concatenation needs room), "
                              f"got {hidden}", params=("hidden",))
        self.config.update(hidden=int(hidden), layers=int(layers), skip_layer=int(skip_layer), dropout=float(dropout))
        self.skip_layer = int(skip_layer)
        linears = []
        for i in range(layers):
            n_in = width_in if i == 0 else hidden
            n_out = hidden - width_in if i + 1 == skip_layer else hidden
            linears.append(weight_norm(nn.Linear(n_in, n_out)))
        self.hidden_layers = nn.ModuleList(linears)
        self.output_layer = weight_norm(nn.Linear(hidden, 1))
        self.dropout = nn.Dropout(dropout)

    def components(self, x: torch.Tensor, q: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """``{"d": distance (...) in metres}`` at points ``x`` (..., 3)."""
        inp = self.network_input(x, q)
        h = inp
        for i, layer in enumerate(self.hidden_layers):
            if i == self.skip_layer:
                h = torch.cat([h, inp], dim=-1)
            h = self.dropout(torch.relu(layer(h)))
        return {"d": self.radius * torch.tanh(self.output_layer(h).squeeze(-1))}


class ECoMaNN(_NormalisedField):
    """ECoMaNN, the equality-constraint manifold network (Sutanto et al., CoRL 2020), for a surface.

    An MLP h(x, q) with tanh activations and batch normalisation (linear, batch norm, tanh per
    hidden layer; a linear output) whose norm ||h|| is the distance to the manifold, here the
    object's surface: codimension 1, so h is a scalar and ||h|| = |h|. h = r MLP((x - x_c) / r, q)
    is in metres.

    Signed output: the field returns sign(h) ||h||, which for codimension 1 is h itself. The
    method's siamese reflection term makes h odd across the surface (h(x - 2 d n) = -h(x)), so
    sign(h) separates the two sides, but which side is positive is arbitrary in the original;
    our loss adds a side term that penalises sign(h) ≠ sign(label) (see
    :func:`redsdf.training.baseline_losses.ecomann_loss`), so h > 0 outside, as for every field.

    In train mode batch norm uses the statistics of the batch; in eval mode (after loading, and
    for every query in the benchmark) its running statistics, so a query does not depend on the
    other points in its batch.

    Args:
        centre: x_c (3,) in metres. bounding_radius: r (m). q_dim: configuration variables.
        hidden, layers: width and number of hidden layers. The reference code's sizes
            ([36, 24, 18, 10]) are for low-dimensional toy manifolds; the default 4 x 128 is the
            size of our ReDSDF's trunk, so the comparison is at equal width.
        batch_norm: batch normalisation after each hidden linear layer (default, as ECoMaNN
            specifies). It costs accuracy near the surface: the far points dominate the batch
            statistics.
    """

    def __init__(self, centre: Sequence[float], bounding_radius: float, q_dim: int = 0, hidden: int = 128,
                 layers: int = 4, batch_norm: bool = True):
        super().__init__(centre, bounding_radius, q_dim)
        self.config.update(hidden=int(hidden), layers=int(layers), batch_norm=bool(batch_norm))
        blocks: list[nn.Module] = []
        for i in range(layers):
            blocks.append(nn.Linear(3 + self.q_dim if i == 0 else hidden, hidden))
            blocks += [nn.BatchNorm1d(hidden), nn.Tanh()] if batch_norm else [nn.Tanh()]
        self.mlp = nn.Sequential(*blocks, nn.Linear(hidden, 1))

    def components(self, x: torch.Tensor, q: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """``{"d": sign(h) ||h|| = h (...), "h": h (..., 1)}`` in metres at points ``x`` (..., 3)."""
        inp = self.network_input(x, q)
        h = self.radius * self.mlp(inp.reshape(-1, inp.shape[-1])).reshape(*inp.shape[:-1], 1)
        return {"d": h.squeeze(-1), "h": h}
