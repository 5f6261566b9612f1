"""A slice through the object: predicted and exact level sets side by side, and the error."""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from redsdf._atomic import save_png
from redsdf.data.labels import exact_signed_distance
from redsdf.data.sampling import bounding_sphere
from redsdf.evaluation.shells import predict

AXES = {"x": 0, "y": 1, "z": 2}


def plot_slice(field: torch.nn.Module, mesh: trimesh.Trimesh, path: str, normal_axis: str = "y",
               at: float | None = None, resolution: int = 200, extent_factor: float = 1.6) -> None:
    """Write a PNG of the plane orthogonal to ``normal_axis`` at coordinate ``at`` (m; default:
    through the mesh centre).

    Panels: the field's level sets, the exact signed distance's level sets (same levels, m),
    and the absolute error (mm, log colour scale). The zero level is drawn in black.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    centre, radius = bounding_sphere(mesh)
    axis = AXES[normal_axis]
    if at is not None:
        centre = centre.copy()
        centre[axis] = at
    u_axis, v_axis = [i for i in range(3) if i != axis]
    half = extent_factor * radius
    u = np.linspace(centre[u_axis] - half, centre[u_axis] + half, resolution)
    v = np.linspace(centre[v_axis] - half, centre[v_axis] + half, resolution)
    uu, vv = np.meshgrid(u, v)
    points = np.tile(centre, (uu.size, 1))
    points[:, u_axis], points[:, v_axis] = uu.ravel(), vv.ravel()
    exact = exact_signed_distance(mesh, points)[0].reshape(uu.shape)
    pred = predict(field, points).reshape(uu.shape)
    levels = np.linspace(np.floor(exact.min() * 10) / 10, np.ceil(exact.max() * 10) / 10, 25)
    names = "xyz"
    fig, axes = plt.subplots(1, 3, figsize=(16, 5), constrained_layout=True)
    for ax, values, title in ((axes[0], pred, "field"), (axes[1], exact, "exact")):
        cs = ax.contourf(uu, vv, values, levels=levels, cmap="RdBu")
        ax.contour(uu, vv, values, levels=[0.0], colors="k", linewidths=1.5)
        ax.set_title(f"{title} signed distance (m)")
        fig.colorbar(cs, ax=ax)
    err_mm = np.abs(pred - exact) * 1000 + 1e-3
    im = axes[2].pcolormesh(uu, vv, err_mm, norm=LogNorm(vmin=1e-2, vmax=max(err_mm.max(), 1.0)), cmap="magma")
    axes[2].contour(uu, vv, exact, levels=[0.0], colors="c", linewidths=1.0)
    axes[2].set_title("|field - exact| (mm)")
    fig.colorbar(im, ax=axes[2])
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlabel(f"{names[u_axis]} (m)")
        ax.set_ylabel(f"{names[v_axis]} (m)")
    fig.suptitle(f"slice {names[axis]} = {centre[axis]:.3f} m")
    save_png(fig, path)
