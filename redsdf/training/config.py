"""Settings of a training run (no Lightning import: the CLI reads its defaults from here)."""

from __future__ import annotations

from dataclasses import dataclass, field

from redsdf.errors import RedsdfError
from redsdf.training.losses import LossWeights


@dataclass
class TrainConfig:
    """Everything `redsdf train` can set. Times in minutes; None means no limit."""

    max_minutes: float | None = 10.0
    epochs: int | None = None
    batch_size: int = 4096
    lr: float = 2e-3
    gate_lr_factor: float = 10.0
    val_fraction: float = 0.05
    val_every_epochs: int = 5
    patience: int = 20
    seed: int = 0
    hidden: int = 128
    layers: int = 4
    fourier_frequencies: int = 6
    grid_levels: int = 0
    grid_max_resolution: int = 96
    grid_features: int = 2
    grid_padding: float = 0.3
    grid_lr_factor: float = 10.0
    far_field: str = "box"
    alpha_min: float = 8.0
    rho_max: float | None = 1.6
    loss: LossWeights = field(default_factory=LossWeights)
    accelerator: str = "auto"
    devices: str | int = "auto"
    strategy: str = "auto"
    num_nodes: int = 1
    threads: int | None = None

    def __post_init__(self):
        if self.max_minutes is None and self.epochs is None:
            raise RedsdfError("give a budget: --max-minutes M and/or --epochs E")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise RedsdfError(f"--max-minutes must be positive, got {self.max_minutes}")
        if self.epochs is not None and self.epochs <= 0:
            raise RedsdfError(f"--epochs must be positive, got {self.epochs}")
        if not 0 < self.val_fraction < 1:
            raise RedsdfError(f"--val-fraction must be in (0, 1), got {self.val_fraction}")
