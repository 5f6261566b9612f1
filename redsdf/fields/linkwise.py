"""One small network per link, all links evaluated in one batched matrix product.

An articulated object is a union of rigid links, so its signed distance is the minimum of
per-link distances, each a function of the point in that link's own frame only:

    d(x, q) = min_l d_l(x_l),   x_l = R_l(q)ᵀ (x - t_l(q)).

A kinematic ReDSDF learns every d_l with its own weights. :class:`LinkwiseLinear` holds the
weights of all L links as one ``(L, in, out)`` tensor and applies them with ``torch.baddbmm``,
so L networks cost one kernel per layer, not L.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class LinkwiseLinear(nn.Module):
    """L independent affine maps: ``(L, N, in) -> (L, N, out)``, ``y_l = x_l W_l + b_l``.

    Initialised per link as :class:`torch.nn.Linear` is (uniform in ±1/sqrt(in)).
    """

    def __init__(self, links: int, in_features: int, out_features: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(torch.empty(links, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(links, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


def linkwise_mlp(links: int, sizes: list[int], activate_last: bool) -> nn.Sequential:
    """A SiLU MLP per link with layer widths ``sizes`` (input first), as one ``nn.Sequential``
    acting on ``(L, N, sizes[0])``; the last layer is followed by SiLU only if ``activate_last``."""
    modules: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        modules.append(LinkwiseLinear(links, n_in, n_out))
        if activate_last or i < len(sizes) - 2:
            modules.append(nn.SiLU())
    return nn.Sequential(*modules)
