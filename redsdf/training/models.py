"""The registry of trainable models: name -> field class, how to build it, its loss, its defaults.

``redsdf train --model NAME`` and the benchmarks look models up here, so every model is
built from a dataset and trained through the same code path (no Lightning import here).

    redsdf    ReDSDF (the default), its loss in :mod:`redsdf.training.losses`
    deepsdf   DeepSDF, clamped L1 (:mod:`redsdf.training.baseline_losses`)
    ecomann   ECoMaNN, distance + side + alignment + reflection terms (same module)

A step loss is called as ``loss(batch, field, settings) -> dict`` with a batch of B points
(``points`` (B, 3), ``distance`` (B,), ``normal`` (B, 3), ``weight`` (B,), ``q`` (B, Q)) and
returns "loss" (the scalar to minimise) beside its terms' batch means.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.baselines import DeepSDF, ECoMaNN
from redsdf.fields.config import NetworkConfig
from redsdf.fields.kinematic import KinematicReDSDF
from redsdf.fields.redsdf import ReDSDF
from redsdf.training.baseline_losses import (
    DeepSDFLoss,
    ECoMaNNWeights,
    deepsdf_loss,
    ecomann_loss,
    reflect,
    reflection_mask,
)
from redsdf.training.losses import LossWeights, redsdf_loss

if TYPE_CHECKING:
    from redsdf.data.dataset import PointDataset
    from redsdf.training.config import TrainConfig

Batch = dict[str, torch.Tensor]


def _q(batch: Batch, field: DistanceField) -> torch.Tensor | None:
    return batch["q"] if field.q_dim else None


def redsdf_step_loss(batch: Batch, field: ReDSDF | KinematicReDSDF, settings: LossWeights) -> dict[str, torch.Tensor]:
    """ReDSDF's loss on one batch (a kinematic field's batch may carry the link ``poses`` (B, L, 3, 4))."""
    x = batch["points"].requires_grad_(True)
    poses = batch.get("poses")
    parts = field.components(x, _q(batch, field)) if poses is None else field.components(x, poses=poses)
    (grad,) = torch.autograd.grad(parts["d"].sum(), x, create_graph=True)
    return redsdf_loss(parts["d"], grad, parts["rho"], batch["distance"], batch["normal"], batch["weight"],
                       field.radius, settings)


def deepsdf_step_loss(batch: Batch, field: DeepSDF, settings: DeepSDFLoss) -> dict[str, torch.Tensor]:
    """DeepSDF's clamped L1 on one batch (no input gradient needed)."""
    pred = field.distance(batch["points"], _q(batch, field))
    return deepsdf_loss(pred, batch["distance"], batch["weight"], field.radius, settings)


def ecomann_step_loss(batch: Batch, field: ECoMaNN, settings: ECoMaNNWeights) -> dict[str, torch.Tensor]:
    """ECoMaNN's loss on one batch; the mirrored partners go through the network in the same
    forward pass as the batch (one set of batch-norm statistics)."""
    x, d, n = batch["points"], batch["distance"], batch["normal"]
    mask = reflection_mask(d, n, settings.reflection_band)
    x_all = torch.cat([x, reflect(x[mask], d[mask], n[mask])]).detach().requires_grad_(True)
    q = _q(batch, field)
    h_all = field.distance(x_all, None if q is None else torch.cat([q, q[mask]]))
    (grad,) = torch.autograd.grad(h_all[:len(x)].sum(), x_all, create_graph=True)
    return ecomann_loss(h_all[:len(x)], grad[:len(x)], h_all[len(x):], d, n, batch["weight"], mask,
                        field.radius, settings)


