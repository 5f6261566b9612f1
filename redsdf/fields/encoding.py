"""Input encodings for the ReDSDF trunk: Fourier features and multi-resolution feature grids."""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn


class FourierFeatures(nn.Module):
    """x (..., D) -> [x, sin(2^k π x), cos(2^k π x) for k < n_frequencies] (..., D (1 + 2 n))."""

    def __init__(self, n_frequencies: int):
        super().__init__()
        self.register_buffer("scales", math.pi * 2.0 ** torch.arange(n_frequencies, dtype=torch.float32))

    def out_dim(self, in_dim: int) -> int:
        return in_dim * (1 + 2 * len(self.scales))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if len(self.scales) == 0:
            return x
        angles = (x.unsqueeze(-1) * self.scales.to(x)).flatten(-2)
        return torch.cat([x, torch.sin(angles), torch.cos(angles)], dim=-1)


_CORNERS = torch.tensor([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])


class GridFeatures(nn.Module):
    """Multi-resolution dense feature grids over an axis-aligned box, trilinearly interpolated.

    Level ``l`` has cubic cells whose size shrinks geometrically from ``box / base_resolution``
    to ``box / max_resolution`` along the box's longest side; each vertex stores
    ``features`` learned values. Points outside the box read the value at the nearest face,
    so the encoding is bounded everywhere. The interpolation is plain torch (gathers), so it
    supports the second derivatives that training through ∇x d needs.

    Args:
        lower, upper: corners (3,) of the box in the coordinates the module is called with.
        levels: number of resolutions; base_resolution, max_resolution: cells along the
            longest side at the coarsest and finest level; features: values per vertex (a
            ReDSDF takes levels, max_resolution and features from its
            :class:`~redsdf.fields.config.EncodingConfig`).
    """

    def __init__(self, lower: Sequence[float], upper: Sequence[float], *, levels: int, max_resolution: int,
                 features: int, base_resolution: int = 8):
        super().__init__()
        lower_t, upper_t = torch.tensor(lower, dtype=torch.float32), torch.tensor(upper, dtype=torch.float32)
        self.register_buffer("lower", lower_t)
        self.register_buffer("size", upper_t - lower_t)
        self.features = features
        growth = (max_resolution / base_resolution) ** (1 / max(levels - 1, 1))
        longest = float(self.size.max())
        self.shapes: list[tuple[int, int, int]] = []
        tables = []
        for level in range(levels):
            cells = base_resolution * growth ** level
            shape = tuple(int(math.ceil(float(s) / longest * cells)) + 1 for s in self.size)
            self.shapes.append(shape)
            tables.append(nn.Parameter(torch.empty(shape[0] * shape[1] * shape[2], features).uniform_(-1e-4, 1e-4)))
        self.tables = nn.ParameterList(tables)

    def out_dim(self) -> int:
        return self.features * len(self.shapes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features (..., levels * features) at points ``x`` (..., 3)."""
        unit = ((x - self.lower.to(x)) / self.size.to(x)).clamp(0.0, 1.0)
        flat = unit.reshape(-1, 3)
        corners = _CORNERS.to(x.device)
        out = []
        for shape, table in zip(self.shapes, self.tables):
            dims = torch.tensor(shape, device=x.device)
            u = flat * (dims - 1).to(x)
            base = u.detach().floor().clamp(max=(dims - 2).to(x))
            frac = u - base
            idx = base.long().unsqueeze(1) + corners  # (B, 8, 3)
            flat_idx = (idx[..., 0] * shape[1] + idx[..., 1]) * shape[2] + idx[..., 2]
            w = torch.stack([1.0 - frac, frac], dim=-1)  # (B, 3, 2): weights of the lower / upper vertex
            weights = torch.einsum("bi,bj,bk->bijk", w[:, 0], w[:, 1], w[:, 2]).reshape(-1, 8)
            out.append(torch.einsum("bc,bcf->bf", weights, table.to(x.dtype)[flat_idx]))
        return torch.cat(out, dim=-1).reshape(*x.shape[:-1], -1)
