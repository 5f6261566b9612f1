"""Settings of a training run (no Lightning import: the CLI reads its defaults from here)."""

from __future__ import annotations

from dataclasses import dataclass, field

from redsdf.errors import RedsdfError
from redsdf.training.losses import LossWeights
from redsdf.training.models import model_spec


@dataclass
class TrainConfig:
    """Everything `redsdf train` can set. Times in minutes; None means no limit.

    ``model`` names an entry of :data:`redsdf.training.models.MODELS`; ``lr``, ``hidden`` and
    ``layers`` left None take that model's defaults. The ReDSDF-only settings (Fourier
    features, grids, far field, gate bounds, ``loss``) do not affect the baselines.
    ``far_field="auto"`` is the link-box prior for kinematic fields and the oriented box
    otherwise; ``kinematics`` (robot datasets only) encodes points in the link frames instead
    of feeding q to the network (see :mod:`redsdf.fields.kinematic`); such a field has one
    network per link, ``link_layers`` x ``link_hidden``, in place of ``layers`` x ``hidden``.
    """

    model: str = "redsdf"
    max_minutes: float | None = 10.0
    epochs: int | None = None
    batch_size: int = 4096
    lr: float | None = None
    gate_lr_factor: float = 10.0
    gate_warmup: float = 0.1
    val_fraction: float = 0.05
    val_every_epochs: int = 5
    patience: int = 20
    seed: int = 0
    hidden: int | None = None
    layers: int | None = None
    fourier_frequencies: int = 6
    grid_levels: int = 0
    grid_max_resolution: int = 96
    grid_features: int = 2
    grid_padding: float = 0.3
    grid_lr_factor: float = 10.0
    far_field: str = "auto"
    kinematics: bool = True
    link_hidden: int = 32
    link_layers: int = 2
    alpha_min: float = 8.0
    rho_min: float = 0.0
    rho_max: float | None = 1.6
    loss: LossWeights = field(default_factory=LossWeights)
    accelerator: str = "auto"
    devices: str | int = "auto"
    strategy: str = "auto"
    num_nodes: int = 1
    threads: int | None = None

    def __post_init__(self):
        for key, value in model_spec(self.model).defaults.items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if self.max_minutes is None and self.epochs is None:
            raise RedsdfError("give a budget: --max-minutes M and/or --epochs E")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise RedsdfError(f"--max-minutes must be positive, got {self.max_minutes}")
        if self.epochs is not None and self.epochs <= 0:
            raise RedsdfError(f"--epochs must be positive, got {self.epochs}")
        if not 0 < self.val_fraction < 1:
            raise RedsdfError(f"--val-fraction must be in (0, 1), got {self.val_fraction}")
        for flag, value in (("--hidden", self.hidden), ("--layers", self.layers),
                            ("--link-hidden", self.link_hidden), ("--link-layers", self.link_layers)):
            if value < 1:
                raise RedsdfError(f"{flag} must be a positive number of units or layers, got {value}")
