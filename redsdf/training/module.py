"""The LightningModule that fits a ReDSDF field to labelled points."""

from __future__ import annotations

import math

import lightning as L
import torch

from redsdf.fields.redsdf import ReDSDF
from redsdf.training.losses import LossWeights, redsdf_loss


class FieldModule(L.LightningModule):
    """Trains ``field`` with the ReDSDF loss, Adam and a cosine learning-rate decay.

    The decay follows whichever budget runs out first: ``max_steps`` or ``max_seconds`` of
    training time (kept across resumes by Lightning's Timer). The α/ρ head learns
    ``gate_lr_factor`` times faster than the trunk (at the trunk's rate the gate barely moves),
    the feature grids ``grid_lr_factor`` times faster (each table entry sees few points).
    """

    def __init__(self, field: ReDSDF, lr: float = 2e-3, gate_lr_factor: float = 10.0, grid_lr_factor: float = 10.0,
                 weights: LossWeights = LossWeights(), max_steps: int | None = None,
                 max_seconds: float | None = None, final_lr_fraction: float = 0.01):
        super().__init__()
        self.field = field
        self.lr = lr
        self.lr_factors = (1.0, gate_lr_factor, grid_lr_factor)
        self.weights = weights
        self.max_steps, self.max_seconds, self.final_lr_fraction = max_steps, max_seconds, final_lr_fraction

    def configure_optimizers(self):
        gate, grid = self.field.gate_parameters(), self.field.grid_parameters()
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
        scale = self.final_lr_fraction + (1 - self.final_lr_fraction) * 0.5 * (1 + math.cos(math.pi * self.progress()))
        optimizer = self.optimizers().optimizer if hasattr(self.optimizers(), "optimizer") else self.optimizers()
        for group, factor in zip(optimizer.param_groups, self.lr_factors):
            group["lr"] = self.lr * factor * scale

    def training_step(self, batch, batch_idx):
        x = batch["points"].requires_grad_(True)
        q = batch["q"] if self.field.q_dim else None
        parts = self.field.components(x, q)
        (grad,) = torch.autograd.grad(parts["d"].sum(), x, create_graph=True)
        terms = redsdf_loss(parts["d"], grad, parts["rho"], batch["distance"], batch["normal"], batch["weight"],
                            self.field.radius, self.weights)
        self.log_dict({f"train/{k}": v.detach() for k, v in terms.items()}, prog_bar=False, on_step=True, on_epoch=False)
        self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], on_step=True, on_epoch=False)
        return terms["loss"]

    def validation_step(self, batch, batch_idx):
        q = batch["q"] if self.field.q_dim else None
        pred = self.field.components(batch["points"], q)["d"]
        err = (pred - batch["distance"]).abs()
        near = batch["distance"].abs() < 0.05
        self.log("val/mae_mm", err.mean() * 1000, prog_bar=True, batch_size=len(err), sync_dist=True)
        self.log("val/near_mae_mm", (err[near].mean() if near.any() else err.new_zeros(())) * 1000,
                 batch_size=max(1, int(near.sum())), sync_dist=True)