def _box_grid_bounds(attrs: dict, padding: float) -> list[list[float]]:
    """Axis-aligned bounds ((3,), (3,)) in metres of the dataset's oriented box grown by ``padding``."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = signs * np.asarray(attrs["box_half_extents"])
    world = corners @ np.asarray(attrs["box_rotation"]).T + np.asarray(attrs["box_center"])
    return [(world.min(0) - padding).tolist(), (world.max(0) + padding).tolist()]


def _kinematics(data: PointDataset) -> dict:
    """The link frames, boxes and hull planes of the robot a dataset was made from (its ``source``: a
    :func:`redsdf.kinematics.load_robot` name or a URDF path)."""
    from redsdf.fields.kinematic import link_priors, load_robot_spec

    source = str(data.attrs["source"])
    robot = load_robot_spec(source)
    if list(robot.joint_names) != list(data.attrs["generator"].get("joint_names", robot.joint_names)):
        raise RedsdfError(f"the dataset's joints differ from those of '{source}' now: regenerate the dataset")
    return {"robot": source, **link_priors(robot)}


def build_redsdf(data: PointDataset, config: TrainConfig) -> ReDSDF | KinematicReDSDF:
    """A fresh ReDSDF sized to the dataset's object (centre, radius, oriented box) with the
    config's network, encoding and gate; for a robot dataset (with ``config.kinematics``) a
    :class:`KinematicReDSDF`, a union of per-link networks of ``config.link_hidden`` x
    ``config.link_layers``.

    Feature grids, if any, cover the axis-aligned bounds of the oriented box grown by
    ``config.grid_padding`` metres.
    """
    a = data.attrs
    hyper = {"network": config.network, "encoding": config.encoding, "gate": config.gate}
    if data.q_dim and config.kinematics:
        if config.far_field not in ("auto", "links"):
            raise RedsdfError(f"a kinematic field's prior is its links' boxes, not far_field='{config.far_field}': "
                              "use far_field='links' or 'auto', or kinematics=False",
                              params=("far_field", "kinematics"))
        if config.grid_levels:
            raise RedsdfError("feature grids cover a fixed box of space: use them with kinematics=False, or "
                              "grid_levels=0", params=("kinematics", "grid_levels"))
        return KinematicReDSDF(a["centre"], a["bounding_radius"], data.q_dim, _kinematics(data), **hyper)
    if config.far_field == "links":
        raise RedsdfError("far_field='links' needs the kinematics of an articulated object: train a kinematic "
                          "field on a robot dataset", params=("far_field",))
    far_field = "box" if config.far_field == "auto" else config.far_field
    return ReDSDF(a["centre"], a["bounding_radius"], a["box_center"], a["box_half_extents"], a["box_rotation"],
                  q_dim=data.q_dim, far_field=far_field, grid_bounds=_box_grid_bounds(a, config.grid_padding), **hyper)


def build_deepsdf(data: PointDataset, config: TrainConfig) -> DeepSDF:
    """A fresh DeepSDF in the dataset's normalised frame, ``config.layers`` x ``config.hidden``."""
    return DeepSDF(data.attrs["centre"], data.attrs["bounding_radius"], q_dim=data.q_dim,
                   hidden=config.hidden, layers=config.layers)


def build_ecomann(data: PointDataset, config: TrainConfig) -> ECoMaNN:
    """A fresh ECoMaNN in the dataset's normalised frame, ``config.layers`` x ``config.hidden``."""
    return ECoMaNN(data.attrs["centre"], data.attrs["bounding_radius"], q_dim=data.q_dim,
                   hidden=config.hidden, layers=config.layers)


@dataclass(frozen=True)
class ModelSpec:
    """One trainable model.

    field_classes: the classes it builds (keys of :data:`redsdf.fields.io.FIELD_CLASSES`).
    build(data, config): a fresh field for a dataset. loss_settings(config): the settings
    object (with ``as_dict()``) handed to ``step_loss(batch, field, settings)``.
    defaults: values of the TrainConfig fields left None (lr, hidden, layers).
    """

    field_classes: tuple[type[DistanceField], ...]
    build: Callable[[Any, Any], DistanceField]
    step_loss: Callable[[Batch, Any, Any], dict[str, torch.Tensor]]
    loss_settings: Callable[[Any], Any]
    defaults: dict


MODELS: dict[str, ModelSpec] = {
    "redsdf": ModelSpec((ReDSDF, KinematicReDSDF), build_redsdf, redsdf_step_loss, lambda config: config.loss,
                        {"lr": 2e-3, "hidden": NetworkConfig.hidden, "layers": NetworkConfig.layers}),
    # DeepSDF's decoder: 8 x 512, learning rate 5e-4 in the original's specs
    "deepsdf": ModelSpec((DeepSDF,), build_deepsdf, deepsdf_step_loss, lambda config: DeepSDFLoss(),
                         {"lr": 5e-4, "hidden": 512, "layers": 8}),
    # ECoMaNN: learning rate 1e-3 as in the reference code; width see redsdf.fields.baselines
    "ecomann": ModelSpec((ECoMaNN,), build_ecomann, ecomann_step_loss, lambda config: ECoMaNNWeights(),
                         {"lr": 1e-3, "hidden": 128, "layers": 4}),
}


def model_spec(name: str) -> ModelSpec:
    """The registry entry of ``name``; raises :class:`RedsdfError` for an unknown name."""
    if name not in MODELS:
        raise RedsdfError(f"unknown model '{name}': choose one of {', '.join(MODELS)}")
    return MODELS[name]


def make_loss(config: TrainConfig) -> Callable[[Batch, DistanceField], dict[str, torch.Tensor]]:
    """``loss(batch, field) -> dict`` of ``config.model`` with its settings bound."""
    spec = model_spec(config.model)
    return partial(spec.step_loss, settings=spec.loss_settings(config))
