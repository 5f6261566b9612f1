"""The LightningModule that fits a learned field (any model of the registry) to labelled points."""

from __future__ import annotations

import math
from typing import Callable

import lightning as L
import torch

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField


class FieldModule(L.LightningModule):
    """Trains ``field`` with its model's ``loss``, Adam and a cosine learning-rate decay.

    ``loss(batch, field) -> dict`` returns "loss" and its terms (see
    :mod:`redsdf.training.models`). The decay follows whichever budget runs out first:
    ``max_steps`` or ``max_seconds`` of training time (kept across resumes by Lightning's
    Timer). A field's α/ρ head (``gate_parameters()``, if it has one) learns
    ``gate_lr_factor`` times faster than the trunk (at the trunk's rate the gate barely moves),
    its feature grids (``grid_parameters()``) ``grid_lr_factor`` times faster (each table entry
    sees few points). The gate stays frozen for the first ``gate_warmup`` of the budget, so f
    learns first: a gate trained from the first step can close (ρ → 0, σ → 1 everywhere) before
    f has learned anything, and then f gets no gradient.
    """

    def __init__(self, field: DistanceField, loss: Callable[[dict, DistanceField], dict[str, torch.Tensor]],
                 lr: float = 2e-3, gate_lr_factor: float = 10.0, grid_lr_factor: float = 10.0, gate_warmup: float = 0.1,
                 max_steps: int | None = None, max_seconds: float | None = None, final_lr_fraction: float = 0.01):
        super().__init__()
        self.field = field
        self.loss_fn = loss
        self.lr = lr
        self.lr_factors = (1.0, gate_lr_factor, grid_lr_factor)
        self.gate_warmup = gate_warmup
        self.max_steps, self.max_seconds, self.final_lr_fraction = max_steps, max_seconds, final_lr_fraction

    def _parameters_of(self, method: str) -> list[torch.nn.Parameter]:
        """``field.<method>()``, or no parameters for a field without that method."""
        return list(getattr(self.field, method)()) if hasattr(self.field, method) else []

    def configure_optimizers(self):
        gate, grid = self._parameters_of("gate_parameters"), self._parameters_of("grid_parameters")
        special = {id(p) for p in gate + grid}
        trunk = [p for p in self.field.parameters() if id(p) not in special]
        groups = [(trunk, 1.0), (gate, self.lr_factors[1]), (grid, self.lr_factors[2])]
        return torch.optim.Adam([{"params": params, "lr": self.lr * factor} for params, factor in groups])

    def progress(self) -> float:
        """Fraction of the training budget used, in [0, 1]."""
        fractions = [0.0]
        if self.max_steps:
            fractions.append(self.global_step / self.max_steps)
        if self.max_seconds:
            timer = next((cb for cb in self.trainer.callbacks if type(cb).__name__ == "Timer"), None)
            if timer is not None:
                fractions.append(timer.time_elapsed("train") / self.max_seconds)
        return min(1.0, max(fractions))

    def on_train_batch_start(self, batch, batch_idx):
        progress = self.progress()
        scale = self.final_lr_fraction + (1 - self.final_lr_fraction) * 0.5 * (1 + math.cos(math.pi * progress))
        optimizer = self.optimizers().optimizer if hasattr(self.optimizers(), "optimizer") else self.optimizers()
        gate_on = progress >= self.gate_warmup
        for group, factor, name in zip(optimizer.param_groups, self.lr_factors, ("trunk", "gate", "grid")):
            group["lr"] = self.lr * factor * scale * (0.0 if name == "gate" and not gate_on else 1.0)

    def training_step(self, batch, batch_idx):
        terms = self.loss_fn(batch, self.field)
        if not torch.isfinite(terms["loss"]):  # NaN weights would only ever give a NaN field
            raise RedsdfError(f"training diverged: the loss is {float(terms['loss'])} at step {self.global_step}: "
                              "lower lr, or check the dataset", params=("lr",))
        self.log_dict({f"train/{k}": v.detach() for k, v in terms.items()}, prog_bar=False, on_step=True,
                      on_epoch=False)
        self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], on_step=True, on_epoch=False)
        return terms["loss"]

    def validation_step(self, batch, batch_idx):
        q = batch["q"] if self.field.q_dim else None
        pred = self.field.distance(batch["points"], q)
        err = (pred - batch["distance"]).abs()
        near = batch["distance"].abs() < 0.05
        self.log("val/mae_mm", err.mean() * 1000, prog_bar=True, batch_size=len(err), sync_dist=True)
        self.log("val/near_mae_mm", (err[near].mean() if near.any() else err.new_zeros(())) * 1000,
                 batch_size=max(1, int(near.sum())), sync_dist=True)
