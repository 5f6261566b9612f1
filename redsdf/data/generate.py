"""Build a labelled dataset from a mesh: sample, label (exactly by default), attach metadata."""

from __future__ import annotations

import numpy as np
import trimesh

from redsdf.data.dataset import PointDataset
from redsdf.data.label_backends import check_label_backend, label_points
from redsdf.data.meshes import mesh_hash
from redsdf.data.sampling import SURFACE, SamplingConfig, bounding_sphere, sample_points


def oriented_box(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mesh's minimum-volume oriented bounding box: ``(center (3,), half_extents (3,), rotation (3, 3))``.

    ``rotation``'s columns are the box axes in world coordinates. Every point of the mesh lies
    inside, so the box's signed distance is a lower bound of the mesh's distance outside it.
    """
    to_box, extents = trimesh.bounds.oriented_bounds(mesh)
    world_from_box = np.linalg.inv(to_box)
    half = np.asarray(extents) / 2 + 1e-6  # pad against round-off so vertices stay inside
    return world_from_box[:3, 3].copy(), half, world_from_box[:3, :3].copy()


def generate_mesh_dataset(mesh: trimesh.Trimesh, config: SamplingConfig, source: str,
                          progress: bool = True, labels: str = "igl") -> PointDataset:
    """Sample points around ``mesh`` and label each with its signed distance (m).

    ``labels`` names the backend (:data:`redsdf.data.label_backends.LABEL_BACKENDS`): ``"igl"``,
    exact, or ``"mesh-to-sdf"``, approximate; it is recorded as ``attrs["generator"]["labels"]``.
    Surface points keep distance 0 and the sampled face's normal whichever backend labels the rest.
    """
    check_label_backend(labels)
    points, surface_normal, region = sample_points(mesh, config)
    distance, normal = label_points(mesh, points, labels, progress=progress, desc=f"{labels} labels")
    on_surface = region == SURFACE
    distance[on_surface] = 0.0
    normal[on_surface] = surface_normal[on_surface]
    centre, radius = bounding_sphere(mesh)
    box_center, box_half, box_rot = oriented_box(mesh)
    return PointDataset(
        points=points, distance=distance, normal=normal,
        weight=np.ones(len(points)), region=region,
        config_index=np.zeros(len(points), dtype=np.int32), configs=np.zeros((1, 0)),
        attrs={"units": "m", "centre": centre.tolist(), "bounding_radius": radius,
               "box_center": box_center.tolist(), "box_half_extents": box_half.tolist(),
               "box_rotation": box_rot.tolist(), "source": source, "source_hash": mesh_hash(mesh),
               "generator": {**config.as_dict(), "labels": labels}},
    )
